//! Standalone runs: the device's own control loop, running the active
//! table to a goal one action at a time.
//!
//! With a plain table each action holds its voltage for the table's action
//! period. With a *fast* table ([`Image::fast`](sma_policy::Image::fast))
//! the table's voltage is the one to hold, `V_h`, reached by a fast move
//! ([`sma_policy::pulse`]): from the wire's thermal state the device
//! follows, it forces with the supply limit (the table's, or the limit in
//! force if that is lower) or 0 V for the planned time, switches to `V_h`
//! then (a [`Phase::Forcing`] step), and decides again after the dwell.

use sma_policy::lookup::{History, PolicyInput};

use sma_policy::ClosedLoop;

use super::{Board, Device, Phase, Run, Tables};
use crate::protocol::{ErrorCode, Frame, Response, RunReport, Sample, status};

/// Seconds to whole microseconds of device time, at least 1.
fn us(s: f64) -> u64 {
    (libm::round(s * 1e6) as u64).max(1)
}

impl<B: Board, T: Tables> Device<B, T> {
    /// Makes the closed loop the active table's: a new table (another
    /// CRC) gets a new loop, with the policy's model beside the wire when
    /// the image carries one (format 3), the table alone otherwise; the
    /// same table keeps its loop, and with it the twin's offset.
    pub(super) fn closed_loop_for_table(&mut self) {
        let Some(image) = self.tables.image() else {
            return;
        };
        let crc = image.crc32();
        if self.loop_crc != Some(crc) {
            let twin = image.model().and_then(Result::ok).and_then(|m| m.twin());
            self.closed = ClosedLoop::new(twin);
            self.loop_crc = Some(crc);
            self.chain_mark = None;
        }
    }

    /// One step of a standalone run, at its time: the switch from a fast
    /// move's forcing to its hold; or stop at the goal or the action
    /// limit, otherwise look the next voltage up in the table and apply it
    /// (a plain hold, or the forcing of a fast move).
    pub(super) fn run_step(&mut self, mut run: Run, emit: &mut dyn FnMut(Frame<Response>)) {
        let fail = |code: ErrorCode| Frame {
            seq: run.seq,
            body: Response::Error(code),
        };
        if let Phase::Forcing { voltage_v, hold_us } = run.phase {
            if let Err(code) = self.apply_at(voltage_v, run.next_us) {
                self.run = None;
                emit(fail(code));
                return;
            }
            run.phase = Phase::Decide;
            run.next_us = run.next_us.saturating_add(hold_us);
            self.run = Some(run);
            return;
        }
        if let Phase::Planned { voltage_v } = run.phase {
            run.phase = Phase::Decide;
            self.apply_decision(run, voltage_v, emit);
            return;
        }
        if let Phase::Observed {
            strain,
            second,
            history,
        } = run.phase
        {
            run.phase = Phase::Decide;
            self.decide(run, (strain, second, history), emit);
            return;
        }
        let sample = self.sample_at(run.next_us);
        // The report's sample is the run's last: the run is over in it.
        let finish = |reached: bool, sample: Sample| Frame {
            seq: run.seq,
            body: Response::Run(RunReport {
                reached,
                actions: run.actions,
                sample: Sample {
                    status: sample.status & !status::RUNNING,
                    ..sample
                },
                started_us: run.started_us,
            }),
        };
        let strain = f64::from(sample.strain);
        if run.fresh {
            // The run's first sample: the last run's last move measured (if
            // nothing moved the wire since), or a start from here.
            let chained = self.chain_mark == Some(self.applied);
            let settled = self.settled_at(run.next_us);
            self.closed
                .begin(chained, settled, run.tolerance, strain, &self.history);
            run.fresh = false;
        }
        let done = if (strain - run.goal).abs() <= run.tolerance {
            Some(true)
        } else if run.actions >= run.max_actions {
            Some(false)
        } else {
            None
        };
        if let Some(reached) = done {
            self.run = None;
            // The next run continues from here unless something else
            // moves the wire first.
            self.chain_mark = Some(self.applied);
            emit(finish(reached, sample));
            return;
        }
        let Some(second) = self.tables.image().map(|image| {
            if image.temperature_space() {
                f64::from(sample.temperature_c)
            } else {
                f64::from(self.voltage_v)
            }
        }) else {
            self.run = None;
            emit(fail(ErrorCode::NoTable));
            return;
        };
        if self.closed.has_twin() {
            // The decision's first third: the model beside the wire moved
            // to where the wire was measured; the rest at the next polls.
            self.closed.observe(strain, run.goal);
            run.phase = Phase::Observed {
                strain,
                second,
                history: self.history,
            };
            self.run = Some(run);
            return;
        }
        let history = self.history;
        self.decide(run, (strain, second, history), emit);
    }

    /// The voltage of `run`'s next action on the wire measured at `strain`
    /// (and `second`, the table's second input) after `history`, looked up
    /// and applied or, for a fast move with the policy's model, planned at
    /// the next poll.
    fn decide(
        &mut self,
        mut run: Run,
        (strain, second, history): (f64, f64, History),
        emit: &mut dyn FnMut(Frame<Response>),
    ) {
        let fail = |code: ErrorCode| Frame {
            seq: run.seq,
            body: Response::Error(code),
        };
        let Some((voltage_v, fast)) = self.tables.image().map(|image| {
            let input = PolicyInput {
                strain,
                second,
                heating: history.heating,
                major: history.major,
                goal: run.goal,
            };
            let v = self.closed.act(
                &image.policy(),
                &input,
                &history,
                f64::from(image.max_voltage_v()),
            );
            (v as f32, image.fast())
        }) else {
            self.run = None;
            emit(fail(ErrorCode::NoTable));
            return;
        };
        if fast.is_some() && self.closed.has_twin() {
            run.phase = Phase::Planned { voltage_v };
            self.run = Some(run);
            return;
        }
        self.apply_decision(run, voltage_v, emit);
    }

    /// Applies the voltage `voltage_v` a decision of `run` chose, at its
    /// time: a plain hold, or the forcing of a fast move.
    fn apply_decision(
        &mut self,
        mut run: Run,
        voltage_v: f32,
        emit: &mut dyn FnMut(Frame<Response>),
    ) {
        let fail = |code: ErrorCode| Frame {
            seq: run.seq,
            body: Response::Error(code),
        };
        let limit_v = self
            .info
            .limits
            .max_voltage_v
            .min(self.ceilings.limits.max_voltage_v);
        let Some((hold_us, fast, supply_v)) = self.tables.image().map(|image| {
            (
                us(f64::from(image.hold_s())),
                image.fast(),
                image.max_voltage_v(),
            )
        }) else {
            self.run = None;
            emit(fail(ErrorCode::NoTable));
            return;
        };
        // A fast move: forcing with the supply limit the device allows now.
        // With the policy's model, the forcing lasts as long as its latent
        // heat makes it ([`ClosedLoop::plan`]).
        let thermal_v = self.thermal_at(run.next_us);
        let mv = fast.map(|fast| {
            let drive_max_v = f64::from(supply_v.min(limit_v));
            let hold_v = f64::from(voltage_v.min(limit_v));
            self.closed.plan(&fast, thermal_v, hold_v, drive_max_v)
        });
        let at = run.next_us;
        let applied = match mv {
            Some(m) if m.drive_s > 0.0 => {
                run.phase = Phase::Forcing {
                    voltage_v,
                    hold_us: us(m.hold_s),
                };
                run.next_us = run.next_us.saturating_add(us(m.drive_s));
                let set = self.set_at(m.drive_v as f32, at);
                if set.is_ok() && m.latent_s > 0.0 {
                    self.hold_thermal(us(m.latent_s));
                }
                set
            }
            Some(m) => {
                run.next_us = run.next_us.saturating_add(us(m.hold_s));
                self.apply_at(voltage_v, at)
            }
            None => {
                run.next_us = run.next_us.saturating_add(hold_us);
                self.apply_at(voltage_v, at)
            }
        };
        if let Err(code) = applied {
            self.run = None;
            emit(fail(code));
            return;
        }
        run.actions += 1;
        self.run = Some(run);
    }
}
