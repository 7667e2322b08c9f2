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
    (
        "physics",
        "latent_heat_j_per_kg",
        "J/kg",
        "latent heat of transformation in the heat balance (0: off; Flexinol 24200)",
    ),
    (
        "physics",
        "austenite_resistance_ratio",
        "(ratio)",
        "resistance of the austenitic over the martensitic wire, length change included (1: off)",
    ),
    (
        "physics",
        "resistance_tc_per_c",
        "1/°C",
        "temperature coefficient of the resistance around 20 °C (0: off)",
    ),
    (
        "physics",
        "ambient_drift_c",
        "°C",
        "amplitude of a sinusoidal drift of the coolant temperature (0: off)",
    ),
    (
        "physics",
        "ambient_drift_period_s",
        "s",
        "period of the coolant drift",
    ),
    ("physics", "stress_mpa", "MPa", "bias stress on the wire"),
    (
        "physics",
        "reference_stress_mpa",
        "MPa",
        "stress at which the hysteresis constants hold (equal to stress_mpa: no shift)",
    ),
    (
        "physics",
        "clausius_clapeyron_mpa_per_c",
        "MPa/°C",
        "stress per °C of transformation-temperature shift (NiTi: 6–8)",
    ),
    (
        "density",
        "lo_c",
        "°C",
        "lowest temperature of the density's plane",
    ),
    (
        "density",
        "hi_c",
        "°C",
        "highest temperature of the density's plane, at least 2 °C above lo_c",
    ),
];

/// The list-valued keys (`ModelConfig::LIST_KEYS`), documented like
/// [`KEYS`] but printed as a multi-line array, one α cell per line.
pub const LIST_KEYS: &[(&str, &str, &str, &str)] = &[(
    "density",
    "cells",
    "relative mass",
    "hysteron masses of the 136 cells with α ≥ β of a 16 × 16 grid over lo_c–hi_c, \
     one line per α cell (switching up), each line from the coldest β cell (switching down); \
     relative (normalised to a total of 1), spread bilinearly between cell centres; \
     all 0: not used (`sma fit --model density` writes them)",
)];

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
    (
        "physics",
        "Non-idealities of a real wire, each off by default (docs: cargo doc -p sma-model, module physics).",
    ),
    (
        "density",
        "Measured hysteron density (docs: cargo doc -p sma-model, module density). When set, the \
         simulated wire of learn, test and sim is this Preisach model (strain range from \
         [preisach]) instead of tanh.",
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
    let cfg: ModelConfig = model_part(&text).map_err(|e| CliError::ConfigSyntax {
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
        for &(_, key, unit, meaning) in LIST_KEYS.iter().filter(|k| k.0 == section) {
            let list = table
                .and_then(|t| t.get(key))
                .and_then(|v| v.as_array())
                .unwrap_or_else(|| panic!("{section}.{key} is documented but not serialized"));
            out.push_str(&format!(
                "# {meaning}; allowed 0 to {:e} each [{unit}]\n{key} = [\n",
                sma_model::density::MAX_CELL_MASS
            ));
            out.push_str(&render_cells(cfg, list));
            out.push_str("]\n");
        }
    }
    out.push_str(&render_safety(&safety().0));
    out
}

/// The cells as TOML array lines, one α cell per line with its temperatures.
fn render_cells(cfg: &ModelConfig, list: &[toml::Value]) -> String {
    let d = &cfg.density;
    let w = d.cell_width_c();
    let mut out = String::new();
    for i in 0..sma_model::DENSITY_CELLS {
        let row: Vec<String> = (0..=i)
            .map(|j| {
                let v = list[sma_model::DensityParams::index(i, j)]
                    .as_float()
                    .expect("the masses serialize as floats");
                if v == 0.0 {
                    "0.0".into()
                } else if v.abs() >= 1e-4 && v.abs() < 1e6 {
                    format!("{v:?}")
                } else {
                    format!("{v:e}")
                }
            })
            .collect();
        out.push_str(&format!(
            "  {}, # α {:.2}–{:.2} °C\n",
            row.join(", "),
            d.lo_c + i as f64 * w,
            d.lo_c + (i + 1) as f64 * w
        ));
    }
    out
}

// ---------------------------------------------------------------------------
// [safety]: the limits the host sends to a device on connect. A section of
// the CLI's config file, not of the model (`ModelConfig` knows nothing of it).

/// Range of `[safety] max_temperature_c`, °C.
pub const MAX_TEMPERATURE_RANGE_C: (f64, f64) = (30.0, 150.0);
/// Range of `[safety] watchdog_ms`, ms.
pub const WATCHDOG_RANGE_MS: (u32, u32) = (100, 10_000);

/// The `[safety]` section: limits a device enforces on its own, sent with
/// `SetLimits` when a session connects (with `[supply] max_voltage_v`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Safety {
    /// Above this measured temperature the device sets 0 V and latches a
    /// fault, °C.
    pub max_temperature_c: f64,
    /// With no frame from the host for this long (real time) while a voltage
    /// is on, the device sets 0 V and latches a fault, ms.
    pub watchdog_ms: u32,
}

impl Default for Safety {
    /// The limits devices start with (docs/protocol.md).
    fn default() -> Self {
        Self {
            max_temperature_c: 120.0,
            watchdog_ms: 1000,
        }
    }
}

/// Unit and meaning of the `[safety]` keys.
pub const SAFETY_KEYS: &[(&str, &str, &str)] = &[
    (
        "max_temperature_c",
        "°C, 30–150",
        "over-temperature cutoff: above it the device sets 0 V and latches a fault",
    ),
    (
        "watchdog_ms",
        "ms, 100–10000",
        "watchdog: a host silent this long with a voltage on gets 0 V and a latched fault",
    ),
];

impl Safety {
    /// The limits to send: these with the supply limit of `model`.
    pub fn limits(&self, model: &ModelConfig) -> sma_daq::protocol::Limits {
        sma_daq::protocol::Limits {
            max_voltage_v: model.supply.max_voltage_v as f32,
            max_temperature_c: self.max_temperature_c as f32,
            watchdog_ms: self.watchdog_ms,
        }
    }

    fn check(&self, origin: &str) -> Result<(), CliError> {
        let (lo, hi) = MAX_TEMPERATURE_RANGE_C;
        if !(self.max_temperature_c.is_finite() && (lo..=hi).contains(&self.max_temperature_c)) {
            return Err(CliError::Usage(format!(
                "{origin}: [safety] max_temperature_c = {}: must be in {lo}–{hi} °C",
                self.max_temperature_c
            )));
        }
        let (lo, hi) = WATCHDOG_RANGE_MS;
        if !(lo..=hi).contains(&self.watchdog_ms) {
            return Err(CliError::Usage(format!(
                "{origin}: [safety] watchdog_ms = {}: must be in {lo}–{hi} ms",
                self.watchdog_ms
            )));
        }
        Ok(())
    }
}

static SAFETY: std::sync::OnceLock<(Safety, String)> = std::sync::OnceLock::new();

/// Sets the `[safety]` section of this run and where it came from (once,
/// in `main`, after loading the config file).
pub fn set_safety(safety: Safety, origin: String) {
    let _ = SAFETY.set((safety, origin));
}

/// The `[safety]` section of this run and where it came from ("default
/// configuration" or the file).
pub fn safety() -> (Safety, String) {
    SAFETY
        .get()
        .cloned()
        .unwrap_or_else(|| (Safety::default(), "default configuration".into()))
}

/// The model part of a config file's text: everything but `[safety]`.
fn model_part(text: &str) -> Result<ModelConfig, toml::de::Error> {
    let mut table: toml::Table = toml::from_str(text)?;
    if table.remove("safety").is_none() {
        // Parse the text itself, for errors with line and column.
        return toml::from_str(text);
    }
    serde::Deserialize::deserialize(toml::Value::Table(table))
}

/// The `[safety]` section of `path` (defaults without a file or a section),
/// checked against its ranges.
pub fn load_safety(path: Option<&Path>) -> Result<Safety, CliError> {
    let Some(path) = path else {
        return Ok(Safety::default());
    };
    let text = std::fs::read_to_string(path).map_err(|e| CliError::ConfigSyntax {
        path: path.to_path_buf(),
        message: format!("cannot read it: {e}"),
    })?;
    let syntax = |e: toml::de::Error| CliError::ConfigSyntax {
        path: path.to_path_buf(),
        message: format!("[safety]: {}", e.to_string().trim_end()),
    };
    let mut table: toml::Table = toml::from_str(&text).map_err(syntax)?;
    let safety: Safety = match table.remove("safety") {
        Some(v) => serde::Deserialize::deserialize(v).map_err(syntax)?,
        None => Safety::default(),
    };
    safety.check(&format!("config file {}", path.display()))?;
    Ok(safety)
}

fn render_safety(safety: &Safety) -> String {
    let value = toml::Value::try_from(safety).expect("the safety section serializes to TOML");
    let mut out = String::from(
        "\n# Device limits, sent to a device on --port when a session connects (with\n\
         # [supply] max_voltage_v). A device may refuse a limit above its hard\n\
         # ceiling; it never raises one.\n[safety]\n",
    );
    for &(key, unit, meaning) in SAFETY_KEYS {
        let v = value.get(key).expect("documented safety key is serialized");
        out.push_str(&format!("# {meaning} [{unit}]\n{key} = {v}\n"));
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
        // The list-valued keys are documented in their own table.
        let lists: Vec<String> = LIST_KEYS
            .iter()
            .map(|(s, k, _, _)| format!("{s}.{k}"))
            .collect();
        let model_lists: Vec<String> = ModelConfig::LIST_KEYS
            .iter()
            .map(|(k, _)| k.to_string())
            .collect();
        assert_eq!(lists, model_lists, "documented lists in the model's order");
        for (key, len) in ModelConfig::LIST_KEYS {
            let (section, name) = key.split_once('.').expect("dotted");
            let list = value[section][name].as_array().expect("a list");
            assert_eq!(list.len(), *len, "{key}");
        }
        documented.extend(lists);
        serialized.sort();
        documented.sort();
        assert_eq!(serialized, documented);
        let text = render(&cfg);
        let back: ModelConfig = model_part(&text).expect("parses");
        assert_eq!(back, cfg);
        // A set density, with masses of every size, reads back exactly.
        let mut set = cfg;
        for (k, c) in set.density.cells.iter_mut().enumerate() {
            *c = [0.0, 1.0 / 3.0, 2.5e-9, 7.0, 1e-4][k % 5];
        }
        set.density.lo_c = 24.125;
        let text = render(&set);
        assert!(text.contains("  0.0, # α 24.12–"), "{text}");
        let back: ModelConfig = model_part(&text).expect("parses");
        assert_eq!(back, set);
    }

    #[test]
    fn a_wrong_density_is_refused_naming_its_key() {
        let dir = std::env::temp_dir().join(format!("sma-density-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("d.toml");
        let cells = |v: &str, n: usize| vec![v; n].join(", ");
        for (text, needles) in [
            (
                format!("[density]\ncells = [{}]\n", cells("0.5", 135)),
                &["density", "cells", "invalid length 135", "136"][..],
            ),
            (
                format!("[density]\ncells = [-1.0, {}]\n", cells("0.5", 135)),
                &["density.cells", "-1", "non-negative"][..],
            ),
            (
                format!("[density]\ncells = [nan, {}]\n", cells("0.5", 135)),
                &["density.cells", "NaN", "finite"][..],
            ),
            (
                "[density]\nlo_c = 60\nhi_c = 61\n".to_string(),
                &["density.hi_c", "61", "2 °C above"][..],
            ),
        ] {
            std::fs::write(&path, &text).expect("write");
            let e = load(Some(&path)).expect_err("refused").to_string();
            for n in needles {
                assert!(e.contains(n), "{n:?} not in {e}");
            }
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_safety_section_is_documented_parsed_and_checked() {
        let text = render(&ModelConfig::default());
        let table: toml::Table = toml::from_str(&text).expect("parses");
        let safety: Safety =
            serde::Deserialize::deserialize(table["safety"].clone()).expect("safety");
        assert_eq!(safety, Safety::default());
        let keys: Vec<&str> = SAFETY_KEYS.iter().map(|k| k.0).collect();
        let mut serialized: Vec<String> = table["safety"]
            .as_table()
            .expect("table")
            .keys()
            .cloned()
            .collect();
        serialized.sort();
        let mut documented: Vec<String> = keys.iter().map(|k| k.to_string()).collect();
        documented.sort();
        assert_eq!(serialized, documented);
        let dir = std::env::temp_dir().join(format!("sma-safety-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("c.toml");
        std::fs::write(
            &path,
            "[safety]\nmax_temperature_c = 60\n[supply]\nmax_voltage_v = 2.5\n",
        )
        .expect("write");
        assert_eq!(
            load_safety(Some(&path)).expect("ok").max_temperature_c,
            60.0
        );
        assert_eq!(load(Some(&path)).expect("model").supply.max_voltage_v, 2.5);
        std::fs::write(&path, "[safety]\nwatchdog_ms = 20\n").expect("write");
        let e = load_safety(Some(&path))
            .expect_err("out of range")
            .to_string();
        assert!(
            e.contains("[safety] watchdog_ms = 20") && e.contains("c.toml"),
            "{e}"
        );
        std::fs::write(&path, "[safety]\nmax_temp = 60\n").expect("write");
        let e = load_safety(Some(&path))
            .expect_err("unknown key")
            .to_string();
        assert!(e.contains("max_temp"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
