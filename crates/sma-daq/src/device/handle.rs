//! Requests: [`Device::handle`] answers each one, at one reading of the
//! device's clock, so that everything a request starts (a hold, a move, a
//! stream, a run) starts when the events due before it were sent
//! ([`Device::feed`]).

use super::{Board, Device, Hold, Phase, Run, Stream, Tables};
use crate::protocol::{
    Calibration, ErrorCode, Frame, Limits, MAX_STREAM_HZ, MIN_STREAM_HZ, Request, Response,
    SensedBy, capability, status,
};
use sma_model::sensing::{EstimatorInput, StrainEstimator};

/// A request's outcome: a reply now, a reply later (a hold, a move or a
/// run answers from [`poll`](Device::poll)), or a refusal.
type Outcome = Result<Option<Response>, ErrorCode>;

/// Longest `Hold` or `Move` part, device seconds (exclusive).
const MAX_HOLD_S: f32 = 1.0e6;

/// Device seconds as whole µs (a duration already checked to be in
/// `0 … MAX_HOLD_S`).
fn us(duration_s: f32) -> u64 {
    libm::round(f64::from(duration_s) * 1e6) as u64
}

/// Whether `duration_s` is a duration a hold may have.
fn is_duration(duration_s: f32) -> bool {
    (0.0..MAX_HOLD_S).contains(&duration_s)
}

impl<B: Board, T: Tables> Device<B, T> {
    /// Handles one request; returns the immediate reply (a hold replies
    /// later, from [`poll`](Self::poll)).
    pub fn handle(&mut self, frame: &Frame<Request<'_>>) -> Option<Frame<Response>> {
        let now = self.board.now_us();
        self.handle_at(frame, now)
    }

    /// Handles one request as of device time `now`.
    pub(super) fn handle_at(
        &mut self,
        frame: &Frame<Request<'_>>,
        now: u64,
    ) -> Option<Frame<Response>> {
        self.last_host_us = self.board.wall_us();
        let outcome = self.dispatch(frame.seq, &frame.body, now);
        let body = match outcome {
            Ok(Some(body)) => body,
            Ok(None) => return None,
            Err(code) => Response::Error(code),
        };
        Some(Frame {
            seq: frame.seq,
            body,
        })
    }

    fn dispatch(&mut self, seq: u16, request: &Request<'_>, now: u64) -> Outcome {
        let ack = Ok(Some(Response::Ack));
        match *request {
            Request::Hello => {
                // A new host session: a transfer the last one left unfinished
                // is abandoned (its slot never becomes active).
                self.tables.abort();
                Ok(Some(Response::Hello(self.info)))
            }
            Request::SetVoltage { voltage_v } => self.set_voltage(voltage_v, now),
            Request::Hold {
                voltage_v,
                duration_s,
            } => self.start_hold(seq, voltage_v, duration_s, now),
            Request::Move {
                drive_v,
                drive_s,
                hold_v,
                hold_s,
            } => self.start_move(seq, [drive_v, drive_s, hold_v, hold_s], now),
            Request::ReadSample => Ok(Some(Response::Sample(self.sample_at(now)))),
            Request::StartStream { rate_hz } => self.start_stream(rate_hz, now),
            Request::StopStream => {
                self.stream = None;
                ack
            }
            Request::SetLimits(limits) => self.set_limits_at(limits, now).and(ack),
            Request::SetCalibration(c) => self.set_calibration(c).and(ack),
            Request::ClearFault => {
                self.flags &= !status::FAULTS;
                ack
            }
            Request::Heartbeat => ack,
            Request::Stop => {
                self.hold = None;
                self.run = None;
                let _ = self.apply_at(0.0, now);
                ack
            }
            Request::TableBegin { length, crc32 } => self.table_begin(length, crc32, now),
            Request::TableChunk { offset, data } => self.tables.chunk(offset, data).and(ack),
            Request::TableCommit => self.tables.commit().map(|i| Some(Response::Table(i))),
            Request::TableVerify => match self.tables.info() {
                Some(info) => Ok(Some(Response::Table(info))),
                None if T::SUPPORTED => Err(ErrorCode::NoTable),
                None => Err(ErrorCode::Unsupported),
            },
            Request::RunToGoal {
                goal_strain,
                tolerance,
                max_actions,
            } => self.start_run(seq, [goal_strain, tolerance], max_actions, None, now),
            Request::RunToGoalSensed {
                goal_strain,
                tolerance,
                max_actions,
                sensor,
            } => self.start_run(
                seq,
                [goal_strain, tolerance],
                max_actions,
                Some(sensor),
                now,
            ),
        }
    }

    fn busy(&self) -> Result<(), ErrorCode> {
        if self.hold.is_some() || self.run.is_some() {
            Err(ErrorCode::Busy)
        } else {
            Ok(())
        }
    }

    fn set_voltage(&mut self, voltage_v: f32, now: u64) -> Outcome {
        self.busy()?;
        self.apply_at(voltage_v, now)?;
        Ok(Some(Response::Sample(self.sample_at(now))))
    }

    fn start_hold(&mut self, seq: u16, voltage_v: f32, duration_s: f32, now: u64) -> Outcome {
        self.busy()?;
        if !is_duration(duration_s) {
            return Err(ErrorCode::BadValue);
        }
        self.apply_at(voltage_v, now)?;
        self.hold = Some(Hold {
            seq,
            end_us: now.saturating_add(us(duration_s)),
            trips: self.trips,
            then: None,
        });
        Ok(None)
    }

    /// `Move`: `[drive_v, drive_s, hold_v, hold_s]`.
    fn start_move(
        &mut self,
        seq: u16,
        [drive_v, drive_s, hold_v, hold_s]: [f32; 4],
        now: u64,
    ) -> Outcome {
        self.busy()?;
        if !(is_duration(drive_s) && is_duration(hold_s) && hold_v.is_finite()) {
            return Err(ErrorCode::BadValue);
        }
        if hold_v > 0.0 && self.faulted() {
            return Err(ErrorCode::Faulted);
        }
        // The forcing is not a hold in the history (as in a run's fast
        // moves and the host's table loop): only `hold_v` is.
        self.set_at(drive_v, now)?;
        self.hold = Some(Hold {
            seq,
            end_us: now.saturating_add(us(drive_s)),
            trips: self.trips,
            then: Some((hold_v, us(hold_s))),
        });
        Ok(None)
    }

    fn start_stream(&mut self, rate_hz: f32, now: u64) -> Outcome {
        let wall_hz = f64::from(rate_hz) * f64::from(self.info.time_scale);
        if !((MIN_STREAM_HZ..=MAX_STREAM_HZ).contains(&rate_hz)
            && wall_hz <= f64::from(self.ceilings.max_stream_wall_hz))
        {
            return Err(ErrorCode::BadValue);
        }
        let period_us = libm::round(1e6 / f64::from(rate_hz)).max(1.0) as u64;
        self.stream = Some(Stream {
            period_us,
            next_us: now.saturating_add(period_us),
            seq: 0,
        });
        Ok(Some(Response::Ack))
    }

    fn table_begin(&mut self, length: u32, crc32: u32, now: u64) -> Outcome {
        self.busy()?;
        // Erasing a slot can block for a while on a real chip, with no
        // temperature checks meanwhile: the wire goes to 0 V first.
        if T::SUPPORTED {
            let _ = self.apply_at(0.0, now);
        }
        self.tables.begin(length, crc32)?;
        Ok(Some(Response::Ack))
    }

    /// `RunToGoal` (`sensor` `None`) or `RunToGoalSensed`, with `[goal,
    /// tolerance]`.
    fn start_run(
        &mut self,
        seq: u16,
        [goal_strain, tolerance]: [f32; 2],
        max_actions: u16,
        sensor: Option<SensedBy>,
        now: u64,
    ) -> Outcome {
        if !T::SUPPORTED {
            return Err(ErrorCode::Unsupported);
        }
        match sensor {
            // A run closes its loop on the measured strain.
            None if !self.board.measures_position() => return Err(ErrorCode::Unsupported),
            None => {}
            // A sensed run on the wire's resistance.
            Some(_) if self.info.capabilities & capability::MEASURES_CURRENT == 0 => {
                return Err(ErrorCode::NoCurrentSense);
            }
            Some(SensedBy::ResistanceTemperature) if !self.board.has_thermocouple() => {
                return Err(ErrorCode::NoThermocouple);
            }
            Some(_) => {}
        }
        if self.tables.transferring() {
            return Err(ErrorCode::Busy);
        }
        self.busy()?;
        if self.faulted() {
            return Err(ErrorCode::Faulted);
        }
        if !(goal_strain.is_finite() && tolerance.is_finite() && tolerance > 0.0) {
            return Err(ErrorCode::BadValue);
        }
        if self.tables.image().is_none() {
            return Err(ErrorCode::NoTable);
        }
        let (sensing, tolerance) = match sensor {
            None => (None, f64::from(tolerance)),
            Some(sensor) => {
                let (estimator, guard) = self.sensing_map(sensor)?;
                let aim = sma_model::sensing::aim(f64::from(tolerance), guard);
                (Some(estimator), aim)
            }
        };
        // The first step (and its sample) is at the run's start, never
        // before it.
        self.run = Some(Run {
            seq,
            goal: f64::from(goal_strain),
            tolerance,
            max_actions,
            actions: 0,
            next_us: now,
            phase: Phase::Decide,
            started_us: now,
            fresh: true,
            sensing,
        });
        self.closed_loop_for_table();
        Ok(None)
    }

    /// The active table's map for `sensor` and its guard, fraction; refused
    /// with [`ErrorCode::NoSensingMap`] if the table carries none, or one
    /// read from the other input (the thermocouple or the power).
    fn sensing_map(&self, sensor: SensedBy) -> Result<(StrainEstimator, f64), ErrorCode> {
        let input = match sensor {
            SensedBy::Resistance => EstimatorInput::Power,
            SensedBy::ResistanceTemperature => EstimatorInput::Thermocouple,
        };
        match self.tables.image().and_then(|image| image.sensing()) {
            Some(Ok(block)) if block.estimator.input == input => Ok((block.estimator, block.guard)),
            _ => Err(ErrorCode::NoSensingMap),
        }
    }

    /// Sets the limits as `SetLimits` does: refused with
    /// [`ErrorCode::BadValue`] above the ceilings or not finite, with
    /// [`ErrorCode::Busy`] if it would loosen one during a hold or a run.
    pub fn set_limits(&mut self, limits: Limits) -> Result<(), ErrorCode> {
        let now = self.board.now_us();
        self.set_limits_at(limits, now)
    }

    fn set_limits_at(&mut self, limits: Limits, now: u64) -> Result<(), ErrorCode> {
        if !limits.fits_under(&self.ceilings.limits) {
            return Err(ErrorCode::BadValue);
        }
        if (self.hold.is_some() || self.run.is_some()) && !limits.no_looser_than(&self.info.limits)
        {
            return Err(ErrorCode::Busy);
        }
        self.info.limits = limits;
        if self.voltage_v > limits.max_voltage_v {
            self.apply_at(limits.max_voltage_v, now)?;
        }
        Ok(())
    }

    /// Sets the calibration as `SetCalibration` does: refused with
    /// [`ErrorCode::BadValue`] unless [`Calibration::is_valid`], with
    /// [`ErrorCode::Busy`] during a hold or a run.
    pub fn set_calibration(&mut self, calibration: Calibration) -> Result<(), ErrorCode> {
        if !calibration.is_valid() {
            return Err(ErrorCode::BadValue);
        }
        self.busy()?;
        self.calibration = calibration;
        Ok(())
    }
}
