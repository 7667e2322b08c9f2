//! Noisy temperatures made monotone: the record's noise, and its runs
//! replaced by their isotonic regression (see the module docs of
//! [`fit_density`](super)).

/// The standard deviation of the temperature noise of a record, °C: 0 for
/// a record whose temperature turns back at fewer than one sample in ten
/// (a clean one: only its true reversals do), else from the median
/// absolute second difference (robust to the record's reversals and to
/// most of its curvature).
pub fn temperature_noise_c(temps: &[f64]) -> f64 {
    let turns = temps
        .windows(3)
        .filter(|w| (w[1] - w[0]) * (w[2] - w[1]) < 0.0)
        .count();
    if turns * 10 < temps.len() {
        return 0.0;
    }
    let mut d: Vec<f64> = temps
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
        .filter(|v| v.is_finite())
        .collect();
    if d.is_empty() {
        return 0.0;
    }
    let mid = d.len() / 2;
    let (_, m, _) = d.select_nth_unstable_by(mid, f64::total_cmp);
    // |N(0, 6σ²)| has median 0.6745 √6 σ.
    *m / (0.6745 * 6f64.sqrt())
}

/// Isotonic regression in place: the closest non-decreasing sequence in
/// least squares (pool adjacent violators).
fn isotonic(values: &mut [f64]) {
    // Blocks of (sum, count).
    let mut blocks: Vec<(f64, usize)> = Vec::with_capacity(values.len());
    for &v in values.iter() {
        blocks.push((v, 1));
        while blocks.len() > 1 {
            let (s1, n1) = blocks[blocks.len() - 1];
            let (s0, n0) = blocks[blocks.len() - 2];
            if s0 / n0 as f64 > s1 / n1 as f64 {
                blocks.pop();
                let last = blocks.len() - 1;
                blocks[last] = (s0 + s1, n0 + n1);
            } else {
                break;
            }
        }
    }
    let mut i = 0;
    for (s, n) in blocks {
        let mean = s / n as f64;
        values[i..i + n].iter_mut().for_each(|v| *v = mean);
        i += n;
    }
}

/// Median of the last (up to) three values.
fn settled(values: &[f64]) -> f64 {
    let mut tail: Vec<f64> = values[values.len().saturating_sub(3)..].to_vec();
    tail.sort_unstable_by(f64::total_cmp);
    tail[tail.len() / 2]
}

/// The record's temperatures made monotone between reversals, so that
/// sensor noise creates no reversal (module docs). `voltages`, if given
/// (one per temperature, the voltage held up to that sample), cut the runs;
/// else a dead band of `deadband_c` (`None`: four times
/// [`temperature_noise_c`]) does.
pub fn monotone_temperatures(
    temps: &[f64],
    voltages: Option<&[f64]>,
    deadband_c: Option<f64>,
) -> Vec<f64> {
    let n = temps.len();
    if n < 3 {
        return temps.to_vec();
    }
    let band = deadband_c
        .unwrap_or_else(|| 4.0 * temperature_noise_c(temps))
        .max(0.0);
    // Run boundaries: (start index, rising).
    let mut runs: Vec<(usize, bool)> = Vec::new();
    match voltages.filter(|v| v.len() == n && v.iter().all(|x| x.is_finite())) {
        Some(volts) => {
            // Holds: maximal stretches of one voltage.
            let mut holds: Vec<(usize, usize)> = Vec::new();
            let mut s = 0;
            for i in 1..=n {
                if i == n || volts[i] != volts[s] {
                    holds.push((s, i));
                    s = i;
                }
            }
            let mut before = temps[0];
            for (s, e) in holds {
                let end = settled(&temps[s..e]);
                let change = end - before;
                let rising = match runs.last() {
                    _ if change > band => Some(true),
                    _ if change < -band => Some(false),
                    // A hold that does not move the wire joins the run
                    // before it.
                    Some(_) => None,
                    None => Some(change >= 0.0),
                };
                if let Some(r) = rising {
                    if runs.last().is_none_or(|&(_, last)| last != r) {
                        runs.push((s, r));
                    }
                }
                before = end;
            }
        }
        None => {
            // A reversal is found where the temperature has turned back by
            // more than the dead band (four noise deviations) from its
            // extreme, and the new run starts there, not at the (noisy)
            // extreme itself: a plateau stays whole in one run, and its
            // pooled mean, not its largest sample, becomes the reversal. In
            // a clean record (no dead band) that is the sample after the
            // extreme.
            let mut dir: Option<bool> = None;
            let mut ext = temps[0];
            for (i, &t) in temps.iter().enumerate() {
                match dir {
                    None => {
                        if (t - temps[0]).abs() > band {
                            dir = Some(t > temps[0]);
                            runs.push((0, t > temps[0]));
                            ext = t;
                        }
                    }
                    Some(up) => {
                        if (up && t >= ext) || (!up && t <= ext) {
                            ext = t;
                        } else if (t - ext).abs() > band {
                            dir = Some(!up);
                            runs.push((i, !up));
                            ext = t;
                        }
                    }
                }
            }
        }
    }
    if runs.is_empty() {
        runs.push((0, true));
    }
    runs[0].0 = 0;
    let mut out = temps.to_vec();
    for (r, &(s, up)) in runs.iter().enumerate() {
        let e = runs.get(r + 1).map_or(n, |next| next.0);
        let run = &mut out[s..e];
        if up {
            isotonic(run);
        } else {
            run.iter_mut().for_each(|v| *v = -*v);
            isotonic(run);
            run.iter_mut().for_each(|v| *v = -*v);
        }
    }
    out
}
