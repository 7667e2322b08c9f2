//! `sma bench`: nanoseconds per call of the model's hot paths.
//!
//! Each figure is the median of several timed batches over a fixed,
//! deterministic input sequence; build with `--release` for meaningful
//! numbers.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use serde_json::json;
use sma_model::{Hysteresis, ModelConfig, Preisach, TanhHysteresis, Wire};

use super::{PREISACH_MEMORY, TANH_MEMORY, validate};
use crate::error::CliError;
use crate::output::write_json;

/// Benchmark the model.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Also write the figures as JSON to FILE (`-` for standard output).
    /// `--json` alone or `--json -`: to standard output, the one-line
    /// summary then on standard error.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "-")]
    json: Option<PathBuf>,
    /// Timed batches per figure (the median is reported).
    #[arg(long, default_value_t = 7, value_name = "N")]
    batches: usize,
    /// Calls per batch.
    #[arg(long, default_value_t = 1 << 20, value_name = "N")]
    size: usize,
}

/// A deterministic temperature walk with frequent reversals over 20–110 °C.
fn temperatures(n: usize) -> Vec<f64> {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n).map(|_| 20.0 + 90.0 * next()).collect()
}

/// Median ns per item over `batches` runs of `f` on all `items`.
fn ns_per<T: Copy>(batches: usize, items: &[T], mut f: impl FnMut(T)) -> f64 {
    let mut per = Vec::with_capacity(batches);
    for _ in 0..batches.max(1) {
        let t = Instant::now();
        for &x in items {
            f(x);
        }
        per.push(t.elapsed().as_secs_f64() * 1e9 / items.len() as f64);
    }
    per.sort_by(f64::total_cmp);
    per[per.len() / 2]
}

/// Runs `sma bench`.
pub fn run(cfg: &ModelConfig, args: &BenchArgs) -> Result<(), CliError> {
    crate::atomic::check_flags(&[("--json", args.json.as_deref())])?;
    if args.batches == 0 {
        return Err(CliError::Usage("--batches 0: must be at least 1".into()));
    }
    if args.size == 0 {
        return Err(CliError::Usage("--size 0: must be at least 1".into()));
    }
    if cfg!(debug_assertions) {
        eprintln!(
            "warning: this is a debug build; use `cargo run --release -- bench` for real figures"
        );
    }
    let temps = temperatures(args.size);
    let volts: Vec<f64> = temps
        .iter()
        .map(|t| (t - 20.0) / 90.0 * cfg.supply.max_voltage_v)
        .collect();

    let mut tanh = TanhHysteresis::<TANH_MEMORY>::new(cfg.tanh, 21.0);
    let tanh_ns = ns_per(args.batches, &temps, |t| {
        black_box(tanh.update(black_box(t)));
    });

    let mut preisach =
        Box::new(Preisach::<PREISACH_MEMORY>::new(cfg.preisach, 21.0).expect("validated"));
    let preisach_ns = ns_per(args.batches, &temps, |t| {
        black_box(preisach.update(black_box(t)));
    });

    let mut wire = Wire::new(
        cfg.wire,
        TanhHysteresis::<TANH_MEMORY>::new(cfg.tanh, cfg.wire.ambient_c),
    )
    .expect("validated");
    let hold_ns = ns_per(args.batches, &volts, |v| {
        black_box(wire.hold(black_box(v), 15.0).expect("valid hold"));
    });

    let loop_temps = validate::major_loop();
    let loops: Vec<()> = vec![(); (args.size / validate::MAJOR_LOOP_POINTS).clamp(1, 200)];
    let major_ms = ns_per(args.batches, &loops, |()| {
        preisach.reset_martensite(21.0);
        for &t in &loop_temps {
            black_box(preisach.update(black_box(t)));
        }
    }) / 1e6;

    let transitions_per_s = learning_throughput(cfg, args.size)?;
    let daq = daq_figures(cfg).map_err(|e| CliError::Plant(format!("DAQ benchmark: {e}")))?;

    crate::outln!("{:<28} {:>12} {:>10}", "figure", "measured", "target")?;
    for (name, value, unit, target) in [
        ("tanh update", tanh_ns, "ns", "≤ 50 ns"),
        ("wire hold (tanh)", hold_ns, "ns", "≤ 100 ns"),
        ("Preisach update", preisach_ns, "ns", "≤ 1000 ns"),
        ("Preisach major loop (1000 pt)", major_ms, "ms", "≤ 1 ms"),
        ("learning transitions", transitions_per_s, "/s", ""),
        ("DAQ round trip p50 (pty)", daq.p50_us, "µs", ""),
        ("DAQ round trip p99 (pty)", daq.p99_us, "µs", ""),
        ("DAQ streamed frames (pty)", daq.frames_per_s, "/s", ""),
    ] {
        let shown = match unit {
            "ns" => format!("{value:>9.1} ns"),
            "ms" => format!("{value:>9.4} ms"),
            _ => format!("{value:>9.0} {unit}"),
        };
        crate::outln!("{name:<28} {shown} {target:>10}")?;
    }

    if let Some(path) = &args.json {
        write_json(
            path,
            &json!({
                "tanh_update_ns": tanh_ns,
                "wire_hold_ns": hold_ns,
                "preisach_update_ns": preisach_ns,
                "preisach_major_loop_ms": major_ms,
                "learn_transitions_per_s": transitions_per_s,
                "daq_round_trip_p50_us": daq.p50_us,
                "daq_round_trip_p99_us": daq.p99_us,
                "daq_stream_frames_per_s": daq.frames_per_s,
                "debug_build": cfg!(debug_assertions),
            }),
        )?;
    }
    Ok(())
}

/// Learning throughput: plant transitions per second of a learning run on
/// the simulated wire (each one updates every goal cell).
fn learning_throughput(cfg: &ModelConfig, size: usize) -> Result<f64, CliError> {
    let learn_cfg = sma_rl::learn::LearnConfig {
        episodes: (size as u64 / 10).max(100),
        ..Default::default()
    };
    let disc = sma_rl::space::Discretisation::new(
        sma_rl::space::Space::VoltageStrain,
        cfg.supply.max_voltage_v,
        (cfg.preisach.strain_min, cfg.preisach.strain_max),
        learn_cfg.tolerance,
        None,
    );
    let mut table = sma_rl::learn::QTable::new(disc, 0.95);
    let mut plant = super::plant::AnyPlant::model(cfg, 15.0, Default::default(), 1)?;
    let t = Instant::now();
    let outcome = sma_rl::learn::learn(
        &mut plant,
        &mut table,
        &learn_cfg,
        &mut sma_rl::learn::Silent,
    )
    .map_err(|e| CliError::Plant(e.to_string()))?;
    Ok(outcome.plant_actions as f64 / t.elapsed().as_secs_f64())
}

struct DaqFigures {
    p50_us: f64,
    p99_us: f64,
    frames_per_s: f64,
}

/// Round-trip latency of `ReadSample` and the streamed frame rate, host
/// driver to virtual device over a pseudo-terminal, both in this process.
/// The device runs at 20× so that the protocol's highest stream rate
/// ([`sma_daq::protocol::MAX_STREAM_HZ`] of device time) is the most its
/// link is trusted with, 20,000 samples per wall-clock second.
fn daq_figures(cfg: &ModelConfig) -> Result<DaqFigures, String> {
    use sma_daq::protocol::Request;
    let device = sma_daq::virtual_device::Running::start(cfg, 20.0).map_err(|e| e.to_string())?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    rt.block_on(async {
        let mut daq = sma_daq::driver::Daq::connect(
            &device.path,
            115_200,
            std::time::Duration::from_millis(500),
        )
        .await
        .map_err(|e| e.to_string())?;
        let mut rtt = Vec::with_capacity(2000);
        for _ in 0..2000 {
            let t = Instant::now();
            daq.request(&Request::ReadSample)
                .await
                .map_err(|e| e.to_string())?;
            rtt.push(t.elapsed().as_secs_f64() * 1e6);
        }
        rtt.sort_by(f64::total_cmp);
        daq.start_stream(f64::from(sma_daq::protocol::MAX_STREAM_HZ))
            .await
            .map_err(|e| e.to_string())?;
        let t = Instant::now();
        let mut frames = 0u64;
        while t.elapsed().as_secs_f64() < 1.0 {
            if daq
                .next_sample()
                .await
                .map_err(|e| e.to_string())?
                .is_some()
            {
                frames += 1;
            }
            if frames.is_multiple_of(2000) {
                daq.request(&Request::Heartbeat)
                    .await
                    .map_err(|e| e.to_string())?;
            }
        }
        let frames_per_s = frames as f64 / t.elapsed().as_secs_f64();
        daq.stop_stream().await.map_err(|e| e.to_string())?;
        Ok(DaqFigures {
            p50_us: rtt[rtt.len() / 2],
            p99_us: rtt[rtt.len() * 99 / 100],
            frames_per_s,
        })
    })
}
