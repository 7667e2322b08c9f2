//! `sma characterize`: hysteresis loops and transformation temperatures from
//! a temperature–strain record (thesis Ch. VI: the learning record itself
//! reveals the loops).
//!
//! **Loops.** The record is split at every reversal of temperature into
//! monotone branches; each heating branch and the cooling branch after it
//! (or cooling then heating) form one loop, closed back to its first point.
//! A loop is *major* when its strain span covers at least 90 % of the
//! record's strain range, else *minor*. Its area (shoelace formula) is in
//! °C·% strain.
//!
//! **Transformation temperatures.** Only branches that run through the whole
//! transformation count: a heating branch that starts within 1 % of the
//! range above the lowest strain and ends within 1 % below the highest, and a
//! cooling branch the other way round. On them, A_s and M_f are where the
//! strain crosses 4 % of the range above the lowest strain, A_f and M_s where
//! it crosses 4 % below the highest (linear interpolation; the median over
//! all such branches). The 4 % level is where the thesis' tanh fit places
//! the Table 2 temperatures; a record without a complete transformation in a
//! direction reports those temperatures as not determined.

use std::path::PathBuf;

use clap::Args;
use serde_json::json;
use sma_model::ModelConfig;

use crate::error::CliError;
use crate::output::write_json;
use crate::readlog::SessionLog;

/// Characterize hysteresis from a log (MCAP) or a CSV with
/// `temperature_c,strain_pct` columns.
#[derive(Debug, Args)]
pub struct CharacterizeArgs {
    /// The record: `.mcap` from `--log`, or `.csv` (e.g. from `sma sim`).
    input: PathBuf,
    /// Write the figures as JSON (`-` for standard output).
    /// `--json` alone or `--json -`: to standard output, the one-line
    /// summary then on standard error.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "-")]
    json: Option<PathBuf>,
    /// Plot the loops (`.svg` or `.png`).
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
}

/// The level, as a fraction of the strain range, that defines start and finish.
pub const LEVEL: f64 = 0.04;
const COMPLETE: f64 = 0.01;
const MAJOR: f64 = 0.9;

/// One loop.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Loop {
    /// `"major"` or `"minor"`.
    pub kind: &'static str,
    /// Index of its first point in the record.
    pub start: usize,
    /// Temperature span, °C.
    pub temperature_span_c: f64,
    /// Strain span, %.
    pub strain_span_pct: f64,
    /// Enclosed area, °C·%.
    pub area_c_pct: f64,
}

/// Everything characterize reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Characterization {
    /// Points in the record.
    pub points: usize,
    /// Highest strain, %.
    pub max_strain_pct: f64,
    /// Lowest strain, %.
    pub min_strain_pct: f64,
    /// Austenite start, °C.
    pub a_s_c: Option<f64>,
    /// Austenite finish, °C.
    pub a_f_c: Option<f64>,
    /// Martensite start, °C.
    pub m_s_c: Option<f64>,
    /// Martensite finish, °C.
    pub m_f_c: Option<f64>,
    /// Complete heating branches used.
    pub heating_branches: usize,
    /// Complete cooling branches used.
    pub cooling_branches: usize,
    /// Every loop.
    pub loops: Vec<Loop>,
}

/// Monotone branches of the record, as index ranges (inclusive).
fn branches(points: &[(f64, f64)]) -> Vec<(usize, usize, bool)> {
    let mut out = Vec::new();
    let mut start = 0;
    let mut dir: Option<bool> = None;
    for i in 1..points.len() {
        let d = points[i].0 - points[i - 1].0;
        if d == 0.0 {
            continue;
        }
        let up = d > 0.0;
        match dir {
            None => dir = Some(up),
            Some(prev) if prev != up => {
                out.push((start, i - 1, prev));
                start = i - 1;
                dir = Some(up);
            }
            _ => {}
        }
    }
    if let Some(d) = dir {
        out.push((start, points.len() - 1, d));
    }
    out
}

fn crossing(points: &[(f64, f64)], level: f64, rising: bool) -> Option<f64> {
    points.windows(2).find_map(|w| {
        let ((t0, s0), (t1, s1)) = (w[0], w[1]);
        let hit = if rising {
            s0 < level && s1 >= level
        } else {
            s0 > level && s1 <= level
        };
        hit.then(|| t0 + (t1 - t0) * (level - s0) / (s1 - s0))
    })
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// Characterizes a record of `(temperature_c, strain_pct)` points.
pub fn characterize(points: &[(f64, f64)]) -> Characterization {
    let lo = points.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let hi = points.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    let range = (hi - lo).max(1e-12);
    let parts = branches(points);
    let (mut a_s, mut a_f, mut m_s, mut m_f) = (vec![], vec![], vec![], vec![]);
    for &(a, b, heating) in &parts {
        let seg = &points[a..=b];
        let (first, last) = (seg[0].1, seg[seg.len() - 1].1);
        if heating && first <= lo + COMPLETE * range && last >= hi - COMPLETE * range {
            a_s.extend(crossing(seg, lo + LEVEL * range, true));
            a_f.extend(crossing(seg, hi - LEVEL * range, true));
        }
        if !heating && first >= hi - COMPLETE * range && last <= lo + COMPLETE * range {
            m_s.extend(crossing(seg, hi - LEVEL * range, false));
            m_f.extend(crossing(seg, lo + LEVEL * range, false));
        }
    }
    let (heating_branches, cooling_branches) = (a_s.len(), m_s.len());
    let loops = parts
        .chunks(2)
        .filter(|c| c.len() == 2)
        .map(|c| {
            let seg = &points[c[0].0..=c[1].1];
            let (tmin, tmax) = seg
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                    (a.min(p.0), b.max(p.0))
                });
            let (smin, smax) = seg
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                    (a.min(p.1), b.max(p.1))
                });
            let n = seg.len();
            let area = 0.5
                * (0..n)
                    .map(|i| {
                        let (p, q) = (seg[i], seg[(i + 1) % n]);
                        p.0 * q.1 - q.0 * p.1
                    })
                    .sum::<f64>()
                    .abs();
            Loop {
                kind: if smax - smin >= MAJOR * range {
                    "major"
                } else {
                    "minor"
                },
                start: c[0].0,
                temperature_span_c: tmax - tmin,
                strain_span_pct: smax - smin,
                area_c_pct: area,
            }
        })
        .collect();
    Characterization {
        points: points.len(),
        max_strain_pct: hi,
        min_strain_pct: lo,
        a_s_c: median(a_s),
        a_f_c: median(a_f),
        m_s_c: median(m_s),
        m_f_c: median(m_f),
        heating_branches,
        cooling_branches,
        loops,
    }
}

fn read_csv(path: &std::path::Path) -> Result<Vec<(f64, f64)>, CliError> {
    let c = crate::readlog::read_csv(path, &["temperature_c", "strain_pct"], &[])?;
    Ok(c["temperature_c"]
        .iter()
        .copied()
        .zip(c["strain_pct"].iter().copied())
        .collect())
}

fn fmt(v: Option<f64>) -> String {
    v.map_or("not determined".into(), |t| format!("{t:.2} °C"))
}

/// Runs `sma characterize`.
pub fn run(_cfg: &ModelConfig, args: &CharacterizeArgs) -> Result<(), CliError> {
    crate::atomic::check_flags(&[
        ("--json", args.json.as_deref()),
        ("--plot", args.plot.as_deref()),
    ])?;
    let is_csv = args
        .input
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    let points = if is_csv {
        read_csv(&args.input)?
    } else {
        SessionLog::read(&args.input)?
            .messages(crate::log::SAMPLES)
            .map(|m| (m.f64("temperature_c"), m.f64("strain_pct")))
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect()
    };
    if points.len() < 3 {
        return Err(CliError::Usage(format!(
            "{}: {} temperature–strain points; characterize needs a record",
            args.input.display(),
            points.len()
        )));
    }
    let c = characterize(&points);
    let majors = c.loops.iter().filter(|l| l.kind == "major").count();
    crate::outln!(
        "{} points, {} loops ({majors} major, {} minor); strain {:.3}–{:.3} %",
        c.points,
        c.loops.len(),
        c.loops.len() - majors,
        c.min_strain_pct,
        c.max_strain_pct
    )?;
    crate::outln!(
        "A_s {}, A_f {} ({} complete heating branches); M_s {}, M_f {} ({} complete cooling branches); \
         criterion: {} % of the strain range from either end",
        fmt(c.a_s_c),
        fmt(c.a_f_c),
        c.heating_branches,
        fmt(c.m_s_c),
        fmt(c.m_f_c),
        c.cooling_branches,
        LEVEL * 100.0
    )?;
    for (i, l) in c.loops.iter().enumerate() {
        crate::outln!(
            "  loop {:>3}: {:5}  ΔT {:6.2} °C  Δε {:5.3} %  area {:7.2} °C·%",
            i + 1,
            l.kind,
            l.temperature_span_c,
            l.strain_span_pct,
            l.area_c_pct
        )?;
    }
    if let Some(path) = &args.json {
        let value = serde_json::to_value(&c).map_err(|e| CliError::Plant(e.to_string()))?;
        write_json(
            path,
            &json!({"criterion_level_pct": LEVEL * 100.0, "characterization": value}),
        )?;
    }
    if let Some(path) = &args.plot {
        let name = args
            .input
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        crate::plot::hysteresis(path, &[("record", points)], &name)?;
    }
    Ok(())
}
