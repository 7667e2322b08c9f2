//! Loading `--config FILE` and printing the configuration with its docs.

use std::path::Path;

use sma_model::ModelConfig;

use crate::error::CliError;

/// Unit and meaning of every key, in the order `sma config` prints them.
/// A test checks that this list and [`ModelConfig`] name the same keys.
pub const KEYS: &[(&str, &str, &str, &str)] = &[
    (
        "wire",
        "length_m",
        "m",
        "martensitic (un-actuated) length L; ΔL = ε L (Eq. 7)",
    ),
    ("wire", "diameter_m", "m", "wire diameter"),
    (
        "wire",
        "density_kg_per_m3",
        "kg/m³",
        "density ρ (typical NiTi: 6450)",
    ),
    (
        "wire",
        "specific_heat_j_per_kg_k",
        "J/(kg·K)",
        "specific heat c (typical NiTi: 837)",
    ),
    (
        "wire",
        "resistance_ohm",
        "Ω",
        "electrical resistance R of the whole length",
    ),
    (
        "wire",
        "convection_w_per_m2_k",
        "W/(m²·K)",
        "convective heat-transfer coefficient h to the coolant",
    ),
    ("wire", "ambient_c", "°C", "coolant temperature T∞"),
    (
        "supply",
        "max_voltage_v",
        "V",
        "highest voltage the supply delivers (thesis rig: 2.80)",
    ),
    (
        "tanh",
        "h",
        "strain fraction",
        "H, height of the hysteretic part of the loop (Eq. 11–12)",
    ),
    (
        "tanh",
        "ct_l_c",
        "°C",
        "ct_l, centre of the cooling (left) branch",
    ),
    (
        "tanh",
        "ct_r_c",
        "°C",
        "ct_r, centre of the heating (right) branch; must be above ct_l",
    ),
    (
        "tanh",
        "a_h_per_c",
        "1/°C",
        "a_h, steepness of both branches",
    ),
    (
        "tanh",
        "s_h_per_c",
        "strain fraction/°C",
        "s_h, reversible slope common to both branches",
    ),
    ("tanh", "c_s", "strain fraction", "c_s, strain offset"),
    ("preisach", "m_s_c", "°C", "martensite start M_s (Table 2)"),
    (
        "preisach",
        "m_f_c",
        "°C",
        "martensite finish M_f, below M_s",
    ),
    ("preisach", "a_s_c", "°C", "austenite start A_s, above M_f"),
    (
        "preisach",
        "a_f_c",
        "°C",
        "austenite finish A_f, above A_s and M_s",
    ),
    (
        "preisach",
        "strain_min",
        "strain fraction",
        "strain of full martensite",
    ),
    (
        "preisach",
        "strain_max",
        "strain fraction",
        "strain of full austenite (0.033 = 3.3 %)",
    ),
    (
        "sensors",
        "thermocouple_c_per_count",
        "°C/count",
        "thermocouple gain of the DAQ board",
    ),
    (
        "sensors",
        "thermocouple_offset_c",
        "°C",
        "thermocouple reading at 0 counts",
    ),
    (
        "sensors",
        "position_mm_per_count",
        "mm/count",
        "position transducer gain",
    ),
    (
        "sensors",
        "position_zero_counts",
        "counts",
        "position reading at the un-actuated length",
    ),
];

const SECTIONS: &[(&str, &str)] = &[
    (
        "wire",
        "Wire geometry, material and coolant (thermal model, Eq. 1).",
    ),
    ("supply", "Power supply."),
    (
        "tanh",
        "Tanh hysteresis (Eq. 11–12). Defaults: least-squares fit to the Preisach major loop.",
    ),
    (
        "preisach",
        "Modified Preisach model (Ch. V); Eq. 13–19 derive the rest from these.",
    ),
    (
        "sensors",
        "DAQ sensor calibration: sent to a device on --port, used by sma virtual-daq.",
    ),
];

/// Largest config file read, bytes (1 MiB): a config is a few hundred bytes;
/// `--config /dev/zero` must fail at once, not fill the memory.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// The configuration: defaults, overridden by `path` if given, validated.
pub fn load(path: Option<&Path>) -> Result<ModelConfig, CliError> {
    let Some(path) = path else {
        let cfg = ModelConfig::default();
        cfg.validate().map_err(|source| CliError::Param {
            origin: "default configuration".into(),
            source,
        })?;
        return Ok(cfg);
    };
    let bytes =
        crate::readlog::read_bounded(path, MAX_CONFIG_BYTES, "config file").map_err(|message| {
            CliError::ConfigSyntax {
                path: path.to_path_buf(),
                message,
            }
        })?;
    let text = String::from_utf8(bytes).map_err(|e| CliError::ConfigSyntax {
        path: path.to_path_buf(),
        message: format!("not UTF-8 text: {e}"),
    })?;
    let cfg: ModelConfig = toml::from_str(&text).map_err(|e| CliError::ConfigSyntax {
        path: path.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })?;
    cfg.validate().map_err(|source| CliError::Param {
        origin: format!("config file {}", path.display()),
        source,
    })?;
    Ok(cfg)
}

/// `cfg` as commented TOML.
pub fn render(cfg: &ModelConfig) -> String {
    let value = toml::Value::try_from(cfg).expect("the model configuration serializes to TOML");
    let mut out = String::from(
        "# sma model configuration. Pass it back with `--config FILE`; missing keys\n\
         # take these defaults (the thesis' NiTi wire), unknown keys are an error.\n\
         # Strains here are fractions (0.033 = 3.3 %); the CLI speaks percent.\n",
    );
    for &(section, about) in SECTIONS {
        out.push_str(&format!("\n# {about}\n[{section}]\n"));
        let table = value.get(section).and_then(|v| v.as_table());
        for &(s, key, unit, meaning) in KEYS.iter().filter(|k| k.0 == section) {
            let v = table
                .and_then(|t| t.get(key))
                .unwrap_or_else(|| panic!("{s}.{key} is documented but not serialized"));
            let range = ModelConfig::range(&format!("{s}.{key}"))
                .unwrap_or_else(|| panic!("{s}.{key} has no physical range"));
            out.push_str(&format!(
                "# {meaning}; allowed {} to {} [{unit}]\n{key} = {v}\n",
                range.min, range.max
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_key_is_documented_and_the_output_round_trips() {
        let cfg = ModelConfig::default();
        let value = toml::Value::try_from(cfg).expect("serializes");
        let mut serialized: Vec<String> = Vec::new();
        for (section, table) in value.as_table().expect("table") {
            for key in table.as_table().expect("section").keys() {
                serialized.push(format!("{section}.{key}"));
            }
        }
        let mut documented: Vec<String> =
            KEYS.iter().map(|(s, k, _, _)| format!("{s}.{k}")).collect();
        let model: Vec<String> = ModelConfig::KEYS.iter().map(|k| k.to_string()).collect();
        assert_eq!(documented, model, "documented keys in the model's order");
        serialized.sort();
        documented.sort();
        assert_eq!(serialized, documented);
        let text = render(&cfg);
        let back: ModelConfig = toml::from_str(&text).expect("parses");
        assert_eq!(back, cfg);
    }
}
