//! Identification of a [`StrainEstimator`] from a record in which a
//! position sensor measured the strain beside the resistance (least
//! squares on the estimator's terms). `no_std`: the normal equations (six
//! unknowns for the polynomial, at most 49 with the temperature's knots)
//! are solved by elimination.

use super::{
    ESTIMATOR_REFERENCE_C, ESTIMATOR_TERMS, EstimatorInput, MAX_KNOTS, Reading, StrainEstimator,
    TemperatureKnots,
};

/// Least spacing of a fitted map's temperature knots, °C: the record's
/// temperatures over at most [`MAX_KNOTS`] knots, at least this far apart
/// (an R-phase's onset is a few degrees wide).
pub const KNOT_STEP_C: f64 = 4.0;

/// Weight of the knots' smoothness (their second differences), relative to
/// the data: it fills knots the record does not reach from their
/// neighbours, and hardly bends the ones it does.
pub const KNOT_SMOOTHING: f64 = 1e-4;

/// Unknowns of the knots' fit: `x²` and an offset and slope a knot.
const KNOT_UNKNOWNS: usize = 1 + 2 * MAX_KNOTS;

/// One calibration point: a reading and the strain the position sensor
/// measured with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// What the estimator reads.
    pub reading: Reading,
    /// The position sensor's strain, fraction.
    pub strain: f64,
    /// Which hold of the record it was read in: consecutive settled points
    /// of one hold tell the position sensor's own noise from the map's
    /// error ([`estimate_error`]).
    pub hold: u32,
    /// Whether the wire had settled at the hold's voltage when it was read
    /// (three thermal time constants after the change: it then hardly
    /// moves between two points).
    pub settled: bool,
}

/// Why a record does not determine an estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FitError {
    /// Fewer usable points (a measured resistance and temperature, a
    /// finite strain) than the estimator needs.
    TooFewPoints {
        /// Usable points in the record.
        usable: usize,
        /// Points needed.
        needed: usize,
    },
    /// The resistance hardly changes across the record (its span relative
    /// to its mean): strain cannot be read from it.
    FlatResistance {
        /// `(max − min) / mean` of the record's resistances.
        span: f64,
    },
    /// The strain hardly changes across the record, fraction.
    FlatStrain {
        /// Its span.
        span: f64,
    },
}

impl core::fmt::Display for FitError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FitError::TooFewPoints { usable, needed } => write!(
                f,
                "{usable} points with a measured resistance, temperature and strain; the resistance-to-strain map needs at least {needed}"
            ),
            FitError::FlatResistance { span } => write!(
                f,
                "the wire's resistance changes by only {:.2} % across the record (at least 0.5 % is needed to read strain from it)",
                span * 100.0
            ),
            FitError::FlatStrain { span } => write!(
                f,
                "the strain changes by only {:.3} % across the record: it does not calibrate a map",
                span * 100.0
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for FitError {}

/// How well an estimator explains its calibration record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitQuality {
    /// Points used.
    pub points: usize,
    /// Root-mean-square residual, fraction of strain: the map's error and
    /// the noise of the position sensor it was calibrated against.
    pub rms: f64,
    /// The estimate's own root-mean-square error against the true strain,
    /// fraction: [`rms`](Self::rms) without the position sensor's noise,
    /// which the estimate does not have ([`estimate_error`]).
    pub error: f64,
    /// Largest residual, fraction of strain.
    pub max: f64,
    /// Whether the two directions got coefficients of their own (the
    /// record's resistance–strain map is hysteretic).
    pub by_direction: bool,
}

/// Least-squares coefficients over `points` (those with `keep`), terms not
/// in `active` held at 0; `None` if singular.
fn solve(
    est: &StrainEstimator,
    points: &[Point],
    keep: &dyn Fn(&Point) -> bool,
    active: &[bool; ESTIMATOR_TERMS],
) -> Option<[f64; ESTIMATOR_TERMS]> {
    const N: usize = ESTIMATOR_TERMS;
    // The normal equations in the first N rows and columns, the right-hand
    // side in column N.
    let mut a = [[0.0f64; KNOT_UNKNOWNS + 1]; KNOT_UNKNOWNS];
    let mut n = 0usize;
    for p in points.iter().filter(|p| keep(p)) {
        let Some((x, y)) = est.coordinates(&p.reading) else {
            continue;
        };
        let phi = StrainEstimator::terms(x, y);
        for i in 0..N {
            for j in 0..N {
                a[i][j] += phi[i] * phi[j];
            }
            a[i][N] += phi[i] * p.strain;
        }
        n += 1;
    }
    let used = active.iter().filter(|&&a| a).count();
    if n < 2 * used {
        return None;
    }
    for i in 0..N {
        if !active[i] {
            for row in a[..N].iter_mut() {
                row[i] = 0.0;
            }
            a[i] = [0.0; KNOT_UNKNOWNS + 1];
            a[i][i] = 1.0;
        }
    }
    // Tiny ridge on the diagonal (relative), then Gauss–Jordan with
    // partial pivoting.
    for (i, row) in a[..N].iter_mut().enumerate() {
        row[i] += 1e-12 * (1.0 + row[i].abs());
    }
    let solved = eliminate(&mut a, N)?;
    let mut c = [0.0; N];
    for i in 0..N {
        c[i] = if active[i] { solved[i] } else { 0.0 };
    }
    Some(c)
}

/// Solves the `m × m` system `a c = b` (`b` in column `m` of `a`) by
/// Gauss–Jordan elimination with partial pivoting; `None` if singular.
fn eliminate(
    a: &mut [[f64; KNOT_UNKNOWNS + 1]; KNOT_UNKNOWNS],
    m: usize,
) -> Option<[f64; KNOT_UNKNOWNS]> {
    for col in 0..m {
        let pivot = (col..m).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-300 {
            return None;
        }
        a.swap(col, pivot);
        let d = a[col][col];
        for v in a[col][..=m].iter_mut() {
            *v /= d;
        }
        let pivot_row = a[col];
        for (r, row) in a[..m].iter_mut().enumerate() {
            let f = row[col];
            if r != col && f != 0.0 {
                for k in 0..=m {
                    row[k] -= f * pivot_row[k];
                }
            }
        }
    }
    let mut c = [0.0; KNOT_UNKNOWNS];
    for i in 0..m {
        c[i] = a[i][m];
    }
    c.iter().all(|v| v.is_finite()).then_some(c)
}

/// The map of `est`'s coordinates with a temperature part on `count` knots
/// from `first_c`, `step_c` apart, and an `x²` term (the polynomial's other
/// terms 0: the knots carry the offset and the slope), fitted over the
/// points with `keep`; `None` if singular or too few points.
fn solve_knots(
    est: &StrainEstimator,
    points: &[Point],
    keep: &dyn Fn(&Point) -> bool,
    (first_c, step_c, count): (f64, f64, usize),
) -> Option<StrainEstimator> {
    let m = 1 + 2 * count;
    let mut knots = TemperatureKnots {
        first_c,
        step_c,
        count,
        offset: [0.0; MAX_KNOTS],
        slope: [0.0; MAX_KNOTS],
    };
    let mut a = [[0.0f64; KNOT_UNKNOWNS + 1]; KNOT_UNKNOWNS];
    let (mut n, mut xx) = (0usize, 0.0);
    for p in points.iter().filter(|p| keep(p)) {
        let Some((x, y)) = est.coordinates(&p.reading) else {
            continue;
        };
        let (j, f) = knots.locate(ESTIMATOR_REFERENCE_C + 100.0 * y);
        // The row's non-zero columns and values.
        let cols = [0, 1 + 2 * j, 2 + 2 * j, 3 + 2 * j, 4 + 2 * j];
        let vals = [x * x, 1.0 - f, (1.0 - f) * x, f, f * x];
        for (ci, vi) in cols.iter().zip(vals.iter()) {
            for (cj, vj) in cols.iter().zip(vals.iter()) {
                a[*ci][*cj] += vi * vj;
            }
            a[*ci][m] += vi * p.strain;
        }
        n += 1;
        xx += x * x;
    }
    if n < 2 * m {
        return None;
    }
    // Smoothness: the second differences of the offsets and of the slopes,
    // each weighted by its share of the data's scale.
    let weights = [KNOT_SMOOTHING * n as f64, KNOT_SMOOTHING * xx.max(1e-12)];
    for j in 1..count.saturating_sub(1) {
        for (part, w) in weights.iter().enumerate() {
            let idx = [
                1 + part + 2 * (j - 1),
                1 + part + 2 * j,
                1 + part + 2 * (j + 1),
            ];
            let d = [1.0, -2.0, 1.0];
            for (ia, da) in idx.iter().zip(d.iter()) {
                for (ib, db) in idx.iter().zip(d.iter()) {
                    a[*ia][*ib] += w * da * db;
                }
            }
        }
    }
    for (i, row) in a[..m].iter_mut().enumerate() {
        row[i] += 1e-12 * (1.0 + row[i].abs());
    }
    let c = eliminate(&mut a, m)?;
    for j in 0..count {
        knots.offset[j] = c[1 + 2 * j];
        knots.slope[j] = c[2 + 2 * j];
    }
    let mut poly = [0.0; ESTIMATOR_TERMS];
    poly[4] = c[0];
    Some(StrainEstimator {
        heating: poly,
        cooling: poly,
        knots: Some(knots),
        ..*est
    })
}

/// Residuals of `est` over the points with `keep` and a measured
/// resistance: (count, rms, max).
fn residuals(
    est: &StrainEstimator,
    points: &[Point],
    keep: &dyn Fn(&Point) -> bool,
) -> (usize, f64, f64) {
    let (mut n, mut ss, mut max) = (0usize, 0.0, 0.0f64);
    for p in points.iter().filter(|p| keep(p)) {
        if est.coordinates(&p.reading).is_none() {
            continue;
        }
        if let Some(e) = est.estimate(&p.reading) {
            let r = e - p.strain;
            n += 1;
            ss += r * r;
            max = max.max(r.abs());
        }
    }
    (
        n,
        if n > 0 {
            libm::sqrt(ss / n as f64)
        } else {
            0.0
        },
        max,
    )
}

/// `candidate` in place of `est` (and its quality) where it lowers the
/// residual over the points with a finite strain by a fifth.
fn prefer(
    est: &mut StrainEstimator,
    quality: &mut FitQuality,
    candidate: StrainEstimator,
    by_direction: bool,
    points: &[Point],
) {
    let (used, rms, max) = residuals(&candidate, points, &|p| p.strain.is_finite());
    if rms < 0.8 * quality.rms {
        *est = candidate;
        *quality = FitQuality {
            points: used,
            rms,
            error: rms,
            max,
            by_direction,
        };
    }
}

/// The RMS error of `est`'s estimate against the true strain, fraction,
/// from its calibration `points` whose residual RMS is `rms`. The residual
/// `e − p` of a point carries the position sensor's noise `σ_p` beside the
/// estimate's error; a wire's true strain moves both readings alike, so
/// between consecutive settled points of one hold `E[Δp²] − E[Δe Δp] =
/// 2 σ_p²` and `E[Δe²] − E[Δe Δp] = 2 σ_e²` (`σ_e` the estimate's own
/// noise), what the wire still moves cancelling. The error is
/// `√(rms² − σ_p²)`, at least `σ_e` (its noise alone) and at most `rms`;
/// `rms` itself where fewer than [`ESTIMATOR_TERMS`]` × 4` pairs tell them
/// apart. (On a wire still transforming the two readings do not move
/// alike to within their noise: only settled points are paired.)
pub fn estimate_error(est: &StrainEstimator, points: &[Point], rms: f64) -> f64 {
    let (mut n, mut pp, mut ep, mut ee) = (0usize, 0.0, 0.0, 0.0);
    for w in points.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let paired = a.hold == b.hold && a.settled && b.settled;
        if !(paired && a.strain.is_finite() && b.strain.is_finite()) {
            continue;
        }
        let (Some(ea), Some(eb)) = (est.estimate(&a.reading), est.estimate(&b.reading)) else {
            continue;
        };
        if est.coordinates(&a.reading).is_none() || est.coordinates(&b.reading).is_none() {
            continue;
        }
        let (de, dp) = (eb - ea, b.strain - a.strain);
        n += 1;
        pp += dp * dp;
        ep += de * dp;
        ee += de * de;
    }
    if n < 4 * ESTIMATOR_TERMS {
        return rms;
    }
    let k = n as f64;
    let sensor = ((pp - ep) / (2.0 * k)).max(0.0);
    let noise = ((ee - ep) / (2.0 * k)).max(0.0);
    libm::sqrt((rms * rms - sensor).max(noise)).min(rms)
}

/// The estimator that explains `points` best in least squares, with
/// `input`'s temperature (`ambient_c` and `conductance_w_per_k` for the
/// power's steady state). The temperature terms are used only where the
/// record's temperatures span at least 5 °C (else they are not determined
/// and stay 0); each direction gets its own coefficients only where that
/// lowers the residual by a fifth. `rest_strain`: the mean strain at the
/// end of the record's rests without a measured resistance (if any).
pub fn fit(
    input: EstimatorInput,
    points: &[Point],
    ambient_c: f64,
    conductance_w_per_k: f64,
) -> Result<(StrainEstimator, FitQuality), FitError> {
    let mut est = StrainEstimator {
        input,
        reference_ohm: 1.0,
        tc_per_c: 0.0,
        ambient_c,
        conductance_w_per_k,
        heating: [0.0; ESTIMATOR_TERMS],
        cooling: [0.0; ESTIMATOR_TERMS],
        rest_strain: None,
        knots: None,
    };
    // Spans of the usable points, with the resistance in ohms.
    let (mut n, mut r_sum) = (0usize, 0.0);
    let (mut r_lo, mut r_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut y_lo, mut y_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut s_lo, mut s_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut rest_n, mut rest_sum) = (0usize, 0.0);
    for (k, p) in points.iter().enumerate() {
        // The last reading of a rest without a measured resistance, before
        // the next drive: where the wire settled at rest.
        let ends_rest = points.get(k + 1).is_some_and(|q| q.reading.driven);
        if !p.reading.driven
            && ends_rest
            && p.strain.is_finite()
            && est.coordinates(&p.reading).is_none()
        {
            rest_n += 1;
            rest_sum += p.strain;
        }
    }
    for p in points.iter().filter(|p| p.strain.is_finite()) {
        if let Some((x, y)) = est.coordinates(&p.reading) {
            let r = x + 1.0;
            n += 1;
            r_sum += r;
            (r_lo, r_hi) = (r_lo.min(r), r_hi.max(r));
            (y_lo, y_hi) = (y_lo.min(y), y_hi.max(y));
            (s_lo, s_hi) = (s_lo.min(p.strain), s_hi.max(p.strain));
        }
    }
    let needed = 4 * ESTIMATOR_TERMS;
    if n < needed {
        return Err(FitError::TooFewPoints { usable: n, needed });
    }
    let mean = r_sum / n as f64;
    let span = (r_hi - r_lo) / mean;
    if span < 5e-3 {
        return Err(FitError::FlatResistance { span });
    }
    if s_hi - s_lo < 1e-4 {
        return Err(FitError::FlatStrain { span: s_hi - s_lo });
    }
    est.reference_ohm = mean;
    if rest_n > 0 {
        est.rest_strain = Some(rest_sum / rest_n as f64);
    }
    let thermal = (y_hi - y_lo) * 100.0 >= 5.0;
    let active = [true, true, thermal, thermal, true, thermal];
    let finite = |p: &Point| p.strain.is_finite();
    let joint = solve(&est, points, &finite, &active)
        .ok_or(FitError::TooFewPoints { usable: n, needed })?;
    est.heating = joint;
    est.cooling = joint;
    let (used, rms, max) = residuals(&est, points, &finite);
    let mut quality = FitQuality {
        points: used,
        rms,
        error: rms,
        max,
        by_direction: false,
    };
    let heat = solve(&est, points, &|p| finite(p) && p.reading.heating, &active);
    let cool = solve(&est, points, &|p| finite(p) && !p.reading.heating, &active);
    if let (Some(h), Some(c)) = (heat, cool) {
        let split = StrainEstimator {
            heating: h,
            cooling: c,
            ..est
        };
        prefer(&mut est, &mut quality, split, true, points);
    }
    // The temperature's knots, where the record spans at least two of
    // them, and only where they lower the residual by a fifth as well.
    let t_span = (y_hi - y_lo) * 100.0;
    if t_span >= 2.0 * KNOT_STEP_C {
        let count = ((t_span / KNOT_STEP_C) as usize + 1).clamp(2, MAX_KNOTS);
        let grid = (
            ESTIMATOR_REFERENCE_C + 100.0 * y_lo,
            t_span / (count - 1) as f64,
            count,
        );
        if let Some(k) = solve_knots(&est, points, &finite, grid) {
            prefer(&mut est, &mut quality, k, false, points);
        }
    }
    quality.error = estimate_error(&est, points, quality.rms);
    Ok((est, quality))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(ohm: f64, t: f64, heating: bool) -> Reading {
        Reading {
            voltage_v: ohm,
            current_a: 1.0,
            temperature_c: t,
            heating,
            driven: true,
        }
    }

    #[test]
    fn a_map_of_the_estimators_form_is_recovered() {
        // ε = 0.04 ξ, R = 2.7 (1 − 0.15 ξ) (1 + 5e-4 (T − 20)).
        let mut points = Vec::new();
        for k in 0..200 {
            let xi = (k % 20) as f64 / 19.0;
            let t = 20.0 + (k / 20) as f64 * 9.0;
            let r = 2.7 * (1.0 - 0.15 * xi) * (1.0 + 5e-4 * (t - 20.0));
            points.push(Point {
                reading: reading(r, t, k % 2 == 0),
                strain: 0.04 * xi,
                hold: k,
                settled: true,
            });
        }
        let (est, q) = fit(EstimatorInput::Thermocouple, &points, 20.0, 0.05).unwrap();
        assert!(q.rms < 2e-5, "{q:?}");
        assert!(!q.by_direction, "one map explains both directions");
        let r = 2.7 * (1.0 - 0.15 * 0.5) * (1.0 + 5e-4 * 40.0);
        let e = est.estimate(&reading(r, 60.0, true)).unwrap();
        assert!((e - 0.02).abs() < 5e-5, "{e}");
    }

    #[test]
    fn a_hysteretic_map_gets_one_set_a_direction() {
        // Cooling reads 2 % more resistance at the same strain mid-way.
        let mut points = Vec::new();
        for k in 0..400 {
            let xi = (k % 40) as f64 / 39.0;
            let heating = k % 2 == 0;
            let bump = if heating { 0.0 } else { 0.08 * xi * (1.0 - xi) };
            let r = 2.7 * (1.0 - 0.15 * xi + bump);
            points.push(Point {
                reading: reading(r, 20.0 + (k / 40) as f64, heating),
                strain: 0.04 * xi,
                hold: k,
                settled: true,
            });
        }
        let (_, q) = fit(EstimatorInput::Thermocouple, &points, 20.0, 0.05).unwrap();
        assert!(q.by_direction, "{q:?}");
    }

    #[test]
    fn an_r_phase_is_read_by_the_temperatures_knots() {
        // R = 2.7 (1 − 0.15 ξ + 0.03 ξ w(T)), w the R-phase's onset at
        // 54 °C (3 °C wide): the map's slope in x changes by a fifth within
        // a few degrees, which y and y² do not follow. ε = 0.04 (1 − ξ)
        // on heating and cooling branches and minor loops between.
        let w = |t: f64| 1.0 / (1.0 + ((t - 54.0) / 3.0).exp());
        let mut points = Vec::new();
        let mut k = 0u32;
        for (centre, heating) in [(65.0, true), (45.0, false), (60.0, true), (50.0, false)] {
            for i in 0..120 {
                let t = 25.0 + 0.5 * f64::from(i);
                let xi = 1.0 / (1.0 + ((centre - t) / 5.0).exp());
                let r = 2.7 * (1.0 - 0.15 * xi + 0.03 * xi * w(t));
                points.push(Point {
                    reading: reading(r, t, heating),
                    strain: 0.04 * (1.0 - xi),
                    hold: k,
                    settled: true,
                });
                k += 1;
            }
        }
        let (est, q) = fit(EstimatorInput::Thermocouple, &points, 20.0, 0.05).unwrap();
        let knots = est.knots.expect("the knots");
        assert!(
            knots.count >= 10 && knots.step_c >= KNOT_STEP_C,
            "{knots:?}"
        );
        assert!(q.rms < 5e-5, "{q:?}");
        // The polynomial alone, a map a direction: several times that.
        let poly = StrainEstimator { knots: None, ..est };
        let active = [true; ESTIMATOR_TERMS];
        let keep = |p: &Point| p.strain.is_finite();
        let split = StrainEstimator {
            heating: solve(&poly, &points, &|p| keep(p) && p.reading.heating, &active).unwrap(),
            cooling: solve(&poly, &points, &|p| keep(p) && !p.reading.heating, &active).unwrap(),
            ..poly
        };
        let (_, rms_poly, _) = residuals(&split, &points, &keep);
        assert!(
            rms_poly > 4.0 * q.rms,
            "polynomial {rms_poly} vs knots {}",
            q.rms
        );
    }

    #[test]
    fn records_that_do_not_determine_a_map_are_refused() {
        let flat: Vec<Point> = (0..100)
            .map(|k| Point {
                reading: reading(2.7 + 1e-4 * (k % 3) as f64, 20.0 + k as f64, true),
                strain: 0.0004 * k as f64,
                hold: k,
                settled: true,
            })
            .collect();
        assert!(matches!(
            fit(EstimatorInput::Thermocouple, &flat, 20.0, 0.05),
            Err(FitError::FlatResistance { .. })
        ));
        assert!(matches!(
            fit(EstimatorInput::Thermocouple, &flat[..10], 20.0, 0.05),
            Err(FitError::TooFewPoints { usable: 10, .. })
        ));
    }

    #[test]
    fn the_position_sensors_noise_is_not_the_estimates_error() {
        // Holds of 8 points each, the wire drifting within a hold; the
        // resistance read with noise worth 0.002 % of strain, the position
        // sensor with 0.005 %: the residual is √(2² + 5²) = 5.4e-5, the
        // estimate's own error 2e-5.
        let mut rng = crate::rng::Rng::new(7);
        let mut points = Vec::new();
        for hold in 0..60u32 {
            let base = 0.04 * f64::from(hold % 20) / 19.0;
            for k in 0..8 {
                let truth = base + 2e-5 * f64::from(k);
                let xi = (truth + 2e-5 * rng.normal()) / 0.04;
                let t = 20.0 + f64::from(hold / 20) * 9.0;
                let r = 2.7 * (1.0 - 0.15 * xi) * (1.0 + 5e-4 * (t - 20.0));
                points.push(Point {
                    reading: reading(r, t, hold % 2 == 0),
                    strain: truth + 5e-5 * rng.normal(),
                    hold,
                    settled: true,
                });
            }
        }
        let (_, q) = fit(EstimatorInput::Thermocouple, &points, 20.0, 0.05).unwrap();
        assert!((q.rms - 5.4e-5).abs() < 0.6e-5, "{q:?}");
        assert!((q.error - 2e-5).abs() < 0.6e-5, "{q:?}");
        // Each point a hold of its own: nothing tells them apart.
        for (k, p) in points.iter_mut().enumerate() {
            p.hold = k as u32;
        }
        let (_, q) = fit(EstimatorInput::Thermocouple, &points, 20.0, 0.05).unwrap();
        assert_eq!(q.error, q.rms);
    }
}
