//! The board of the QEMU machines: an on-chip simulated wire on a virtual
//! clock, and the serve loop that drives it.

use sma_daq::device::{Board, Ceilings, Device};
use sma_daq::protocol::{Limits, capability};
use sma_daq::rig::SimRig;
use sma_daq::store::{MappedFlash, PolicyStore};
use sma_model::sensing::ElectricalSensing;
use sma_model::{ModelConfig, Rng};

use crate::clock::Clock;
use crate::serial::Serial;
use crate::serve::Server;

/// Device seconds per wall-clock second while the device waits for the
/// host; when nothing is due but a timed event the clock jumps to it
/// ([`skip_to`](SimBoard::skip_to)), so a 15 s hold takes no wall time.
pub const TIME_SCALE: u32 = 1000;

/// The simulated board's hard ceilings: the 2.8 V supply, 150 °C, a
/// watchdog of at most 5 s. `SetLimits` may lower them, never raise them.
pub const CEILINGS: Limits = Limits {
    max_voltage_v: 2.8,
    max_temperature_c: 150.0,
    watchdog_ms: 5000,
};

/// Stream samples per wall-clock second the link is trusted with. QEMU's
/// UARTs are not paced at their baud rate; a real one at 115,200 baud
/// carries at least 200 protocol-3 samples a second (57 bytes a stream
/// frame at worst, about 45 typically: docs/protocol.md) and its board says
/// so.
pub const MAX_STREAM_WALL_HZ: f32 = 20_000.0;

/// An on-chip simulated wire behind the [`Board`] seam, on a virtual clock
/// driven by the wall clock `C`.
pub struct SimBoard<C> {
    /// The simulated wire and its sensors.
    pub rig: SimRig,
    clock: C,
    wall_base_us: u64,
    device_us: u64,
    physics_ticks: u64,
    /// The wire's voltage and current as last read (the wire unchanged
    /// since: no voltage set, no physics stepped).
    electrical: Option<(f32, f32)>,
    rng: Rng,
}

impl<C: Clock> SimBoard<C> {
    /// The board with `rig`, device time 0 now.
    pub fn new(rig: SimRig, mut clock: C) -> Self {
        let wall_base_us = clock.micros();
        Self {
            rig,
            clock,
            wall_base_us,
            device_us: 0,
            physics_ticks: 0,
            electrical: None,
            rng: Rng::new(1),
        }
    }

    /// The wire's voltage and current, `R(ξ, T)` of the on-chip wire read
    /// through [`ElectricalSensing::IDEAL`] (the model's values, with a
    /// 20 mA probe at 0 V: no ADC noise or settling, which would cost the
    /// controller's budget on every sample), as `sma virtual-daq
    /// --electrical exact` reads them but with the probe; read once per
    /// state of the wire.
    fn electrical(&mut self) -> (f32, f32) {
        if let Some(r) = self.electrical {
            return r;
        }
        // The wire's resistance is its simulation (a real board reads two
        // ADC channels here): counted with the physics.
        let t0 = self.clock.ticks();
        let (v, i) = ElectricalSensing::IDEAL.measure(
            self.rig.voltage_v(),
            self.rig.resistance_ohm(),
            &mut self.rng,
        );
        let r = (v as f32, i as f32);
        self.electrical = Some(r);
        self.physics_ticks += self.clock.ticks().saturating_sub(t0);
        r
    }

    /// Clock ticks spent integrating the on-chip wire's physics so far
    /// ([`Board::advance_to`]) and computing its resistance for a reading:
    /// what a real board does not run, so the self-test can give the cost
    /// of a control step without it.
    pub fn physics_ticks(&self) -> u64 {
        self.physics_ticks
    }

    /// Lets device time run on with wall time (at [`TIME_SCALE`]).
    pub fn tick(&mut self) {
        let wall = self.clock.micros();
        let elapsed = wall.saturating_sub(self.wall_base_us);
        self.wall_base_us = wall;
        self.device_us += elapsed * u64::from(TIME_SCALE);
    }

    /// Jumps device time forward to `time_us` (nothing happens in between
    /// but the physics, which [`Board::advance_to`] integrates exactly).
    pub fn skip_to(&mut self, time_us: u64) {
        self.device_us = self.device_us.max(time_us);
    }

    /// The wall clock.
    pub fn clock(&mut self) -> &mut C {
        &mut self.clock
    }
}

impl<C: Clock> Board for SimBoard<C> {
    fn ceilings(&self) -> Ceilings {
        Ceilings::for_sensor(CEILINGS, &self.rig.calibration(), MAX_STREAM_WALL_HZ)
    }

    fn thermocouple_raw(&mut self) -> i32 {
        self.rig.thermocouple_raw(0.0)
    }

    fn position_raw(&mut self) -> i32 {
        self.rig.position_raw(0.0)
    }

    fn set_voltage(&mut self, voltage_v: f32) {
        self.rig.set_voltage(voltage_v);
        self.electrical = None;
    }

    fn measured_voltage_v(&mut self) -> Option<f32> {
        Some(self.electrical().0)
    }

    fn current_a(&mut self) -> Option<f32> {
        Some(self.electrical().1)
    }

    fn now_us(&mut self) -> u64 {
        self.device_us
    }

    fn wall_us(&mut self) -> u64 {
        self.clock.micros()
    }

    fn advance_to(&mut self, time_us: u64) {
        let t0 = self.clock.ticks();
        self.electrical = None;
        self.rig.advance_to(time_us);
        self.physics_ticks += self.clock.ticks().saturating_sub(t0);
    }
}

/// The device of a QEMU board: the on-chip wire behind the protocol, with
/// the table slots in `F`.
pub type SimDevice<C, F> = Device<SimBoard<C>, PolicyStore<F>>;

/// The device called `name` on the default wire: its sensors' calibration
/// set, the tables found in `store`.
pub fn device<C: Clock, F: MappedFlash>(
    clock: C,
    store: PolicyStore<F>,
    name: &str,
) -> SimDevice<C, F> {
    let config = ModelConfig::default();
    // The default configuration is valid and its calibration too (the
    // host's tests check both); the firmware has no input at this point.
    let rig = match SimRig::new(&config) {
        Ok(rig) => rig,
        Err(_) => unreachable!("the default configuration is valid"),
    };
    let calibration = rig.calibration();
    let mut device = Device::with_tables(
        SimBoard::new(rig, clock),
        store,
        name,
        crate::VERSION,
        capability::SIMULATED,
        TIME_SCALE as f32,
    );
    // Refused only for an invalid calibration; the device then keeps the
    // protocol's default, and the host sends its own at connect anyway.
    let _ = device.set_calibration(calibration);
    device
}

/// The main loop of a QEMU board: device time follows the wall clock, a
/// pass of the [`Server`], and when the host sent nothing, a jump of the
/// virtual clock to the next timed event (a hold's end, a run step, a
/// stream sample).
pub fn serve<C: Clock, F: MappedFlash, S: Serial>(device: &mut SimDevice<C, F>, port: &mut S) -> ! {
    let mut server: Server = Server::new();
    loop {
        device.board.tick();
        let pass = server.pass(device, port);
        if pass.received == 0 {
            if let Some(t) = device.next_event_us() {
                device.board.skip_to(t);
            }
        }
    }
}
