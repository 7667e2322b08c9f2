//! `sma fit`: identify a wire's constants from its data.

mod density;
mod hysteresis;
mod sensing;
mod thermal;

use density::fit_density_arm;
use hysteresis::{Curve, fit_preisach_arm, fit_tanh_arm, plot_fits};
use thermal::fit_thermal_arm;

use std::path::{Path, PathBuf};

use clap::Args;
use serde_json::json;
use sma_model::fit::{FitError, STRAIN_TOLERANCE, StrainResiduals};
use sma_model::{ModelConfig, Preisach, TanhHysteresis};

use crate::error::CliError;
use crate::output::{Output, write_json};
use crate::readlog::SessionLog;

/// Fit the tanh constants (Eq. 11–12), the Preisach constants (Ch. V), a
/// Preisach hysteron density (`--model density`) and the heat balance of a
/// real wire to a record, and write a configuration that `--config` accepts.
///
/// The record is a CSV with `temperature_c,strain_pct` columns (and
/// `t_s,voltage_v` for the thermal fit), as `sma sim` writes, or an MCAP
/// log's `/sma/samples`. Heating and cooling are read from the commanded
/// voltages (a hold above the previous one heats), which sensor noise cannot
/// flip; a sweep without voltages uses its temperatures.
///
/// The thermal fit reads the settled end of every hold for the coolant
/// temperature (holds at 0 V), `K0 = R_M·hA` and the ratio
/// `R_A/R_M` in `V²/(T − T∞) = K0 (1 + (R_A/R_M − 1) ξ)`, ξ the austenite
/// fraction from the strain (and the resistance's temperature coefficient
/// where the record determines it); the time constant from holds that do
/// not change phase, where latent heat cannot lengthen it, hence the
/// convection and `R_M`; and the latent heat by replaying the holds that
/// transform on the fitted wire. What the record cannot determine is said
/// and left as configured (convection) or off (ratio 1, latent heat 0).
///
/// Every fit reports its largest and RMS residual (strain in %,
/// temperature in °C) and how many points are more than 0.05 % strain off.
/// Constants not fitted keep their values from `--config` (or the
/// defaults). Nothing is written for a record whose `t_s` goes backwards
/// (naming the row), a fit whose RMS error is above 0.25 of the strain
/// range (tanh, Preisach) or 10 °C (thermal), or a fitted constant outside
/// its physical range (naming the key and value).
#[derive(Debug, Args)]
pub struct FitArgs {
    /// The record (`.csv` or `.mcap`).
    #[arg(long, value_name = "FILE")]
    data: PathBuf,
    /// What to fit.
    #[arg(long, value_enum, default_value_t = What::All)]
    model: What,
    /// Write the fitted configuration (TOML) here.
    #[arg(long, value_name = "PARAMS.toml")]
    out: Option<PathBuf>,
    /// Write the report as JSON.
    /// `--json` alone or `--json -`: to standard output, the one-line
    /// summary then on standard error.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "-")]
    json: Option<PathBuf>,
    /// Plot the data against the fitted model (`.svg` or `.png`).
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
    /// The `--sample` a device record was made with (`sma sim --port DEV
    /// --sample S`), s. A device's samples are spaced by it plus the link's
    /// latency, so without it the fit cannot tell when each voltage was
    /// switched on, and reads each transient from its hold's first sample
    /// only (often too little for the time constant). An evenly spaced
    /// record (a simulation) needs none.
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    sample: Option<f64>,
    /// Also identify the map from the wire's resistance (and thermocouple,
    /// for `resistance+temperature`) to its strain, from a record with a
    /// measured current (a device's MCAP log, or a CSV with `current_a`
    /// and `measured_voltage_v` columns) in which a position sensor
    /// measured the strain (docs/self-sensing.md). Written to
    /// `--sensing-out`.
    #[arg(long, value_name = "SENSOR", value_parser = crate::args::parse_sensor, requires = "sensing_out")]
    sensor: Option<sma_model::Sensor>,
    /// Write the resistance-to-strain map of `--sensor` here (JSON; `sma
    /// test --sensing` reads it).
    #[arg(long, value_name = "FILE", requires = "sensor")]
    sensing_out: Option<PathBuf>,
}

impl FitArgs {
    /// Every model fitted to `data`, the configuration written to `out`
    /// (what `sma adapt` runs).
    pub fn new(data: PathBuf, out: PathBuf) -> Self {
        Self {
            data,
            model: What::All,
            out: Some(out),
            json: None,
            plot: None,
            sample: None,
            sensor: None,
            sensing_out: None,
        }
    }
}

/// `--model`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum What {
    /// Tanh hysteresis from temperature–strain data.
    Tanh,
    /// Modified Preisach model (transformation temperatures, strain range)
    /// from temperature–strain data.
    Preisach,
    /// Thermal constants from voltage–temperature data (needs samples within holds).
    Thermal,
    /// A Preisach hysteron density on a 16 × 16 grid (the `[density]`
    /// section) and the strain range, by non-negative least squares, from
    /// temperature–strain data that heats and cools through the
    /// transformation (best: first-order reversal curves, `sma sim --plan
    /// forc`); noisy temperatures are made monotone between voltage changes
    /// first. With `[density]` written, learn, test and sim run this model
    /// instead of tanh.
    Density,
    /// All four (Preisach, density and thermal are skipped, with the
    /// reason, where the data cannot determine them).
    All,
}

struct Record {
    t_s: Vec<f64>,
    voltage_v: Vec<f64>,
    temperature_c: Vec<f64>,
    strain: Vec<f64>,
    /// Measured voltage across the wire and current, where recorded (else NaN).
    measured_voltage_v: Vec<f64>,
    current_a: Vec<f64>,
}

fn read(path: &Path) -> Result<Record, CliError> {
    let mut r = Record {
        t_s: vec![],
        voltage_v: vec![],
        temperature_c: vec![],
        strain: vec![],
        measured_voltage_v: vec![],
        current_a: vec![],
    };
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
    {
        for m in SessionLog::read(path)?.messages(crate::log::SAMPLES) {
            r.t_s.push(m.f64("t_s"));
            r.voltage_v.push(m.f64("voltage_v"));
            r.temperature_c.push(m.f64("temperature_c"));
            // The position sensor's, where a session closed its loop on an
            // estimate beside it.
            let position = m.f64("position_strain_pct");
            r.strain.push(
                if position.is_finite() {
                    position
                } else {
                    m.f64("strain_pct")
                } / 100.0,
            );
            r.measured_voltage_v.push(m.f64("measured_voltage_v"));
            r.current_a.push(m.f64("current_a"));
        }
        return Ok(r);
    }
    let mut c = crate::readlog::read_csv(
        path,
        &["temperature_c"],
        &[
            "t_s",
            "voltage_v",
            "strain_pct",
            "measured_voltage_v",
            "current_a",
        ],
    )
    .map_err(|e| CliError::Usage(format!("--data {e}")))?;
    r.temperature_c = c.remove("temperature_c").unwrap_or_default();
    let n = r.temperature_c.len();
    let mut column = |name: &str| c.remove(name).unwrap_or_else(|| vec![f64::NAN; n]);
    r.t_s = column("t_s");
    r.voltage_v = column("voltage_v");
    r.strain = column("strain_pct")
        .into_iter()
        .map(|p| p / 100.0)
        .collect();
    r.measured_voltage_v = column("measured_voltage_v");
    r.current_a = column("current_a");
    Ok(r)
}

/// Largest RMS error of a tanh or Preisach fit that is still a fit, as a
/// fraction of the strain range (the thesis' fits: 0.03 and 0.14). Above
/// it the record does not follow the model, and nothing is written.
pub const MAX_RMS_NORMALIZED: f64 = 0.25;
/// Largest RMS error of a thermal fit that is still a fit, °C (a
/// thermocouple's noise is well below 1 °C).
pub const MAX_THERMAL_RMS_C: f64 = 10.0;

/// Refuses a record whose time column goes backwards: the fits assume
/// samples in time order. `row` counts as the file does: CSV lines from 2
/// (after the header), MCAP samples from 1.
fn check_time_order(path: &Path, t_s: &[f64]) -> Result<(), CliError> {
    let csv = !path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    let mut last: Option<(usize, f64)> = None;
    for (i, &t) in t_s.iter().enumerate().filter(|(_, t)| t.is_finite()) {
        if let Some((j, before)) = last {
            if t < before {
                let (row, prev) = if csv {
                    (format!("line {}", i + 2), format!("line {}", j + 2))
                } else {
                    (format!("sample {}", i + 1), format!("sample {}", j + 1))
                };
                return Err(CliError::Usage(format!(
                    "--data {}: {row}: t_s {t} s is before {prev}'s {before} s; a record must be \
                     in time order (this one is reversed or shuffled)",
                    path.display()
                )));
            }
        }
        last = Some((i, t));
    }
    Ok(())
}

/// Refuses a fit whose RMS error is above `max`.
fn check_rms(path: &Path, what: &str, rms: f64, max: f64, unit: &str) -> Result<(), CliError> {
    if rms.is_finite() && rms <= max {
        return Ok(());
    }
    Err(CliError::Usage(format!(
        "--data {}: {what} fit has an RMS error of {}{unit}, above the {max}{unit} a usable fit \
         has: the record does not follow the model (check its columns and units); nothing written",
        path.display(),
        if rms.abs() < 1e6 {
            format!("{rms:.3}")
        } else {
            format!("{rms:.3e}")
        }
    )))
}

/// Strain in percent for reports.
fn pct(strain: f64) -> f64 {
    strain * 100.0
}

/// The residual part of a hysteresis fit's report line and JSON.
fn strain_report(r: &StrainResiduals) -> (String, serde_json::Value) {
    (
        format!(
            "residual max {:.4} %, RMS {:.4} %, {} of {} points off by more than {} %",
            pct(r.max),
            pct(r.rms),
            r.over_tolerance,
            r.points,
            pct(STRAIN_TOLERANCE)
        ),
        json!({"max_residual_pct": pct(r.max), "rms_residual_pct": pct(r.rms),
               "points_over_0_05_pct": r.over_tolerance}),
    )
}

/// Adds the keys of `extra` (an object) to `into` (an object).
fn merge(into: &mut serde_json::Value, extra: serde_json::Value) {
    if let (Some(a), serde_json::Value::Object(b)) = (into.as_object_mut(), extra) {
        a.extend(b);
    }
}

/// The fitted hysteresis a replay runs on.
enum Fitted {
    Tanh(Box<TanhHysteresis<64>>),
    Preisach(Box<Preisach<64>>),
}

/// A fit that failed, naming the record.
fn fail(args: &FitArgs, what: &str, e: FitError) -> CliError {
    CliError::Usage(format!("--data {}: {what}: {e}", args.data.display()))
}

/// Whether `--model all` goes on without a fit that failed with `e`. A
/// constant outside its physical range ends the fit whatever `--model` is:
/// the record does not describe a wire, and nothing is written.
fn skippable(args: &FitArgs, e: &FitError) -> bool {
    args.model == What::All && !matches!(e, FitError::OutOfRange(_))
}

/// Refuses flags that cannot work before anything is read.
fn check_args(args: &FitArgs) -> Result<(), CliError> {
    crate::atomic::check_flags(&[
        ("--out", args.out.as_deref()),
        ("--json", args.json.as_deref()),
        ("--plot", args.plot.as_deref()),
    ])?;
    match args.sample {
        Some(s) if !(s.is_finite() && s > 0.0) => Err(CliError::Usage(format!(
            "--sample {s}: must be a positive number of seconds"
        ))),
        _ => Ok(()),
    }
}

/// Runs `sma fit`: reads the record, fits what `--model` asks for, and
/// writes the configuration, the JSON report and the plot.
pub fn run(cfg: &ModelConfig, args: &FitArgs) -> Result<(), CliError> {
    check_args(args)?;
    let data = read(&args.data)?;
    check_time_order(&args.data, &data.t_s)?;
    let curve = Curve::of(&data);
    let mut out_cfg = *cfg;
    let mut report = serde_json::Map::new();
    let wants = |m: What| args.model == m || args.model == What::All;
    let tanh = if wants(What::Tanh) {
        Some(fit_tanh_arm(args, &curve, &mut out_cfg, &mut report)?)
    } else {
        None
    };
    let preisach = if wants(What::Preisach) {
        fit_preisach_arm(args, &curve, &mut out_cfg, &mut report)?
    } else {
        None
    };
    let density = if wants(What::Density) {
        let tanh = tanh.as_ref().map(|t| (t, curve.starts_heating));
        fit_density_arm(
            cfg,
            args,
            &data,
            &curve.points,
            tanh,
            &mut out_cfg,
            &mut report,
        )?
    } else {
        None
    };
    if let (Some(sensor), Some(path)) = (args.sensor, &args.sensing_out) {
        sensing::fit_sensing_arm(cfg, args, &data, sensor, path, &mut report)?;
    }
    if wants(What::Thermal) {
        let hysteresis = (tanh.as_ref(), preisach.as_ref());
        fit_thermal_arm(cfg, args, &data, hysteresis, &mut out_cfg, &mut report)?;
    }
    out_cfg.validate().map_err(|source| CliError::Param {
        origin: "fitted configuration".into(),
        source,
    })?;
    if let Some(path) = &args.out {
        let mut o = Output::create(path)?;
        o.line(&format!(
            "# Fitted by `sma fit` from {} ({}).",
            args.data.display(),
            report.keys().cloned().collect::<Vec<_>>().join(", ")
        ))?;
        o.line(&crate::config::render(&out_cfg))?;
        o.finish()?;
    }
    if let Some(path) = &args.json {
        write_json(path, &serde_json::Value::Object(report))?;
    }
    if let Some(path) = &args.plot {
        let fits = (tanh.as_ref(), preisach.as_ref(), density.as_ref());
        plot_fits(path, &curve, fits, &out_cfg)?;
    }
    Ok(())
}
