//! The NUCLEO-F446RE behind the [`Board`] seam: PWM into a low-side MOSFET
//! (TIM1_CH1 on PA8), the wire's voltage, current and supply through ADC1,
//! the position transducer on ADC1, a MAX31855 on SPI2, the IWDG, and
//! embassy-time's clock. Wiring, parts and calibration: `README.md`.

use embassy_stm32::peripherals::{IWDG, TIM1};
use embassy_stm32::timer::simple_pwm::SimplePwm;
use embassy_stm32::wdg::IndependentWatchdog;
use embassy_time::{Duration, Instant};
use sma_daq::device::{Board, Ceilings};
use sma_daq::protocol::{Calibration, Limits};

use crate::max31855::{self, Fault};

/// The board's hard ceilings: 2.8 V across the wire (the model's supply,
/// Flexinol's rating for the default wire), 150 °C, a host watchdog of at
/// most 5 s. `SetLimits` may lower them, never raise them.
pub const CEILINGS: Limits = Limits {
    max_voltage_v: 2.8,
    max_temperature_c: 150.0,
    watchdog_ms: 5000,
};

/// Stream samples per second USART2 carries at 115,200 baud: 11,520 bytes
/// a second over the longest protocol-3 stream frame, 57 bytes on the wire
/// (docs/protocol.md), is 202.
pub const MAX_STREAM_WALL_HZ: f32 = 200.0;

/// The thermocouple's own calibration (hundredths of a °C, see
/// [`max31855`]): the raw ceiling is its count at the ceiling temperature,
/// whatever a host sends with `SetCalibration`.
pub const THERMOCOUPLE: Calibration = Calibration {
    thermocouple_c_per_count: 1.0 / max31855::COUNTS_PER_C as f32,
    thermocouple_offset_c: 0.0,
    position_mm_per_count: 0.0001,
    position_zero_counts: 0,
    length_mm: 130.0,
};

/// What a faulted or absent thermocouple reads: above every ceiling, so the
/// device cuts the wire and latches the over-temperature fault.
pub const FAULT_RAW: i32 = i32::MAX;

/// The analog front end (README, "Calibration"): VDDA, the dividers, the
/// shunt and the current-sense gain.
pub mod analog {
    /// ADC reference: the Nucleo's VDDA, V, as designed; the firmware
    /// measures it at start against VREFINT ([`super::Analog::measure_vdda`])
    /// and uses this only if that measurement is implausible.
    pub const VREF_V: f32 = 3.3;
    /// Where the factory wrote VREFINT's reading at VDDA = 3.3 V, 30 °C
    /// (STM32F446 datasheet, Table 73 "Internal reference voltage
    /// calibration values": VREFIN_CAL, 2 bytes).
    pub const VREFINT_CAL_ADDR: usize = 0x1FFF_7A2A;
    /// The VDDA at which VREFIN_CAL was taken, V.
    pub const VREFINT_CAL_VDDA_V: f32 = 3.3;
    /// The VDDA readings taken as real, V (the Nucleo's regulator gives
    /// 3.3 V; the F446 runs from 1.8 V, its ADC at full speed from 2.4 V).
    pub const VDDA_PLAUSIBLE_V: core::ops::RangeInclusive<f32> = 2.9..=3.6;
    /// Full scale of the 12-bit ADC.
    pub const FULL_SCALE: f32 = 4095.0;
    /// Supply divider (30 kΩ over 10 kΩ): supply volts per ADC volt.
    pub const SUPPLY_DIVIDER: f32 = 4.0;
    /// Wire low-side (MOSFET drain) divider, the same parts.
    pub const DRAIN_DIVIDER: f32 = 4.0;
    /// Shunt, Ω.
    pub const SHUNT_OHM: f32 = 0.05;
    /// Current-sense amplifier gain (INA180A1), V/V.
    pub const CSA_GAIN: f32 = 20.0;
    /// The supply the firmware accepts, V: outside it the wire gets no
    /// current (a divider that came loose reads 0 V, and a duty computed
    /// from a wrong low supply would over-drive the wire).
    pub const SUPPLY_MIN_V: f32 = 4.0;
    /// See [`SUPPLY_MIN_V`].
    pub const SUPPLY_MAX_V: f32 = 6.0;
    /// Conversions summed per position reading (16 × 12 bits: counts from
    /// 0 to 65,520).
    pub const POSITION_OVERSAMPLE: u32 = 16;
}

/// The PWM frequency, Hz. The wire's thermal time constant (about 1 s)
/// averages any frequency in the kHz; what sets it is the measurement. At
/// 20 kHz a 1 % duty is a 0.5 µs pulse, about the INA180's own settling
/// (350 kHz bandwidth, 2 V/µs): the current reads low at small duties. At
/// 5 kHz the pulse is 2 µs at 1 % and 20 µs at 10 %, while the RC filters
/// (7.5 ms) still leave a ripple under 1 % of full scale (d(1 − d) T / τ =
/// 0.25 × 0.2 / 7.5 at its worst); 2 kHz would lengthen the pulses again
/// but leave 1.7 % of ripple. 5 kHz is audible (a faint whine from the
/// wire and leads), acceptable on a bench; switching losses in Q1 drop 4×.
/// TIM1 runs at 180 MHz: 36,000 counts a period, no prescaler.
pub const PWM_HZ: u32 = 5_000;

/// The duty cycle that heats the wire as `voltage_v` of DC would from a
/// supply of `supply_v`. The wire heats by V²/R and its thermal time
/// constant (about 1 s) averages the 5 kHz PWM, so the mean power must
/// match: duty = (V / V_supply)². (Behind an LC filter, which averages the
/// voltage instead, it would be V / V_supply.)
pub const fn duty_for(voltage_v: f32, supply_v: f32) -> f32 {
    // NaN fails both comparisons: no current.
    if !(voltage_v > 0.0 && supply_v > 0.0) {
        return 0.0;
    }
    let r = (voltage_v / supply_v).min(1.0);
    r * r
}

/// The highest duty the board ever sets, whatever it is asked: the
/// ceiling voltage from the lowest supply it accepts, (2.8 V / 4 V)² = 0.49.
/// A wrong supply reading inside the accepted range, or a bug above, then
/// heats the wire at most as the ceiling does from a 4 V supply, not at
/// full supply.
pub const MAX_DUTY: f32 = duty_for(CEILINGS.max_voltage_v, analog::SUPPLY_MIN_V);

/// At 0 % the wire carries no current, so the drain sits at the supply:
/// both dividers must read within this, V, before the wire gets a duty
/// (a wire or a divider off its terminals, or a Q1 that conducts, reads
/// volts apart).
pub const CONNECTED_WITHIN_V: f32 = 0.3;

/// The wire's measured RMS voltage above which the board cuts it (a Q1
/// stuck on, a divider that reads low): `OVER_VOLTAGE_GAIN` × the voltage
/// asked for + [`OVER_VOLTAGE_MARGIN_V`].
pub const OVER_VOLTAGE_GAIN: f32 = 1.2;
/// See [`OVER_VOLTAGE_GAIN`].
pub const OVER_VOLTAGE_MARGIN_V: f32 = 0.1;

// Checked when this builds (the firmware target has no test harness).
const _: () = {
    assert!(MAX_DUTY > 0.48 && MAX_DUTY < 0.5);
    // The ceiling is reachable from every supply the board accepts.
    assert!(duty_for(CEILINGS.max_voltage_v, analog::SUPPLY_MIN_V) <= MAX_DUTY);
    assert!(duty_for(CEILINGS.max_voltage_v, analog::SUPPLY_MAX_V) <= MAX_DUTY);
    assert!(duty_for(2.5, 5.0) == 0.25);
    assert!(duty_for(2.8, 5.0) < 0.32); // the ceiling from a 5 V supply
    assert!(duty_for(6.0, 5.0) == 1.0);
    assert!(duty_for(0.0, 5.0) == 0.0);
    assert!(duty_for(-1.0, 5.0) == 0.0);
    assert!(duty_for(1.0, 0.0) == 0.0);
    assert!(duty_for(f32::NAN, 5.0) == 0.0);
    assert!(duty_for(1.0, f32::NAN) == 0.0);
};

pub use crate::sensors::{Analog, Thermocouple};

/// How often the duty follows the supply while a voltage is held, and the
/// board's own checks run (the connection at 0 %, the over-voltage).
const DUTY_REFRESH: Duration = Duration::from_millis(1);
/// After a change of duty, how long the filtered measurements take to
/// settle: 5 time constants of the RC filters (README: all 7.5 ms, the
/// drain's R3 ‖ R4 × C3, the current's R6 × C4, the supply's R1 ‖ R2 × C1),
/// where what is left of the step is 0.5 %.
pub const SETTLE: Duration = Duration::from_millis(40);
/// A change of duty smaller than this fraction of it (the refresh
/// following the supply's sag and noise) does not restart [`SETTLE`]; the
/// fraction counts from the duty of the last restart, so a slow drift
/// restarts it once it adds up.
const SETTLE_STEP: f32 = 0.05;

/// Why the board itself refuses to drive the wire. While one stands,
/// [`NucleoBoard`] reports the thermocouple as [`FAULT_RAW`], so the device
/// cuts the voltage and latches over-temperature, and it sets no duty.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
pub enum BoardFault {
    /// At 0 % the drain did not read the supply (within
    /// [`CONNECTED_WITHIN_V`]): the wire or a divider is off, or Q1
    /// conducts; or the check had not run yet when a voltage came.
    NotConnected,
    /// The wire measured above [`OVER_VOLTAGE_GAIN`] × the voltage asked
    /// for + [`OVER_VOLTAGE_MARGIN_V`].
    OverVoltage,
}
/// After a new voltage, when the log reports the measurements (well after
/// [`SETTLE`]).
const REPORT_AFTER: Duration = Duration::from_millis(200);

/// The NUCLEO-F446RE rig.
pub struct NucleoBoard {
    pwm: SimplePwm<'static, TIM1>,
    analog: Analog,
    thermocouple: Thermocouple,
    iwdg: IndependentWatchdog<'static, IWDG>,
    target_v: f32,
    duty: f32,
    next_refresh: Instant,
    fault: Option<Fault>,
    supply_bad: bool,
    report_at: Option<Instant>,
    /// Until when the filtered measurements lag a change of duty.
    settled_at: Instant,
    /// The duty `settled_at` was last set for: small steps of the refresh
    /// count against it, so a slow ramp restarts the settling as well.
    settle_duty: f32,
    /// The last connection check at 0 % passed.
    connected: bool,
    /// What supply − drain reads at 0 % (no current, so truly 0 V across
    /// the wire): the dividers' mismatch and the ADC's offset, V,
    /// subtracted from every measurement of the wire's voltage.
    offset_v: f32,
    /// The board's own fault, and whether the device has read it (as
    /// [`FAULT_RAW`]) since it was raised: it clears only after that.
    board_fault: Option<BoardFault>,
    board_fault_reported: bool,
}

impl NucleoBoard {
    /// The board, its output at 0 (`pwm`'s channel 1 enabled by the
    /// caller, at 0 % duty: the timer drives the gate low) and the IWDG
    /// running.
    pub fn new(
        pwm: SimplePwm<'static, TIM1>,
        analog: Analog,
        thermocouple: Thermocouple,
        iwdg: IndependentWatchdog<'static, IWDG>,
    ) -> Self {
        let mut board = Self {
            pwm,
            analog,
            thermocouple,
            iwdg,
            target_v: 0.0,
            duty: 0.0,
            next_refresh: Instant::now(),
            fault: None,
            supply_bad: false,
            report_at: None,
            // The RC filters charge from power-up.
            settled_at: Instant::now() + SETTLE,
            settle_duty: 0.0,
            connected: false,
            offset_v: 0.0,
            board_fault: None,
            board_fault_reported: false,
        };
        // `main` enabled the channel already, at 0 %, right after the
        // timer was set up: the timer has driven the gate low since.
        board.apply_duty(0.0);
        board
    }

    /// Sets the duty: at most [`MAX_DUTY`], 0 while a board fault stands.
    fn apply_duty(&mut self, duty: f32) {
        let duty = if duty.is_finite() && self.board_fault.is_none() {
            duty.clamp(0.0, MAX_DUTY)
        } else {
            0.0
        };
        let reference = self.settle_duty;
        let changed = if duty == 0.0 || reference == 0.0 {
            duty != reference
        } else {
            (duty - reference).abs() > SETTLE_STEP * reference
        };
        if changed {
            self.settled_at = Instant::now() + SETTLE;
            self.settle_duty = duty;
        }
        let mut ch = self.pwm.ch1();
        if duty <= 0.0 {
            ch.set_duty_cycle_fully_off();
        } else {
            let max = ch.max_duty_cycle();
            ch.set_duty_cycle((duty * max as f32) as u32);
        }
        self.duty = duty;
    }

    /// The duty for the voltage asked for, from the supply measured now; 0
    /// when the supply is outside what the board accepts.
    fn drive(&mut self) {
        if self.target_v <= 0.0 || self.board_fault.is_some() {
            self.apply_duty(0.0);
            return;
        }
        let supply = self.analog.supply_v();
        let bad = !(analog::SUPPLY_MIN_V..=analog::SUPPLY_MAX_V).contains(&supply);
        if bad != self.supply_bad {
            self.supply_bad = bad;
            if bad {
                defmt::error!(
                    "supply {=f32} V outside {=f32}..{=f32} V: wire off",
                    supply,
                    analog::SUPPLY_MIN_V,
                    analog::SUPPLY_MAX_V
                );
            } else {
                defmt::info!("supply {=f32} V: back in range", supply);
            }
        }
        let mut duty = if bad {
            0.0
        } else {
            duty_for(self.target_v, supply)
        };
        if duty > 0.0 && self.duty == 0.0 {
            // From 0 % to on: the wire and both dividers must have agreed
            // at 0 % (measured now if the filters have settled there, else
            // the last check before the duty that just ended).
            if self.settled() {
                self.check_at_zero();
            }
            if !self.connected {
                self.raise(BoardFault::NotConnected);
                duty = 0.0;
            }
        }
        self.apply_duty(duty);
    }

    /// Whether the filtered measurements have caught up with the duty.
    fn settled(&self) -> bool {
        Instant::now() >= self.settled_at
    }

    /// Raises `fault` (logged once), and the duty to 0.
    fn raise(&mut self, fault: BoardFault) {
        if self.board_fault.is_none() {
            let supply = self.analog.supply_v();
            let drain = self.analog.drain_v();
            defmt::error!(
                "board fault {}: wire off, reading the thermocouple as over-temperature (supply {=f32} V, drain {=f32} V, duty {=f32} %, {=f32} V asked)",
                fault,
                supply,
                drain,
                self.duty * 100.0,
                self.target_v
            );
            self.board_fault = Some(fault);
            self.board_fault_reported = false;
        }
        self.apply_duty(0.0);
    }

    /// At 0 %, settled: whether the drain reads the supply. A board fault
    /// the device has seen clears here, once the voltage asked for is 0
    /// (the device has cut it) and the check passes; the device's own
    /// over-temperature latch still waits for the host.
    fn check_at_zero(&mut self) {
        let supply = self.analog.supply_v();
        let drain = self.analog.drain_v();
        // NaN fails the comparison: not connected.
        self.connected = (supply - drain).abs() < CONNECTED_WITHIN_V;
        if self.connected {
            self.offset_v = supply - drain;
        }
        if self.connected
            && self.board_fault.is_some()
            && self.board_fault_reported
            && self.target_v <= 0.0
        {
            defmt::info!(
                "board fault cleared: drain {=f32} V at supply {=f32} V",
                drain,
                supply
            );
            self.board_fault = None;
        }
    }

    /// With a duty on, settled: cuts the wire if it measures well above
    /// the voltage asked for.
    fn check_over_voltage(&mut self) {
        let v = self.wire_rms_v();
        if v > OVER_VOLTAGE_GAIN * self.target_v + OVER_VOLTAGE_MARGIN_V {
            self.raise(BoardFault::OverVoltage);
        }
    }

    /// The wire's RMS voltage from the dividers, whether settled or not,
    /// less the offset measured at 0 %.
    fn wire_rms_v(&mut self) -> f32 {
        let across = (self.analog.supply_v() - self.analog.drain_v() - self.offset_v).max(0.0);
        self.rms(across)
    }

    /// The RMS of a quantity chopped at duty `d` whose average is `avg`:
    /// avg / √d, the DC value that heats the wire the same; 0 at 0 %
    /// (nothing flows). At any duty above 0, small ones included: the plain
    /// average there would under-report by 1 / √d (10× at 1 %).
    fn rms(&self, avg: f32) -> f32 {
        if self.duty > 0.0 {
            avg / libm::sqrtf(self.duty)
        } else {
            0.0
        }
    }
}

impl Board for NucleoBoard {
    fn ceilings(&self) -> Ceilings {
        Ceilings::for_sensor(CEILINGS, &THERMOCOUPLE, MAX_STREAM_WALL_HZ)
    }

    fn thermocouple_raw(&mut self) -> i32 {
        if self.board_fault.is_some() {
            self.board_fault_reported = true;
            return FAULT_RAW;
        }
        let reading = self.thermocouple.read();
        let fault = reading.err();
        if fault != self.fault {
            match fault {
                Some(f) => {
                    defmt::error!("thermocouple fault {}: reading it as over-temperature", f)
                }
                None => defmt::info!("thermocouple reads again"),
            }
            self.fault = fault;
        }
        reading.unwrap_or(FAULT_RAW)
    }

    fn position_raw(&mut self) -> i32 {
        self.analog.position_counts()
    }

    fn set_voltage(&mut self, voltage_v: f32) {
        self.target_v = if voltage_v.is_finite() {
            voltage_v.max(0.0)
        } else {
            0.0
        };
        self.drive();
        self.next_refresh = Instant::now() + DUTY_REFRESH;
        self.report_at = (self.target_v > 0.0).then(|| Instant::now() + REPORT_AFTER);
    }

    /// NaN (sent as is: the host takes a non-finite voltage as no
    /// measurement) for [`SETTLE`] after a change of duty, while the RC
    /// filters still hold the old duty's average and `rms` would divide it
    /// by the new duty's √d. Never `None`: the device would then report the
    /// commanded voltage as if measured, and it asks this once at start to
    /// decide whether the board measures at all.
    fn measured_voltage_v(&mut self) -> Option<f32> {
        Some(if self.settled() {
            self.wire_rms_v()
        } else {
            f32::NAN
        })
    }

    /// NaN for [`SETTLE`] after a change of duty, as the voltage.
    fn current_a(&mut self) -> Option<f32> {
        Some(if self.settled() {
            let avg = self.analog.current_avg_a().max(0.0);
            self.rms(avg)
        } else {
            f32::NAN
        })
    }

    fn feed_hardware_watchdog(&mut self) {
        self.iwdg.pet();
        if Instant::now() >= self.next_refresh {
            if self.target_v > 0.0 {
                // The supply sags under load and drifts: keep the heating
                // power.
                self.drive();
            }
            if self.settled() {
                if self.duty == 0.0 {
                    self.check_at_zero();
                } else if self.target_v > 0.0 {
                    self.check_over_voltage();
                }
            }
            self.next_refresh = Instant::now() + DUTY_REFRESH;
        }
        if self.report_at.is_some_and(|t| Instant::now() >= t) {
            // One line per voltage the host sets: what calibration checks.
            self.report_at = None;
            let supply = self.analog.supply_v();
            let v = self.measured_voltage_v().unwrap_or(0.0);
            let i = self.current_a().unwrap_or(0.0);
            defmt::info!(
                "wire: {=f32} V asked, supply {=f32} V, duty {=f32} %, measured {=f32} V rms, {=f32} A rms, {=f32} ohm",
                self.target_v,
                supply,
                self.duty * 100.0,
                v,
                i,
                if i > 0.01 { v / i } else { 0.0 }
            );
        }
    }

    fn now_us(&mut self) -> u64 {
        Instant::now().as_micros()
    }
}
