//! A rig record as the thermal fit reads it: its samples, the coolant
//! over it and the summary of each hold.

use super::records::{Hold, holds};

/// One sample of a rig record: a row of `sma sim --voltages` (with or
/// without `--port`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigSample {
    /// Time, s.
    pub time_s: f64,
    /// The voltage commanded for the hold this sample ends, V.
    pub voltage_v: f64,
    /// Measured wire temperature, °C.
    pub temperature_c: f64,
    /// Measured contraction strain, fraction (NaN if not measured).
    pub strain: f64,
}

/// Largest change of the austenite fraction over a hold for its transient
/// to count as free of latent heat (a hold "without a phase change").
pub const STABLE_PHASE_CHANGE: f64 = 0.05;

/// Share of each hold, at its end, whose samples count as settled.
pub const SETTLED_SHARE: f64 = 0.4;

/// The coolant temperature over a record.
#[derive(Debug, Clone, PartialEq)]
pub struct Coolant {
    /// `(time_s, temperature_c)` at the settled end of each 0 V hold, in
    /// time order: the coolant is interpolated linearly between them and
    /// constant beyond, which follows a drifting bath. One point if the
    /// record has no 0 V hold and the constant was fitted instead.
    pub points: Vec<(f64, f64)>,
    /// Whether the points were measured (0 V holds) rather than fitted.
    pub measured: bool,
}

impl Coolant {
    /// The coolant temperature at `time_s`, °C.
    pub fn at(&self, time_s: f64) -> f64 {
        let p = &self.points;
        let (Some(first), Some(last)) = (p.first(), p.last()) else {
            return f64::NAN;
        };
        if time_s <= first.0 {
            return first.1;
        }
        for w in p.windows(2) {
            if time_s <= w[1].0 {
                let span = w[1].0 - w[0].0;
                if span <= 0.0 {
                    return w[1].1;
                }
                return w[0].1 + (w[1].1 - w[0].1) * (time_s - w[0].0) / span;
            }
        }
        last.1
    }

    /// Mean of the points, °C.
    pub fn mean_c(&self) -> f64 {
        self.points.iter().map(|p| p.1).sum::<f64>() / self.points.len().max(1) as f64
    }

    /// Lowest and highest point, °C.
    pub fn span_c(&self) -> (f64, f64) {
        self.points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p.1), hi.max(p.1))
            })
    }
}

/// One hold of a record as the thermal fit reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoldSummary {
    /// The hold.
    pub hold: Hold,
    /// The sample its transient starts from: the previous hold's last
    /// sample where the record tells when the voltage was switched (an
    /// evenly spaced record, a simulation, switches right after it; a
    /// device record made with a known `sample_s` switched `sample_s`
    /// before the hold's first sample, the previous temperature holding
    /// until then); otherwise, in a device record whose spacing varies with
    /// the link's latency, the hold's own first sample.
    pub anchor: usize,
    /// When the transient starts from the anchor's temperature, s: the
    /// switch time, or the anchor's own time.
    pub switch_s: f64,
    /// First of its settled samples (the last [`SETTLED_SHARE`] of its time).
    pub settled_from: usize,
    /// Mean time of the settled samples, s.
    pub time_s: f64,
    /// Mean settled temperature, °C.
    pub temperature_c: f64,
    /// Mean settled austenite fraction, from the strain.
    pub phase_fraction: f64,
    /// Change of the settled austenite fraction from the previous hold.
    pub phase_change: f64,
    /// Whether its end is settled enough for the steady state: at least 3
    /// samples (or the record's first hold at 0 V, a wire at rest).
    pub settled: bool,
}

/// Whether the samples are evenly spaced in time (a simulation, not a
/// device whose link latency varies).
fn evenly_spaced(samples: &[RigSample]) -> bool {
    let mut gaps: Vec<f64> = samples
        .windows(2)
        .map(|w| w[1].time_s - w[0].time_s)
        .collect();
    if gaps.is_empty() {
        return true;
    }
    gaps.sort_by(f64::total_cmp);
    let median = gaps[gaps.len() / 2];
    median > 0.0 && gaps.iter().all(|&g| g >= 0.0 && g <= 1.05 * median)
}

fn phase_of(strain: f64, (lo, hi): (f64, f64)) -> f64 {
    if strain.is_finite() && hi > lo {
        (strain - lo) / (hi - lo)
    } else {
        0.0
    }
}

pub(super) fn summarize(
    samples: &[RigSample],
    strain_range: (f64, f64),
    sample_s: Option<f64>,
) -> (Vec<HoldSummary>, f64) {
    let voltages: Vec<f64> = samples.iter().map(|s| s.voltage_v).collect();
    let even = evenly_spaced(samples);
    let sample_s = sample_s.filter(|s| s.is_finite() && *s > 0.0);
    let mut out: Vec<HoldSummary> = Vec::new();
    let (mut spread, mut dof) = (0.0, 0usize);
    for (k, hold) in holds(&voltages).into_iter().enumerate() {
        let s = &samples[hold.start..hold.end];
        let (t_first, t_last) = (s[0].time_s, s[s.len() - 1].time_s);
        let from = t_first + (1.0 - SETTLED_SHARE) * (t_last - t_first);
        let settled_from = hold.start
            + s.iter()
                .position(|x| x.time_s >= from)
                .unwrap_or(s.len() - 1);
        let tail = &samples[settled_from..hold.end];
        let n = tail.len() as f64;
        let time_s = tail.iter().map(|x| x.time_s).sum::<f64>() / n;
        let temperature_c = tail.iter().map(|x| x.temperature_c).sum::<f64>() / n;
        let phase = (tail
            .iter()
            .map(|x| phase_of(x.strain, strain_range))
            .sum::<f64>()
            / n)
            .clamp(0.0, 1.0);
        if tail.len() >= 3 {
            spread += tail
                .iter()
                .map(|x| (x.temperature_c - temperature_c).powi(2))
                .sum::<f64>();
            dof += tail.len() - 1;
        }
        let (anchor, switch_s) = match (hold.start, sample_s) {
            (0, _) => (0, s[0].time_s),
            (i, Some(d)) => (i - 1, (s[0].time_s - d).max(samples[i - 1].time_s)),
            (i, None) if even => (i - 1, samples[i - 1].time_s),
            (i, None) => (i, s[0].time_s),
        };
        let phase_change = out.last().map_or(0.0, |p| phase - p.phase_fraction);
        out.push(HoldSummary {
            hold,
            anchor,
            switch_s,
            settled_from,
            time_s,
            temperature_c,
            phase_fraction: phase,
            phase_change,
            settled: s.len() >= 3 || (k == 0 && hold.voltage_v == 0.0),
        });
    }
    let noise = if dof > 0 {
        (spread / dof as f64).sqrt()
    } else {
        0.0
    };
    (out, noise)
}
