//! Settling time: when a strain entered a goal's tolerance band for the
//! last time, and the hottest the wire was on the way. One tracker for
//! every place that measures it (`sma test`, `sma run` from a device's
//! stream, the firmware's self-test); `no_std`, no allocator.

/// Follows a move's measurements: when the strain last entered the band
/// (placed linearly between the two samples either side of the edge it
/// crossed) and the peak temperature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settle {
    goal: f64,
    tolerance: f64,
    start_s: f64,
    /// The last sample: time, s, and strain.
    last: Option<(f64, f64)>,
    /// When the strain last entered the band, or `None` while outside.
    entered_s: Option<f64>,
    peak_c: f64,
}

impl Settle {
    /// A case toward `goal ± tolerance` (fractions) that started at
    /// `start_s`; its first [`sample`](Self::sample) is the wire there.
    pub fn new(goal: f64, tolerance: f64, start_s: f64) -> Self {
        Self {
            goal,
            tolerance,
            start_s,
            last: None,
            entered_s: None,
            peak_c: f64::NAN,
        }
    }

    fn inside(&self, strain: f64) -> bool {
        (strain - self.goal).abs() <= self.tolerance
    }

    /// A measurement at `t_s`. One not after the last (the end of a move
    /// passed twice) is ignored.
    pub fn sample(&mut self, t_s: f64, strain: f64, temperature_c: f64) {
        if self.last.is_some_and(|(t0, _)| t_s.is_nan() || t_s <= t0) {
            return;
        }
        if temperature_c > self.peak_c || self.peak_c.is_nan() {
            self.peak_c = temperature_c;
        }
        let is = self.inside(strain);
        match self.last {
            _ if !is => self.entered_s = None,
            Some((t0, s0)) if !self.inside(s0) => {
                // The edge crossed: the side it came from.
                let edge = if s0 > self.goal {
                    self.goal + self.tolerance
                } else {
                    self.goal - self.tolerance
                };
                let span = strain - s0;
                let f = if span.abs() > 0.0 {
                    ((edge - s0) / span).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                self.entered_s = Some(t0 + f * (t_s - t0));
            }
            None => self.entered_s = Some(t_s),
            Some(_) => {}
        }
        self.last = Some((t_s, strain));
    }

    /// The settling time, s: from the start to the last entry into the
    /// band (0 for a case that started in it); `None` while the strain is
    /// outside it.
    pub fn settle_s(&self) -> Option<f64> {
        self.entered_s.map(|t| (t - self.start_s).max(0.0))
    }

    /// The highest temperature sampled, °C (NaN before any sample).
    pub fn peak_c(&self) -> f64 {
        self.peak_c
    }

    /// When the case started, s.
    pub fn start_s(&self) -> f64 {
        self.start_s
    }
}

/// The `q` quantile of sorted `xs` by nearest rank; `None` if empty.
pub fn percentile(xs: &[f64], q: f64) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    let r = q * xs.len() as f64;
    // ⌈r⌉ without libm: r is small and non-negative.
    let rank = r as usize + usize::from((r as usize as f64) < r);
    Some(xs[rank.clamp(1, xs.len()) - 1])
}

/// Settling times summarised: mean, 95th percentile (nearest rank) and
/// maximum, s. One summary for every report of settling times (`sma
/// test`, `sma run`, the firmware's self-test).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "std", derive(serde::Serialize))]
pub struct SettleSummary {
    /// How many settling times were summarised.
    pub count: usize,
    /// Their mean, s.
    pub mean_s: f64,
    /// Their 95th percentile by nearest rank, s.
    pub p95_s: f64,
    /// The largest, s.
    pub max_s: f64,
}

impl SettleSummary {
    /// The summary of `settles` (sorted in place, NaN last); `None` if
    /// there are none.
    pub fn of(settles: &mut [f64]) -> Option<Self> {
        settles.sort_unstable_by(f64::total_cmp);
        let max_s = *settles.last()?;
        Some(Self {
            count: settles.len(),
            mean_s: settles.iter().sum::<f64>() / settles.len() as f64,
            p95_s: percentile(settles, 0.95)?,
            max_s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_summary_of_settling_times() {
        let mut xs = [3.0, 1.0, 2.0, 10.0];
        let s = SettleSummary::of(&mut xs).expect("some");
        assert_eq!(s.count, 4);
        assert_eq!(s.mean_s, 4.0);
        assert_eq!(s.p95_s, 10.0);
        assert_eq!(s.max_s, 10.0);
        assert_eq!(xs, [1.0, 2.0, 3.0, 10.0], "sorted in place");
        assert_eq!(SettleSummary::of(&mut []), None);
    }

    #[test]
    fn the_nearest_rank_of_a_sorted_list() {
        let xs = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(percentile(&xs, 0.95), Some(4.0));
        assert_eq!(percentile(&xs, 0.5), Some(2.0));
        assert_eq!(percentile(&xs, 0.0), Some(1.0));
        assert_eq!(percentile(&[], 0.5), None);
    }
}
