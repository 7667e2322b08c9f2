//! Loading `--config FILE` and printing the configuration with its docs.

use std::path::Path;

use sma_model::ModelConfig;

use crate::error::CliError;

// The keys, their units, ranges and meanings are sma-model's one table
// (`sma_model::RANGES`, `ModelConfig::LIST_KEYS`); `render` prints them.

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

use sma_session::config::ConfigError;
pub use sma_session::config::{SAFETY_KEYS, Safety};

impl From<ConfigError> for CliError {
    fn from(e: ConfigError) -> Self {
        match e {
            ConfigError::Syntax { path, message } => CliError::ConfigSyntax { path, message },
            ConfigError::Param { origin, source } => CliError::Param { origin, source },
            ConfigError::Io { path, source } => CliError::ConfigSyntax {
                path,
                message: format!("cannot read it: {source}"),
            },
            e => CliError::Usage(e.to_string()),
        }
    }
}

/// The configuration: defaults, overridden by `path` if given, validated
/// (the model and its `[safety]` section; [`sma_session::config::load`]).
pub fn load_all(path: Option<&Path>) -> Result<sma_session::config::Config, CliError> {
    Ok(sma_session::config::load(path)?)
}

/// The model part of the configuration at `path` (its `[safety]` checked too).
pub fn load(path: Option<&Path>) -> Result<ModelConfig, CliError> {
    Ok(load_all(path)?.model)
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
        let in_section = |key: &'static str| key.split_once('.').filter(|(s, _)| *s == section);
        for r in sma_model::RANGES {
            let Some((_, key)) = in_section(r.key) else {
                continue;
            };
            let v = table
                .and_then(|t| t.get(key))
                .unwrap_or_else(|| panic!("{} has a range but is not serialized", r.key));
            out.push_str(&format!(
                "# {}; allowed {} to {} [{}]\n{key} = {v}\n",
                r.meaning, r.min, r.max, r.unit
            ));
        }
        for l in ModelConfig::LIST_KEYS {
            let Some((_, key)) = in_section(l.key) else {
                continue;
            };
            let list = table
                .and_then(|t| t.get(key))
                .and_then(|v| v.as_array())
                .unwrap_or_else(|| panic!("{} is a list key but is not serialized", l.key));
            out.push_str(&format!(
                "# {}; allowed {} to {:e} each [{}]\n{key} = [\n",
                l.meaning, l.min, l.max, l.unit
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

// [safety]: the limits the host sends to a device on connect, read with the
// model by `sma_session::config`; kept here for the process.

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

fn render_safety(safety: &Safety) -> String {
    let value = toml::Value::try_from(safety).expect("the safety section serializes to TOML");
    let mut out = String::from(
        "\n# Device limits, sent to a device on --port when a session connects (with\n\
         # [supply] max_voltage_v). A device may refuse a limit above its hard\n\
         # ceiling; it never raises one.\n[safety]\n",
    );
    for k in SAFETY_KEYS {
        let v = value
            .get(k.key)
            .expect("documented safety key is serialized");
        out.push_str(&format!(
            "# {} [{}, {}–{}]\n{} = {v}\n",
            k.meaning, k.unit, k.min, k.max, k.key
        ));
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
        let mut documented: Vec<String> = sma_model::RANGES
            .iter()
            .map(|r| r.key.to_string())
            .collect();
        let lists: Vec<String> = ModelConfig::LIST_KEYS
            .iter()
            .map(|l| l.key.to_string())
            .collect();
        for l in ModelConfig::LIST_KEYS {
            let (section, name) = l.key.split_once('.').expect("dotted");
            let list = value[section][name].as_array().expect("a list");
            assert_eq!(list.len(), l.len, "{}", l.key);
        }
        documented.extend(lists);
        serialized.sort();
        documented.sort();
        assert_eq!(serialized, documented);
        let text = render(&cfg);
        // Every key is printed (in a section of SECTIONS), with its meaning.
        let printed: toml::Table = toml::from_str(&text).expect("parses");
        let mut printed: Vec<String> = printed
            .iter()
            .filter(|(section, _)| *section != "safety")
            .flat_map(|(section, t)| {
                let keys: Vec<String> = t
                    .as_table()
                    .expect("section")
                    .keys()
                    .map(|k| format!("{section}.{k}"))
                    .collect();
                keys
            })
            .collect();
        printed.sort();
        assert_eq!(printed, serialized, "every key is printed");
        for r in sma_model::RANGES {
            assert!(
                text.contains(&format!("# {}; allowed", r.meaning)),
                "{}",
                r.key
            );
        }
        let back = sma_session::config::parse(&text, Path::new("render.toml"))
            .expect("parses")
            .model;
        assert_eq!(back, cfg);
        // A set density, with masses of every size, reads back exactly.
        let mut set = cfg;
        for (k, c) in set.density.cells.iter_mut().enumerate() {
            *c = [0.0, 1.0 / 3.0, 2.5e-9, 7.0, 1e-4][k % 5];
        }
        set.density.lo_c = 24.125;
        let text = render(&set);
        assert!(text.contains("  0.0, # α 24.12–"), "{text}");
        let back = sma_session::config::parse(&text, Path::new("render.toml"))
            .expect("parses")
            .model;
        assert_eq!(back, set);
    }

    #[test]
    fn a_wrong_density_is_refused_naming_its_key() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("d.toml");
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
    }

    #[test]
    fn the_safety_section_is_documented_parsed_and_checked() {
        let text = render(&ModelConfig::default());
        let table: toml::Table = toml::from_str(&text).expect("parses");
        let safety: Safety =
            serde::Deserialize::deserialize(table["safety"].clone()).expect("safety");
        assert_eq!(safety, Safety::default());
        let keys: Vec<&str> = SAFETY_KEYS.iter().map(|k| k.key).collect();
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
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("c.toml");
        std::fs::write(
            &path,
            "[safety]\nmax_temperature_c = 60\n[supply]\nmax_voltage_v = 2.5\n",
        )
        .expect("write");
        assert_eq!(
            load_all(Some(&path)).expect("ok").safety.max_temperature_c,
            60.0
        );
        assert_eq!(load(Some(&path)).expect("model").supply.max_voltage_v, 2.5);
        std::fs::write(&path, "[safety]\nwatchdog_ms = 20\n").expect("write");
        let e = load_all(Some(&path)).expect_err("out of range").to_string();
        assert!(
            e.contains("[safety] watchdog_ms = 20") && e.contains("c.toml"),
            "{e}"
        );
        std::fs::write(&path, "[safety]\nmax_temp = 60\n").expect("write");
        let e = load_all(Some(&path)).expect_err("unknown key").to_string();
        assert!(e.contains("max_temp"), "{e}");
    }
}
