//! `sma virtual-daq` (a simulated rig on a pseudo-terminal) and `sma ports`.

use std::io::Write;
use std::path::Path;
use std::path::PathBuf;
use std::sync::atomic::Ordering;

use clap::Args;
use sma_model::ModelConfig;
use sma_model::SensorNoise;

use crate::error::CliError;

/// Serve the DAQ protocol on a pseudo-terminal, with a simulated wire.
///
/// Prints `device: PATH` as its first line, then serves until SIGINT or
/// SIGTERM. The wire is the `--config` one, so it may differ from the model
/// a learner uses.
#[derive(Debug, Args)]
pub struct VirtualDaqArgs {
    /// Also make a symbolic link at PATH to the pseudo-terminal. A stale
    /// link to a pseudo-terminal there is replaced; any other file is
    /// refused, never deleted.
    #[arg(long, value_name = "PATH")]
    link: Option<PathBuf>,
    /// Device seconds per real second (1000: a 15 s hold takes 15 ms).
    #[arg(long, default_value_t = 1.0, value_name = "X")]
    time_scale: f64,
    /// Add sensor noise: σ 0.005 % strain and 0.5 °C.
    #[arg(long)]
    noise: bool,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1, value_name = "S")]
    seed: u64,
    /// Serve a wire that is not the learner's model: `flexinol` or
    /// `dynalloy` (skewed Preisach hysteresis, phase-dependent resistance,
    /// latent heat, a drifting coolant, a stress shift, and sensor noise),
    /// or `ideal` (the default model). Replaces `--config`'s wire; see
    /// docs/sim-to-real.md for what each preset is.
    #[arg(long, value_name = "NAME", value_parser = crate::args::parse_rig)]
    preset: Option<sma_model::RigPreset>,
    /// With `--preset`: a variant of its wire, a configuration key set to
    /// a value (`physics.r_phase_resistance_rise=0.03`: an R-phase, the
    /// resistance–strain map made hysteretic; again for more; `sma config`
    /// lists the keys). Its hysteron density stays the preset's.
    #[arg(long, value_name = "KEY=VALUE")]
    preset_set: Vec<String>,
    /// Serves the wire without its position transducer: every sample's
    /// strain is NaN and standalone runs are refused (a self-sensing
    /// actuator's board; sessions that need a position sensor refuse it by
    /// name).
    #[arg(long)]
    no_position: bool,
    /// How the board reads the wire's voltage and current: `bench` (12-bit
    /// ADCs with noise, 16 readings averaged, a shunt, a 20 mA probe
    /// current at rest, a 2 ms front end: the default with sensor noise and
    /// on the realistic presets) or `exact` (the model's values, no probe:
    /// the default without noise). See docs/self-sensing.md.
    #[arg(long, value_enum, value_name = "KIND")]
    electrical: Option<Electrical>,
}

/// `--electrical`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Electrical {
    /// A bench DAQ's ADCs, shunt, probe and noise.
    Bench,
    /// The model's values.
    Exact,
}

/// The pairs of `--preset-set`, each key one of `sma config`'s.
fn preset_set(pairs: &[String]) -> Result<Vec<(&'static str, f64)>, CliError> {
    pairs
        .iter()
        .map(|kv| {
            let (k, v) = kv.split_once('=').ok_or_else(|| {
                CliError::Usage(format!("--preset-set {kv:?}: KEY=VALUE with a number"))
            })?;
            let key = ModelConfig::KEYS
                .iter()
                .copied()
                .find(|key| *key == k.trim())
                .ok_or_else(|| {
                    CliError::Usage(format!(
                        "--preset-set {kv:?}: {:?} is not a configuration key (`sma config` lists them)",
                        k.trim()
                    ))
                })?;
            let value = v.trim().parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| {
                CliError::Usage(format!("--preset-set {kv:?}: {:?} is not a finite number", v.trim()))
            })?;
            Ok((key, value))
        })
        .collect()
}

/// Sensor noise of `--noise`.
pub const NOISE: SensorNoise = sma_model::presets::BENCH_NOISE;

/// Runs `sma virtual-daq`.
pub fn run(cfg: &ModelConfig, args: &VirtualDaqArgs) -> Result<(), CliError> {
    if !(args.time_scale.is_finite() && args.time_scale > 0.0 && args.time_scale <= 1e6) {
        return Err(CliError::Usage(format!(
            "--time-scale {}: must be above 0 and at most 1e6",
            args.time_scale
        )));
    }
    let noise = match args.preset {
        Some(p) if p != sma_model::RigPreset::Ideal => NOISE,
        _ if args.noise => NOISE,
        _ => SensorNoise::default(),
    };
    let set = preset_set(&args.preset_set)?;
    if !set.is_empty() && args.preset.is_none() {
        return Err(CliError::Usage(
            "--preset-set: only with --preset (a --config file sets its own keys)".into(),
        ));
    }
    let device = match args.preset {
        Some(preset) => sma_daq::virtual_device::preset_variant_device(
            preset,
            &set,
            args.time_scale,
            noise,
            args.seed,
        ),
        None => sma_daq::virtual_device::virtual_device(cfg, args.time_scale, noise, args.seed),
    };
    let mut device = device.map_err(|source| CliError::Param {
        origin: if set.is_empty() {
            "device wire".into()
        } else {
            "--preset-set".into()
        },
        source,
    })?;
    device.board.set_position_sensor(!args.no_position);
    match args.electrical {
        Some(Electrical::Bench) => device
            .board
            .set_electrical_sensing(sma_model::ElectricalSensing::BENCH),
        Some(Electrical::Exact) => device
            .board
            .set_electrical_sensing(sma_model::ElectricalSensing::EXACT),
        None => {}
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::io("tokio runtime", e))?;
    let stop = crate::signals::stop_flag();
    let mut frames = 0;
    runtime.block_on(async {
        let (mut master, path) =
            sma_daq::virtual_device::pty().map_err(|e| CliError::io("pseudo-terminal", e))?;
        if let Some(link) = &args.link {
            replace_link(link)?;
            std::os::unix::fs::symlink(&path, link)
                .map_err(|e| CliError::io(link.display().to_string(), e))?;
        }
        let mut out = std::io::stdout().lock();
        writeln!(out, "device: {path}")
            .and_then(|()| out.flush())
            .map_err(|e| CliError::io("-", e))?;
        drop(out);
        eprintln!(
            "serving a simulated wire at {} × real time{}{}; Ctrl-C to stop",
            args.time_scale,
            if args.noise {
                ", with sensor noise"
            } else {
                ""
            },
            if args.no_position {
                ", without a position sensor"
            } else {
                ""
            }
        );
        let served = sma_daq::virtual_device::serve_counting(
            &mut master,
            &mut device,
            || stop.load(Ordering::Relaxed),
            &mut frames,
        )
        .await;
        if let Some(link) = &args.link {
            // Only our own link: another server may have replaced it meanwhile.
            if std::fs::read_link(link).is_ok_and(|t| t == Path::new(&path)) {
                let _ = std::fs::remove_file(link);
            }
        }
        served.map_err(|e| CliError::io(path.clone(), e))
    })?;
    eprintln!(
        "virtual DAQ stopped after {frames} frames from the host; the wire was left at {} V",
        device.voltage_v()
    );
    Ok(())
}

/// Makes room for `--link`: nothing there, or a symbolic link to a
/// pseudo-terminal (a stale one of an earlier `virtual-daq`) that is
/// removed. Anything else (a file, a directory, a link elsewhere) is the
/// user's and is refused, never deleted.
fn replace_link(link: &Path) -> Result<(), CliError> {
    let refuse = |what: &str| {
        CliError::Usage(format!(
            "--link {}: {what}; it is not removed (give another path, or remove it yourself)",
            link.display()
        ))
    };
    match std::fs::symlink_metadata(link) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(CliError::io(link.display().to_string(), e)),
        Ok(m) if m.file_type().is_symlink() => {
            let target = std::fs::read_link(link)
                .map_err(|e| CliError::io(link.display().to_string(), e))?;
            if target.starts_with("/dev/pts") {
                std::fs::remove_file(link).map_err(|e| CliError::io(link.display().to_string(), e))
            } else {
                Err(refuse(&format!(
                    "exists and is a link to {}, not to a pseudo-terminal",
                    target.display()
                )))
            }
        }
        Ok(m) if m.is_dir() => Err(refuse("exists and is a directory")),
        Ok(_) => Err(refuse("exists and is a file")),
    }
}

/// Runs `sma ports`.
pub fn ports() -> Result<(), CliError> {
    let ports = sma_daq::driver::list_ports();
    if ports.is_empty() {
        crate::outln!(
            "no serial ports found (a virtual device: `sma virtual-daq` prints its port)"
        )?;
    }
    for p in ports {
        crate::outln!("{p}")?;
    }
    Ok(())
}
