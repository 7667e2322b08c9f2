//! Replaying a record on a fitted wire, and the latent heat that makes the
//! replay fit the holds that transform.

use super::samples::{RigSample, STABLE_PHASE_CHANGE};
use super::thermal::ThermalFit;
use super::transient::golden;
use super::{FitError, StrainResiduals, TemperatureResiduals};
use crate::hysteresis::Hysteresis;
use crate::physics::PhysicsParams;
use crate::wire::Wire;

/// A record replayed on a fitted wire.
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    /// Predicted temperature at each sample, °C (the measured one at each
    /// hold's anchor, where the replay restarts).
    pub temperatures_c: Vec<f64>,
    /// Predicted strain at each sample, fraction.
    pub strains: Vec<f64>,
    /// Whether each sample's temperature was predicted (not an anchor).
    pub predicted: Vec<bool>,
    /// Temperature residuals over the predicted samples.
    pub temperature: TemperatureResiduals,
    /// Strain residuals over every sample with a measured strain.
    pub strain: StrainResiduals,
}

/// Replays the record's holds on the wire of `fit` with `latent_heat_j_per_kg`
/// ([`Wire::with_physics`]), `hysteresis` in the state the record starts in
/// (see [`start_state`](super::start_state)). Each hold restarts from the measured temperature
/// at its anchor (see [`HoldSummary::anchor`](super::HoldSummary::anchor)) with the hysteresis state the
/// replay reached, and the coolant interpolated at its middle.
pub fn replay<H: Hysteresis + Clone>(
    samples: &[RigSample],
    fit: &ThermalFit,
    hysteresis: &H,
    latent_heat_j_per_kg: f64,
) -> Result<Replay, FitError> {
    let n = samples.len();
    let mut temps = vec![f64::NAN; n];
    let mut strains = vec![f64::NAN; n];
    let mut predicted = vec![false; n];
    let physics = PhysicsParams {
        latent_heat_j_per_kg,
        ..fit.physics
    };
    let mut h = hysteresis.clone();
    for hs in fit.holds.iter().filter(|hs| hs.hold.end <= n) {
        let a = hs.anchor;
        let ta = samples[a].temperature_c;
        h.update(ta);
        if !predicted[a] {
            temps[a] = ta;
            strains[a] = h.strain();
        }
        let mid = 0.5 * (samples[a].time_s + samples[hs.hold.end - 1].time_s);
        let mut params = fit.wire;
        params.ambient_c = fit.steady.coolant.at(mid);
        let mut wire = Wire::with_physics(params, physics, h).map_err(FitError::OutOfRange)?;
        for k in a + 1..hs.hold.end {
            let from = if k == a + 1 {
                hs.switch_s
            } else {
                samples[k - 1].time_s
            };
            let dt = (samples[k].time_s - from).max(0.0);
            let s = wire
                .hold(hs.hold.voltage_v, dt)
                .map_err(FitError::OutOfRange)?;
            temps[k] = s.temperature_c;
            strains[k] = s.strain;
            predicted[k] = true;
        }
        h = wire.hysteresis().clone();
    }
    let temperature = TemperatureResiduals::new(
        (0..n)
            .filter(|&k| predicted[k])
            .map(|k| (temps[k], samples[k].temperature_c)),
    );
    let measured: Vec<f64> = samples.iter().map(|s| s.strain).collect();
    let strain = StrainResiduals::new(&strains, &measured);
    Ok(Replay {
        temperatures_c: temps,
        strains,
        predicted,
        temperature,
        strain,
    })
}

/// Largest latent heat the search tries, J/kg (Flexinol's is 24,200).
pub const MAX_LATENT_HEAT_J_PER_KG: f64 = 80_000.0;

/// A latent-heat search.
#[derive(Debug, Clone, PartialEq)]
pub struct LatentHeatFit {
    /// The latent heat, J/kg, if the record determines it.
    pub latent_heat_j_per_kg: Option<f64>,
    /// Why not, if not.
    pub not_determined: Option<&'static str>,
    /// Where the search's minimum was, J/kg.
    pub best_j_per_kg: f64,
    /// RMS temperature residual of the transforming holds without latent
    /// heat, °C.
    pub transient_rms_without_c: f64,
    /// The same at the search's minimum, °C.
    pub transient_rms_best_c: f64,
    /// Holds that transform (`|Δξ| >` [`STABLE_PHASE_CHANGE`]) with their
    /// transient sampled.
    pub holds: usize,
    /// The samples of those transients.
    pub points: usize,
    /// The record replayed with the latent heat written (0 if not
    /// determined).
    pub replay: Replay,
}

/// Finds the latent heat of the transformation from the holds that
/// transform: replays the record ([`replay`]) for latent heats from 0 to
/// [`MAX_LATENT_HEAT_J_PER_KG`] and keeps the one with the smallest squared
/// temperature residual over those holds' transients (each about the
/// hold's own steady offset: latent heat shapes a transient, it does not
/// move its end). It is determined only
/// if it is inside the range searched and improves that residual clearly
/// over none: by at least 10 % and by 25 times the residual variance per
/// point (a 5 σ improvement).
pub fn fit_latent_heat<H: Hysteresis + Clone>(
    samples: &[RigSample],
    fit: &ThermalFit,
    hysteresis: &H,
) -> Result<LatentHeatFit, FitError> {
    // Each transforming hold's transient: from its anchor to its settled
    // end, at most 10 time constants. The residual is taken about the
    // hold's own steady offset (replay − data over its settled samples), so
    // that a steady state off by a drifting coolant or a misfitted
    // hysteresis does not count: latent heat changes the transient's shape,
    // never its end.
    let tau = fit.time_constant_s;
    let mut windows = Vec::new();
    for h in fit.holds.iter().skip(1) {
        if h.phase_change.abs() <= STABLE_PHASE_CHANGE {
            continue;
        }
        let t0 = h.switch_s;
        let transient: Vec<usize> = (h.anchor + 1..h.settled_from)
            .take_while(|&k| samples[k].time_s - t0 <= 10.0 * tau)
            .collect();
        if !transient.is_empty() && h.settled_from < h.hold.end {
            windows.push((transient, h.settled_from..h.hold.end));
        }
    }
    let holds = windows.len();
    let points: usize = windows.iter().map(|w| w.0.len()).sum();
    let ssr = |r: &Replay| -> f64 {
        let miss = |k: usize| r.temperatures_c[k] - samples[k].temperature_c;
        windows
            .iter()
            .map(|(transient, settled)| {
                let offset = settled.clone().map(miss).sum::<f64>() / settled.len() as f64;
                transient
                    .iter()
                    .map(|&k| (miss(k) - offset).powi(2))
                    .sum::<f64>()
            })
            .sum()
    };
    let none = replay(samples, fit, hysteresis, 0.0)?;
    let s0 = ssr(&none);
    let rms = |s: f64| (s / points.max(1) as f64).sqrt();
    let undetermined = |why: &'static str, best: f64, sb: f64, replay: Replay| LatentHeatFit {
        latent_heat_j_per_kg: None,
        not_determined: Some(why),
        best_j_per_kg: best,
        transient_rms_without_c: rms(s0),
        transient_rms_best_c: rms(sb),
        holds,
        points,
        replay,
    };
    if fit.transient.is_err() {
        return Ok(undetermined(
            "the time constant is not determined, and the latent heat can only be read against it",
            0.0,
            s0,
            none,
        ));
    }
    if points < 3 {
        return Ok(undetermined(
            "no hold of the record transforms (|Δξ| > 0.05) with its transient sampled",
            0.0,
            s0,
            none,
        ));
    }
    // A value that cannot be replayed counts as infinitely bad.
    let cost = |l: f64| replay(samples, fit, hysteresis, l).map_or(f64::INFINITY, |r| ssr(&r));
    let steps = 20;
    let grid: Vec<f64> = (0..=steps)
        .map(|k| MAX_LATENT_HEAT_J_PER_KG * k as f64 / steps as f64)
        .collect();
    let values: Vec<f64> = grid
        .iter()
        .map(|&l| if l == 0.0 { s0 } else { cost(l) })
        .collect();
    let k = (0..values.len())
        .min_by(|&a, &b| values[a].total_cmp(&values[b]))
        .unwrap_or(0);
    let best = if k == 0 {
        0.0
    } else if k == steps {
        MAX_LATENT_HEAT_J_PER_KG
    } else {
        golden(cost, grid[k - 1], grid[k + 1], 18)
    };
    let with = replay(samples, fit, hysteresis, best)?;
    let sb = ssr(&with);
    let variance = sb / (points - 1) as f64;
    if k == steps {
        return Ok(undetermined(
            "the transients want more latent heat than any wire has: the thermal constants or the hysteresis do not fit these holds",
            best,
            sb,
            none,
        ));
    }
    if !(best > 0.0 && sb <= 0.9 * s0 && s0 - sb >= 25.0 * variance) {
        return Ok(undetermined(
            "no latent heat improves the transients of the holds that transform clearly (10 % and 5 σ)",
            best,
            sb,
            none,
        ));
    }
    Ok(LatentHeatFit {
        latent_heat_j_per_kg: Some(best),
        not_determined: None,
        best_j_per_kg: best,
        transient_rms_without_c: rms(s0),
        transient_rms_best_c: rms(sb),
        holds,
        points,
        replay: with,
    })
}
