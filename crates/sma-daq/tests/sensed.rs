//! Sensed standalone runs (`RunToGoalSensed`, issue 24 item 3): a device on
//! a simulated wire that measures its voltage and current but has NO
//! position channel reaches its goals on the estimate from the wire's own
//! resistance, scored here by the wire's true strain; it never reads the
//! position channel; and a device without the map, the current sense or
//! the thermocouple refuses by its error code.

use sma_daq::device::{Board, Ceilings, Device};
use sma_daq::protocol::{
    ErrorCode, Frame, Request, Response, RunReport, SensedBy, capability, status,
};
use sma_daq::rig::SimRig;
use sma_daq::store::{PolicyStore, RamFlash};
use sma_model::sensing::{ElectricalSensing, EstimatorInput, StrainEstimator};
use sma_model::{ModelConfig, Rng, Sensor};
use sma_policy::policy::{Calibration, SensingMap};

const SLOT: u32 = 16 * 1024;

/// The default wire with a resistance that falls by 15 % through the
/// transformation and rises by 5e-4 /°C.
fn config() -> ModelConfig {
    let mut cfg = ModelConfig::default();
    cfg.physics.austenite_resistance_ratio = 0.85;
    cfg.physics.resistance_tc_per_c = 5e-4;
    cfg
}

/// A board that measures the wire's voltage and current exactly (a 20 mA
/// probe at 0 V) and has no position transducer: a read of it is counted.
struct Wire {
    rig: SimRig,
    t_us: u64,
    current: bool,
    thermocouple: bool,
    position_reads: u32,
    rng: Rng,
}

impl Wire {
    fn measure(&mut self) -> (f64, f64) {
        ElectricalSensing::IDEAL.measure(
            self.rig.voltage_v(),
            self.rig.resistance_ohm(),
            &mut self.rng,
        )
    }
}

impl Board for Wire {
    fn ceilings(&self) -> Ceilings {
        Ceilings::for_sensor(
            sma_daq::virtual_device::CEILINGS,
            &self.rig.calibration(),
            20_000.0,
        )
    }
    fn wall_us(&mut self) -> u64 {
        0
    }
    fn thermocouple_raw(&mut self) -> i32 {
        self.rig.thermocouple_raw(0.0)
    }
    fn position_raw(&mut self) -> i32 {
        self.position_reads += 1;
        0
    }
    fn measures_position(&self) -> bool {
        false
    }
    fn has_thermocouple(&self) -> bool {
        self.thermocouple
    }
    fn set_voltage(&mut self, voltage_v: f32) {
        self.rig.set_voltage(voltage_v);
    }
    fn measured_voltage_v(&mut self) -> Option<f32> {
        self.current.then(|| self.measure().0 as f32)
    }
    fn current_a(&mut self) -> Option<f32> {
        self.current.then(|| self.measure().1 as f32)
    }
    fn now_us(&mut self) -> u64 {
        self.t_us
    }
    fn advance_to(&mut self, time_us: u64) {
        self.rig.advance_to(time_us);
    }
}

type Dev = Device<Wire, PolicyStore<RamFlash<Vec<u8>>>>;

fn tiny() -> sma_policy::Policy {
    let text = include_str!("../../sma-policy/tests/data/tiny-policy.json");
    serde_json::from_str(text).expect("policy")
}

/// The map of `config()`'s wire from two known strains (cold at 0, hot at
/// the supply limit), with its true temperature coefficient: what `sma
/// calibrate` finds.
fn map(input: EstimatorInput) -> SensingMap {
    let cfg = config();
    let mut rig = SimRig::new(&cfg).expect("valid");
    let cold = (rig.resistance_ohm(), rig.temperature_c(), rig.strain());
    rig.set_voltage(cfg.supply.max_voltage_v as f32);
    rig.advance_to(120_000_000);
    let hot = (rig.resistance_ohm(), rig.temperature_c(), rig.strain());
    let thermal = cfg.wire.thermal();
    let estimator = StrainEstimator::two_point(
        input,
        cold,
        hot,
        cfg.physics.resistance_tc_per_c,
        thermal.ambient_c,
        thermal.conductance_w_per_k,
    )
    .expect("the resistance changes");
    SensingMap {
        sensor: match input {
            EstimatorInput::Thermocouple => Sensor::ResistanceTemperature,
            EstimatorInput::Power => Sensor::Resistance,
        },
        calibration: Calibration::TwoPoint,
        estimator,
        rms_pct: None,
        error_pct: None,
        points: 2,
    }
}

fn image(sensing: Option<SensingMap>) -> Vec<u8> {
    let mut p = tiny();
    p.metadata.sensing = sensing;
    sma_policy::image::encode(&p).expect("encodes")
}

fn device(img: &[u8], current: bool, thermocouple: bool) -> Dev {
    let cfg = config();
    let rig = SimRig::new(&cfg).expect("valid");
    let calibration = rig.calibration();
    let mut mem = vec![0xffu8; 2 * SLOT as usize];
    mem[..img.len()].copy_from_slice(img);
    let board = Wire {
        rig,
        t_us: 0,
        current,
        thermocouple,
        position_reads: 0,
        rng: Rng::new(1),
    };
    let store = PolicyStore::open(RamFlash::new(mem), SLOT).expect("geometry");
    let mut d = Device::with_tables(board, store, "test", [0, 1, 0], 0, 1.0);
    d.set_calibration(calibration).expect("valid");
    d
}

fn sensed(goal: f64, tolerance: f64, sensor: SensedBy) -> Request<'static> {
    Request::RunToGoalSensed {
        goal_strain: goal as f32,
        tolerance: tolerance as f32,
        max_actions: 40,
        sensor,
    }
}

/// Runs `request` to its end with a stream on; the report and every
/// streamed sample.
fn run(d: &mut Dev, seq: u16, request: Request<'_>) -> Result<(RunReport, Vec<u16>), ErrorCode> {
    assert_eq!(
        d.handle(&Frame {
            seq: 1,
            body: Request::StartStream { rate_hz: 2.0 },
        })
        .map(|f| f.body),
        Some(Response::Ack)
    );
    if let Some(reply) = d.handle(&Frame { seq, body: request }) {
        match reply.body {
            Response::Error(code) => return Err(code),
            other => panic!("{other:?}"),
        }
    }
    let mut streamed = Vec::new();
    for _ in 0..2000 {
        d.board.t_us = d.next_event_us().unwrap_or(d.board.t_us);
        let mut end = None;
        d.poll(&mut |f| match f.body {
            Response::Stream(s) => streamed.push(s.status),
            Response::Run(r) if f.seq == seq => end = Some(Ok(r)),
            Response::Error(code) if f.seq == seq => end = Some(Err(code)),
            _ => {}
        });
        if let Some(end) = end {
            return end.map(|r| (r, streamed));
        }
    }
    panic!("the run never ended");
}

#[test]
fn a_device_without_a_position_channel_reaches_goals_on_its_resistance() {
    let tolerance = 0.001;
    for sensor in [SensedBy::ResistanceTemperature, SensedBy::Resistance] {
        let input = match sensor {
            SensedBy::ResistanceTemperature => EstimatorInput::Thermocouple,
            SensedBy::Resistance => EstimatorInput::Power,
        };
        let mut d = device(&image(Some(map(input))), true, true);
        for (k, goal) in [0.02, 0.008, 0.03, 0.014].into_iter().enumerate() {
            let seq = 10 + k as u16;
            let (r, streamed) = run(&mut d, seq, sensed(goal, tolerance, sensor))
                .unwrap_or_else(|e| panic!("{sensor:?} goal {goal}: {e:?}"));
            let truth = d.board.rig.strain();
            assert!(r.reached, "{sensor:?} goal {goal}: {r:?}");
            assert!(
                (truth - goal).abs() <= tolerance,
                "{sensor:?} goal {goal}: the wire is at {truth}, the estimate {}",
                r.sample.strain
            );
            // The report's strain is the estimate, flagged so, within the
            // aim (inside the tolerance by the two-point guard, 0.02 %).
            assert!(r.sample.status & status::SENSED != 0);
            assert!((f64::from(r.sample.strain) - goal).abs() <= tolerance - 2e-4 + 1e-7);
            assert!(r.sample.contraction_mm.is_nan());
            assert!(!streamed.is_empty());
            assert!(streamed.iter().all(|s| s & status::SENSED != 0));
        }
        // Not once was the position channel read.
        assert_eq!(d.board.position_reads, 0, "{sensor:?}");
        // The same device refuses a run on the position it does not have.
        let position = Request::RunToGoal {
            goal_strain: 0.02,
            tolerance: 0.001,
            max_actions: 40,
        };
        assert_eq!(
            run(&mut d, 30, position).unwrap_err(),
            ErrorCode::Unsupported
        );
        // A sample outside a sensed run is not flagged.
        assert_eq!(d.sample().status & status::SENSED, 0);
    }
}

#[test]
fn a_sensed_run_without_what_it_reads_is_refused_by_code() {
    let goal = sensed(0.02, 0.001, SensedBy::ResistanceTemperature);
    // No map in the table.
    let mut d = device(&image(None), true, true);
    assert_eq!(
        run(&mut d, 5, goal.clone()).unwrap_err(),
        ErrorCode::NoSensingMap
    );
    // A map of the other input.
    let mut d = device(&image(Some(map(EstimatorInput::Power))), true, true);
    assert_eq!(
        run(&mut d, 5, goal.clone()).unwrap_err(),
        ErrorCode::NoSensingMap
    );
    let power = sensed(0.02, 0.001, SensedBy::Resistance);
    assert!(run(&mut d, 6, power.clone()).is_ok());
    // No current sense.
    let img = image(Some(map(EstimatorInput::Thermocouple)));
    let mut d = device(&img, false, true);
    let caps = match d.handle(&Frame {
        seq: 1,
        body: Request::Hello,
    }) {
        Some(Frame {
            body: Response::Hello(info),
            ..
        }) => info.capabilities,
        other => panic!("{other:?}"),
    };
    assert_eq!(caps & capability::MEASURES_CURRENT, 0);
    assert_eq!(
        run(&mut d, 5, goal.clone()).unwrap_err(),
        ErrorCode::NoCurrentSense
    );
    // No thermocouple: refused on it, not on the power.
    let mut d = device(&img, true, false);
    assert_eq!(run(&mut d, 5, goal).unwrap_err(), ErrorCode::NoThermocouple);
    assert_eq!(run(&mut d, 6, power).unwrap_err(), ErrorCode::NoSensingMap);
}

/// The device's estimate of a sample is the host's: both read it through
/// `Sample::reading` with the direction of `sma_model::sensing::Direction`.
#[test]
fn the_device_estimates_what_the_host_estimates_from_the_same_sample() {
    let m = map(EstimatorInput::Thermocouple);
    let mut d = device(&image(Some(m)), true, true);
    let (r, _) = run(
        &mut d,
        5,
        sensed(0.02, 0.001, SensedBy::ResistanceTemperature),
    )
    .expect("runs");
    // After its holds the direction is the history's (the same rule).
    assert!(r.actions > 0);
    let host = m
        .estimator
        .estimate(&r.sample.reading(d.history().heating))
        .expect("a reading");
    assert_eq!(r.sample.strain, host as f32);
}
