//! `sma fit --sensor`: the map from the wire's resistance to its strain.

use std::path::Path;

use serde_json::json;
use sma_model::{ModelConfig, Sensor};
use sma_rl::plant::Observation;

use super::{FitArgs, Record};
use crate::error::CliError;
use crate::output::write_json;

/// Fits the resistance-to-strain map of `sensor` to `data` (its measured
/// current and voltage, thermocouple, commanded voltages and position
/// sensor's strain), writes it to `path` and reports its residuals.
pub(super) fn fit_sensing_arm(
    cfg: &ModelConfig,
    args: &FitArgs,
    data: &Record,
    sensor: Sensor,
    path: &Path,
    report: &mut serde_json::Map<String, serde_json::Value>,
) -> Result<(), CliError> {
    if !sensor.is_resistive() {
        return Err(CliError::Usage(format!(
            "--sensor {}: a position sensor has no map to fit (use resistance or resistance+temperature)",
            sensor.name()
        )));
    }
    let record: Vec<Observation> = (0..data.strain.len())
        .map(|i| Observation {
            time_s: data.t_s[i],
            voltage_v: data.voltage_v[i],
            temperature_c: data.temperature_c[i],
            strain: data.strain[i],
            measured_voltage_v: data.measured_voltage_v[i]
                .is_finite()
                .then_some(data.measured_voltage_v[i]),
            current_a: data.current_a[i].is_finite().then_some(data.current_a[i]),
            position_strain: None,
        })
        .collect();
    let map = sma_session::sensing::calibrate(sensor, &record, cfg).map_err(|e| {
        CliError::Usage(format!(
            "--data {}: --sensor {}: {e}; nothing written",
            args.data.display(),
            sensor.name()
        ))
    })?;
    let rms = map.rms_pct.unwrap_or(f64::NAN);
    eprintln!(
        "sensing ({}): {} points, RMS residual {rms:.4} % strain{}",
        sensor.name(),
        map.points,
        map.estimator.shape()
    );
    report.insert(
        "sensing".into(),
        json!({"sensor": sensor.name(), "points": map.points, "rms_residual_pct": rms,
               "file": path.display().to_string()}),
    );
    write_json(
        path,
        &serde_json::to_value(map).map_err(|e| CliError::Plant(e.to_string()))?,
    )
}
