//! `sma calibrate`: the map from a wire's resistance to its strain from
//! two known strains, with no position sensor (docs/self-sensing.md).

use std::path::PathBuf;

use clap::Args;
use sma_model::{ModelConfig, Sensor};

use crate::args::PortArgs;
use crate::error::CliError;
use crate::output::write_json;

/// Calibrate the map from the wire's resistance (and thermocouple) to its
/// strain from two known strains, without a position sensor: the wire is
/// held at 0 V until it is cold and relaxed (`--cold-pct`), then at the
/// supply limit until it is hot and fully contracted (`--stroke-pct`, its
/// rated or once-measured stroke), then left at 0 V. Two points determine
/// the map's offset and its slope in the resistance; the resistance's
/// temperature coefficient is measured on the cold wire warmed short of
/// its transformation (`--warm-k`: one strain at two temperatures), or with
/// `--warm-k 0` taken from the configuration's `[physics]
/// resistance_tc_per_c`. Everything else
/// the map of a record determines (`sma adapt --sensor`, `sma fit
/// --sensor`) is taken as linear. The map is written to `--out` (JSON, what
/// `sma test --sensing` reads) and, with `--policy`, into that policy (what
/// `sma test --sensor` reads without `--sensing`).
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    #[command(flatten)]
    port: PortArgs,
    /// The sensor the map reads: `resistance` or `resistance+temperature`.
    #[arg(long, value_name = "SENSOR", value_parser = crate::args::parse_sensor)]
    sensor: Sensor,
    /// The strain of the cold, relaxed wire, % (at 0 V).
    #[arg(
        long,
        default_value_t = 0.0,
        allow_negative_numbers = true,
        value_name = "PCT"
    )]
    cold_pct: f64,
    /// The strain of the hot, fully contracted wire at the supply limit, %
    /// (its stroke). Default: the configuration's `preisach.strain_max`.
    #[arg(long, allow_negative_numbers = true, value_name = "PCT")]
    stroke_pct: Option<f64>,
    /// How long each end is held before it is read, device seconds.
    #[arg(long, default_value_t = 30.0, value_name = "S")]
    settle_s: f64,
    /// The cold wire is also read warmed by this much above the coolant
    /// (by the configuration's thermal model), short of its transformation
    /// and so at the same strain: the two cold readings measure the
    /// resistance's temperature coefficient. 0: take it from the
    /// configuration instead.
    #[arg(long, default_value_t = 15.0, value_name = "KELVIN")]
    warm_k: f64,
    /// Write the map here (JSON).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Also write the map into this policy file (its `metadata.sensing`).
    #[arg(long, value_name = "POLICY.json")]
    policy: Option<PathBuf>,
}

/// Runs `sma calibrate`.
pub fn run(cfg: &ModelConfig, args: &CalibrateArgs) -> Result<(), CliError> {
    let usage = |m: String| CliError::Usage(m);
    if !args.sensor.is_resistive() {
        return Err(usage(format!(
            "--sensor {}: a position sensor needs no map (use resistance or resistance+temperature)",
            args.sensor.name()
        )));
    }
    if args.port.port.is_none() {
        return Err(sma_session::sensing::SenseError::NotADevice {
            sensor: args.sensor.name(),
        }
        .into());
    }
    if !(args.settle_s.is_finite() && args.settle_s > 0.0 && args.settle_s <= 3600.0) {
        return Err(usage(format!(
            "--settle-s {}: must be above 0 and at most 3600 s",
            args.settle_s
        )));
    }
    let cold = args.cold_pct / 100.0;
    let hot = args.stroke_pct.unwrap_or(cfg.preisach.strain_max * 100.0) / 100.0;
    if !(cold.is_finite() && hot.is_finite() && hot - cold >= 1e-3) {
        return Err(usage(format!(
            "--cold-pct {} and --stroke-pct {}: the stroke must be at least 0.1 % above the cold strain",
            args.cold_pct,
            hot * 100.0
        )));
    }
    crate::atomic::check_flags(&[
        ("--out", Some(args.out.as_path())),
        ("--policy", args.policy.as_deref()),
    ])?;
    let policy = args
        .policy
        .as_deref()
        .map(|p| {
            sma_rl::policy::Policy::load(p).map_err(|e| CliError::Usage(format!("--policy {e}")))
        })
        .transpose()?;
    let mut plant = super::plant::open(cfg, &args.port, args.settle_s, Default::default(), 0)?;
    let max_v = sma_rl::plant::Plant::max_voltage_v(&plant);
    let thermal = cfg.wire.thermal();
    let warm_v = (args.warm_k > 0.0)
        .then(|| thermal.voltage_for_steady_state(thermal.ambient_c + args.warm_k))
        .flatten()
        .map(|v| v.min(max_v));
    let held = (|| {
        let at_cold = plant.hold_for(0.0, args.settle_s)?;
        let at_warm = warm_v
            .map(|v| plant.hold_for(v, args.settle_s))
            .transpose()?;
        plant.hold_for(0.0, args.settle_s)?;
        let at_hot = plant.hold_for(max_v, args.settle_s)?;
        plant.hold_for(0.0, 1.0)?;
        Ok::<_, sma_session::PlantError>((at_cold, at_warm, at_hot))
    })();
    plant.rest();
    let (at_cold, at_warm, at_hot) = held?;
    let tc = at_warm
        .as_ref()
        .and_then(|w| sma_session::sensing::temperature_coefficient(args.sensor, &at_cold, w, cfg));
    if warm_v.is_some() && tc.is_none() {
        eprintln!(
            "calibrate: the warmed reading is not 5 °C above the cold one: the temperature coefficient is the configuration's ({} /°C)",
            cfg.physics.resistance_tc_per_c
        );
    }
    let map = sma_session::sensing::two_point(args.sensor, (&at_cold, cold), (&at_hot, hot), tc, cfg)
        .ok_or_else(|| {
            usage(format!(
                "{}: the resistance at 0 V ({}) and at {max_v} V ({}) do not differ by 0.5 % (or were not measured): the wire's strain cannot be read from it",
                args.port.port.as_deref().unwrap_or_default(),
                ohms(&at_cold),
                ohms(&at_hot),
            ))
        })?;
    let value = serde_json::to_value(map).map_err(|e| CliError::Plant(e.to_string()))?;
    write_json(&args.out, &value)?;
    if let (Some(path), Some(mut p)) = (&args.policy, policy) {
        p.metadata.sensing = Some(map);
        let text = serde_json::to_vec_pretty(&p).map_err(|e| CliError::Plant(e.to_string()))?;
        crate::atomic::write(path, &text)?;
    }
    crate::outln!(
        "calibrated ({}, two points): {} at {:.1} °C is {:.3} %, {} at {:.1} °C is {:.3} %; temperature coefficient {:.3e} /°C ({}); map → {}{}",
        args.sensor.name(),
        ohms(&at_cold),
        at_cold.temperature_c,
        cold * 100.0,
        ohms(&at_hot),
        at_hot.temperature_c,
        hot * 100.0,
        map.estimator.tc_per_c,
        if tc.is_some() {
            "measured on the cold wire"
        } else {
            "the configuration's"
        },
        args.out.display(),
        args.policy
            .as_ref()
            .map_or(String::new(), |p| format!(" and {}", p.display()))
    )
}

fn ohms(o: &sma_rl::plant::Observation) -> String {
    o.current_a
        .filter(|i| i.abs() >= 1e-3)
        .map_or("no resistance".into(), |i| {
            format!("{:.4} Ω", o.wire_voltage_v() / i)
        })
}
