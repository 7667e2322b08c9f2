//! Recording plans: which voltages to hold so that a record identifies the
//! wire's hysteresis.
//!
//! A Preisach density is identified by the reversals a record makes: a
//! hysteron `(α, β)` is told apart from its neighbours only by a history
//! that turns back between them. First-order reversal curves (FORC) are
//! the classic plan that reaches every cell of the plane: from a saturated
//! state, go to a reversal level, then come back in steps. [`forc_plan`]
//! does that twice, from the cold side (0 V, heat to a level spread over
//! the heating transformation, cool in steps through the cooling one) and
//! from the hot side (the supply limit, cool to a level spread over the
//! cooling transformation, heat in steps), on the transformation the
//! *current* model predicts, widened by a margin because the wire is not
//! the model. `sma sim --plan forc` records it; `sma fit --model density`
//! identifies the density from the record.

use sma_model::{ModelConfig, ParamError, Wire, temperature_for_strain};

/// The shape of a FORC plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForcPlan {
    /// Reversal levels on each side.
    pub levels: usize,
    /// Holds on the way back from each level.
    pub steps: usize,
    /// Widening of each transformation band on both sides, as a fraction of
    /// its width (the wire's transformation is not exactly the model's).
    pub margin: f64,
}

impl Default for ForcPlan {
    /// 8 levels, 8 steps, 15 % margin: at most 163 holds (41 minutes of 15 s holds),
    /// about one reversal per cell of the 136-cell density grid.
    fn default() -> Self {
        Self {
            levels: 8,
            steps: 8,
            margin: 0.15,
        }
    }
}

/// One planned hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannedHold {
    /// Voltage to hold, V.
    pub voltage_v: f64,
    /// The wire temperature the model expects it to settle at, °C.
    pub target_c: f64,
}

/// The FORC holds for the wire `cfg` describes (its learner hysteresis,
/// bias-stress shift and phase-dependent resistance included). Consecutive
/// equal voltages are merged. Refused if a level or step count is 0 or the
/// configuration is invalid.
pub fn forc_plan(cfg: &ModelConfig, plan: &ForcPlan) -> Result<Vec<PlannedHold>, ParamError> {
    if plan.levels == 0 {
        return Err(ParamError::new("plan.levels", 0.0, "must be at least 1"));
    }
    if plan.steps == 0 {
        return Err(ParamError::new("plan.steps", 0.0, "must be at least 1"));
    }
    if !(plan.margin.is_finite() && (0.0..=1.0).contains(&plan.margin)) {
        return Err(ParamError::new(
            "plan.margin",
            plan.margin,
            "must be within 0 to 1",
        ));
    }
    cfg.validate()?;
    let ambient = cfg.wire.ambient_c;
    let v_max = cfg.supply.max_voltage_v;
    let wire = Wire::with_physics(cfg.wire, cfg.physics, cfg.learner_hysteresis(ambient)?)?;
    let cold = ambient;
    let hot = wire.thermal().steady_state_c(v_max);
    let (s0, s1) = (cfg.preisach.strain_min, cfg.preisach.strain_max);
    let fraction =
        |heating: bool, t: f64| ((wire.major_strain(heating, t) - s0) / (s1 - s0)).clamp(0.0, 1.0);
    // The band in which each major branch goes from 2 % to 98 %, widened.
    let band = |heating: bool| {
        // Both branches rise with temperature.
        let at = |f: f64| temperature_for_strain(|t| fraction(heating, t), f, cold, hot);
        let (lo, hi) = (at(0.02), at(0.98));
        let m = plan.margin * (hi - lo);
        ((lo - m).max(cold), (hi + m).min(hot))
    };
    let (h_lo, h_hi) = band(true);
    let (c_lo, c_hi) = band(false);
    let spread = |lo: f64, hi: f64, k: usize, n: usize| {
        if n == 1 {
            0.5 * (lo + hi)
        } else {
            lo + (hi - lo) * k as f64 / (n - 1) as f64
        }
    };
    let mut holds: Vec<PlannedHold> = Vec::new();
    let mut push = |t: f64, x: f64| {
        let v = if t >= hot {
            v_max
        } else if t <= cold {
            0.0
        } else {
            wire.steady_voltage_v(t, x).unwrap_or(0.0).clamp(0.0, v_max)
        };
        if holds.last().is_none_or(|h| h.voltage_v != v) {
            holds.push(PlannedHold {
                voltage_v: v,
                target_c: if v == v_max { hot } else { t },
            });
        }
    };
    // From the cold side: saturate at 0 V, heat to a level, cool in steps.
    for k in 0..plan.levels {
        let level = spread(h_lo, h_hi, k, plan.levels);
        let x = fraction(true, level);
        push(cold, 0.0);
        push(level, x);
        let top = level.min(c_hi);
        for j in 1..=plan.steps {
            let t = top - (top - c_lo) * j as f64 / plan.steps as f64;
            push(t, x.min(fraction(false, t)));
        }
    }
    push(cold, 0.0);
    // From the hot side: saturate at the supply limit, cool to a level,
    // heat in steps.
    for k in (0..plan.levels).rev() {
        let level = spread(c_lo, c_hi, k, plan.levels);
        let x = fraction(false, level);
        push(hot, 1.0);
        push(level, x);
        let bottom = level.max(h_lo);
        for j in 1..=plan.steps {
            let t = bottom + (h_hi - bottom) * j as f64 / plan.steps as f64;
            push(t, x.max(fraction(true, t)));
        }
    }
    push(hot, 1.0);
    push(cold, 0.0);
    Ok(holds)
}

/// The voltages of [`forc_plan`].
pub fn forc_voltages(cfg: &ModelConfig, plan: &ForcPlan) -> Result<Vec<f64>, ParamError> {
    Ok(forc_plan(cfg, plan)?
        .into_iter()
        .map(|h| h.voltage_v)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use sma_model::Hysteresis;

    #[test]
    fn the_plan_reverses_inside_both_transformations() {
        let cfg = ModelConfig::default();
        let holds = forc_plan(&cfg, &ForcPlan::default()).expect("plans");
        assert!(
            holds.len() > 100 && holds.len() <= 2 * 8 * 10 + 3,
            "{}",
            holds.len()
        );
        let v_max = cfg.supply.max_voltage_v;
        assert!(holds.iter().all(|h| (0.0..=v_max).contains(&h.voltage_v)));
        assert_eq!(holds[0].voltage_v, 0.0);
        assert_eq!(holds.last().map(|h| h.voltage_v), Some(0.0));
        // Run it on the model: the reversal strains spread over the range.
        let mut wire =
            Wire::new(cfg.wire, cfg.learner_hysteresis(21.0).expect("valid")).expect("valid");
        wire.reset_martensite(21.0);
        let mut strains = Vec::new();
        let mut last = 0.0;
        for h in &holds {
            let s = wire.hold(h.voltage_v, 15.0).expect("valid");
            assert!((s.temperature_c - h.target_c).abs() < 0.5, "{h:?} {s:?}");
            strains.push((h.voltage_v > last, s.strain));
            last = h.voltage_v;
        }
        // Heating reversals (peaks of the cold-side curves) at many strains.
        let range = cfg.preisach.strain_max;
        let mut peaks: Vec<f64> = strains
            .windows(2)
            .filter(|w| w[0].0 && !w[1].0)
            .map(|w| w[0].1 / range)
            .collect();
        peaks.sort_by(f64::total_cmp);
        peaks.dedup_by(|a, b| (*a - *b).abs() < 0.05);
        assert!(peaks.len() >= 6, "{peaks:?}");
        assert!(wire.hysteresis().forgotten_reversals() == 0);
        assert!(
            forc_plan(
                &cfg,
                &ForcPlan {
                    levels: 0,
                    ..Default::default()
                }
            )
            .is_err()
        );
    }
}
