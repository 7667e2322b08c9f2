//! `sma validate`: the tanh model against the modified Preisach model
//! (thesis Ch. V), on the major loop and on a set of minor loops.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use serde_json::json;
use sma_model::{Hysteresis, ModelConfig, Preisach, PreisachPlane, TanhHysteresis};

use super::{PREISACH_MEMORY, TANH_MEMORY};
use crate::error::CliError;
use crate::output::write_json;

/// Compare tanh with Preisach.
///
/// The error is normalized by the strain range (the thesis' metric; it
/// reports 0.03 for tanh and 0.14 for modified Preisach against its rig).
#[derive(Debug, Args)]
pub struct ValidateArgs {
    /// Also write the figures as JSON to FILE (`-` for standard output).
    /// `--json` alone or `--json -`: to standard output, the one-line
    /// summary then on standard error.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "-")]
    json: Option<PathBuf>,
    /// Temperature step along the minor-loop paths, °C.
    #[arg(long, default_value_t = 0.25, value_name = "C")]
    step: f64,
}

/// Points of the timed major loop.
pub const MAJOR_LOOP_POINTS: usize = 1000;

/// The minor-loop paths, °C: first-order reversals on both branches, and
/// nested loops.
pub const MINOR_PATHS: &[&[f64]] = &[
    &[21.0, 62.0, 45.0, 100.0, 21.0],
    &[21.0, 100.0, 50.0, 65.0, 21.0],
    &[21.0, 70.0, 40.0, 60.0, 48.0, 100.0, 21.0],
    &[21.0, 100.0, 45.0, 58.0, 52.0, 21.0],
    &[21.0, 56.0, 50.0, 64.0, 42.0, 21.0],
];

/// The 1,000-point major loop: 21 → 100 → 21 °C.
pub fn major_loop() -> Vec<f64> {
    let half = MAJOR_LOOP_POINTS / 2;
    let up = (0..half).map(|k| 21.0 + 79.0 * k as f64 / (half - 1) as f64);
    let down = (0..half).map(|k| 100.0 - 79.0 * k as f64 / (half - 1) as f64);
    up.chain(down).collect()
}

fn path_points(path: &[f64], step: f64) -> Vec<f64> {
    let mut out = vec![path[0]];
    for w in path.windows(2) {
        let n = ((w[1] - w[0]).abs() / step).ceil().max(1.0) as usize;
        out.extend((1..=n).map(|k| w[0] + (w[1] - w[0]) * k as f64 / n as f64));
    }
    out
}

struct Errors {
    max: f64,
    sum_sq: f64,
    n: usize,
}

fn compare(cfg: &ModelConfig, temps: &[f64]) -> Errors {
    let mut tanh = TanhHysteresis::<TANH_MEMORY>::new(cfg.tanh, temps[0]);
    let mut preisach =
        Box::new(Preisach::<PREISACH_MEMORY>::new(cfg.preisach, temps[0]).expect("validated"));
    let range = cfg.preisach.strain_max - cfg.preisach.strain_min;
    let mut e = Errors {
        max: 0.0,
        sum_sq: 0.0,
        n: 0,
    };
    for &t in temps {
        let d = (tanh.update(t) - preisach.update(t)).abs() / range;
        e.max = e.max.max(d);
        e.sum_sq += d * d;
        e.n += 1;
    }
    e
}

/// Median wall time of `f`, ms, over repeated runs (at least 0.2 s in all).
fn time_ms(mut f: impl FnMut()) -> f64 {
    let mut runs = Vec::new();
    let begin = Instant::now();
    while runs.len() < 5 || (begin.elapsed().as_secs_f64() < 0.2 && runs.len() < 100_000) {
        let t = Instant::now();
        f();
        runs.push(t.elapsed().as_secs_f64() * 1e3);
    }
    runs.sort_by(f64::total_cmp);
    runs[runs.len() / 2]
}

/// Runs `sma validate`.
pub fn run(cfg: &ModelConfig, args: &ValidateArgs) -> Result<(), CliError> {
    crate::atomic::check_flags(&[("--json", args.json.as_deref())])?;
    if !(args.step.is_finite() && args.step > 0.0) {
        return Err(CliError::Usage(format!(
            "--step {}: must be a positive number",
            args.step
        )));
    }
    let major_temps = major_loop();
    let major = compare(cfg, &major_temps);
    let mut all = Errors {
        max: major.max,
        sum_sq: major.sum_sq,
        n: major.n,
    };
    let mut minor = Vec::new();
    for path in MINOR_PATHS {
        let e = compare(cfg, &path_points(path, args.step));
        all.max = all.max.max(e.max);
        all.sum_sq += e.sum_sq;
        all.n += e.n;
        minor.push((path, e));
    }
    let rms = |e: &Errors| (e.sum_sq / e.n as f64).sqrt();

    let mut tanh = TanhHysteresis::<TANH_MEMORY>::new(cfg.tanh, 21.0);
    let tanh_ms = time_ms(|| {
        tanh.reset_martensite(21.0);
        for &t in &major_temps {
            black_box(tanh.update(black_box(t)));
        }
    });
    let mut preisach =
        Box::new(Preisach::<PREISACH_MEMORY>::new(cfg.preisach, 21.0).expect("validated"));
    let preisach_ms = time_ms(|| {
        preisach.reset_martensite(21.0);
        for &t in &major_temps {
            black_box(preisach.update(black_box(t)));
        }
    });
    let build_ms = time_ms(|| {
        black_box(Box::new(
            PreisachPlane::new(black_box(&cfg.preisach)).expect("validated"),
        ));
    });

    crate::outln!(
        "tanh (Eq. 11–12) vs modified Preisach (Ch. V), error normalized by the strain range"
    )?;
    crate::outln!(
        "{:<44} {:>8} {:>8} {:>7}",
        "path (°C)",
        "max",
        "RMS",
        "points"
    )?;
    crate::outln!(
        "{:<44} {:>8.4} {:>8.4} {:>7}",
        "major loop 21→100→21",
        major.max,
        rms(&major),
        major.n
    )?;
    for (path, e) in &minor {
        let name = path
            .iter()
            .map(|t| format!("{t}"))
            .collect::<Vec<_>>()
            .join("→");
        crate::outln!("{:<44} {:>8.4} {:>8.4} {:>7}", name, e.max, rms(e), e.n)?;
    }
    crate::outln!(
        "{:<44} {:>8.4} {:>8.4} {:>7}",
        "all",
        all.max,
        rms(&all),
        all.n
    )?;
    crate::outln!(
        "major loop at {MAJOR_LOOP_POINTS} points: tanh {tanh_ms:.4} ms, Preisach {preisach_ms:.4} ms \
         (+ {build_ms:.3} ms to build its plane once); thesis, in MATLAB: 144 s for Preisach"
    )?;

    if let Some(path) = &args.json {
        let report = json!({
            "max_normalized_error": all.max,
            "rms_normalized_error": rms(&all),
            "major_loop": {"max_normalized_error": major.max, "rms_normalized_error": rms(&major), "points": major.n},
            "minor_loops": minor.iter().map(|(p, e)| json!({
                "path_c": p, "max_normalized_error": e.max, "rms_normalized_error": rms(e), "points": e.n
            })).collect::<Vec<_>>(),
            "tanh_major_loop_ms": tanh_ms,
            "preisach_major_loop_ms": preisach_ms,
            "preisach_build_ms": build_ms,
            "major_loop_points": MAJOR_LOOP_POINTS,
        });
        write_json(path, &report)?;
    }
    Ok(())
}
