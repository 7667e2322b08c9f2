//! [`fit_thermal`]: the steady states and the time constant together, and
//! the wire they make.

use super::samples::{HoldSummary, RigSample, summarize};
use super::steady::{SteadyStateFit, resistance_factor, steady_state};
use super::transient::{TimeConstantFit, time_constant};
use super::{FitError, TemperatureResiduals, check_ranges};
use crate::config::ModelConfig;
use crate::physics::PhysicsParams;
use crate::wire::WireParams;

/// A thermal fit: the steady states, the time constant, and the wire they
/// make.
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalFit {
    /// Steady states.
    pub steady: SteadyStateFit,
    /// The time constant, or why the record cannot determine it (the wire
    /// then keeps its configured convection, and `R_M = K0 / hA` with it).
    pub transient: Result<TimeConstantFit, FitError>,
    /// The time constant in force, s: the fitted one, or the configured.
    pub time_constant_s: f64,
    /// Martensitic steady-state gain `(T_ss − T∞) / V² = 1 / K0`, °C/V².
    pub gain_c_per_v2: f64,
    /// Mean coolant temperature, °C.
    pub ambient_c: f64,
    /// The wire: the configured geometry and material with the fitted
    /// `resistance_ohm` (martensite, 20 °C), `convection_w_per_m2_k` and
    /// `ambient_c`.
    pub wire: WireParams,
    /// The fitted non-idealities: the resistance ratio and temperature
    /// coefficient (1 and 0 where not determined); no latent heat (see
    /// [`fit_latent_heat`](super::fit_latent_heat)), drift or stress shift.
    pub physics: PhysicsParams,
    /// The holds.
    pub holds: Vec<HoldSummary>,
    /// The model's temperature residuals over the record: every hold's
    /// transient from its anchor, with the measured phase and no latent
    /// heat.
    pub residuals: TemperatureResiduals,
    /// Estimated noise of the temperature sensor, °C (spread of the settled
    /// samples).
    pub noise_c: f64,
    /// Points used.
    pub points: usize,
}

/// Fits the heat balance of a real wire to a record of held voltages (see
/// the module docs): the steady states, the time constant from holds that
/// do not change phase, and from them the wire's martensitic resistance,
/// convection, coolant temperature and resistance ratio.
///
/// `strain_range` is the strain of full martensite and full austenite (of
/// a hysteresis fitted to the same record), which turns a strain into an
/// austenite fraction; `wire` gives the geometry and material (the heat
/// capacity `ρ c V_w` that turns `τ` into `hA`). `sample_s` is the
/// sampling period a device record was made with (`sma sim --port --sample`):
/// its samples are spaced by that plus the link's latency, and only with it
/// does the fit know when each voltage was switched on (`sample_s` before
/// the hold's first sample); an evenly spaced record needs none. A record
/// that cannot determine the time constant still fits: the result says why
/// in [`ThermalFit::transient`], and the wire keeps `wire`'s convection.
pub fn fit_thermal(
    samples: &[RigSample],
    strain_range: (f64, f64),
    wire: &WireParams,
    sample_s: Option<f64>,
) -> Result<ThermalFit, FitError> {
    if samples.len() < 8 {
        return Err(FitError::TooFewPoints(samples.len()));
    }
    let vmax = samples.iter().map(|s| s.voltage_v).fold(0.0, f64::max);
    if vmax.is_nan() || vmax <= 0.0 {
        return Err(FitError::NotIdentifiable {
            parameter: "the steady-state gain",
            reason: "no voltage was applied",
        });
    }
    let (holds, noise_c) = summarize(samples, strain_range, sample_s);
    let steady = steady_state(samples, &holds, noise_c)?;
    let transient = time_constant(samples, &holds);
    let thermal = wire.thermal();
    let conductance = match &transient {
        Ok(t) => thermal.heat_capacity_j_per_k / t.time_constant_s,
        Err(_) => thermal.conductance_w_per_k,
    };
    let mut fitted = *wire;
    fitted.convection_w_per_m2_k = conductance / wire.surface_m2();
    fitted.resistance_ohm = steady.k0_v2_per_c / conductance;
    fitted.ambient_c = steady.coolant.mean_c();
    let physics = PhysicsParams {
        austenite_resistance_ratio: steady.austenite_resistance_ratio.unwrap_or(1.0),
        resistance_tc_per_c: steady.resistance_tc_per_c.unwrap_or(0.0),
        ..PhysicsParams::IDEAL
    };
    check_ranges(
        &ModelConfig {
            wire: fitted,
            physics,
            ..ModelConfig::default()
        },
        &["wire.", "physics."],
    )?;
    let tau = thermal.heat_capacity_j_per_k / conductance;
    // The model's own prediction of every transient, from its anchor, with
    // the measured phase.
    let mut pairs = Vec::new();
    for h in &holds {
        let a = &samples[h.anchor];
        let factor = resistance_factor(
            physics.austenite_resistance_ratio,
            physics.resistance_tc_per_c,
            h.phase_fraction,
            h.temperature_c,
        );
        for s in &samples[h.anchor + 1..h.hold.end] {
            let t_ss = steady.coolant.at(s.time_s)
                + h.hold.voltage_v * h.hold.voltage_v / (steady.k0_v2_per_c * factor);
            let t = t_ss + (a.temperature_c - t_ss) * libm::exp(-(s.time_s - h.switch_s) / tau);
            pairs.push((t, s.temperature_c));
        }
    }
    Ok(ThermalFit {
        time_constant_s: tau,
        gain_c_per_v2: 1.0 / steady.k0_v2_per_c,
        ambient_c: fitted.ambient_c,
        wire: fitted,
        physics,
        residuals: TemperatureResiduals::new(pairs.into_iter()),
        steady,
        transient,
        holds,
        noise_c,
        points: samples.len(),
    })
}
