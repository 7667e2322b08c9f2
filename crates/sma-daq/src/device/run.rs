//! Standalone runs: the device's own control loop, running the active
//! table to a goal one action at a time.

use sma_policy::lookup::PolicyInput;

use super::{Board, Device, Run, Tables};
use crate::protocol::{ErrorCode, Frame, Response, RunReport, Sample};

impl<B: Board, T: Tables> Device<B, T> {
    /// One step of a standalone run, at its time: stop at the goal or the
    /// action limit, otherwise look the next voltage up in the table and
    /// apply it for one action period.
    pub(super) fn run_step(&mut self, mut run: Run, emit: &mut dyn FnMut(Frame<Response>)) {
        let sample = self.sample_at(run.next_us);
        let finish = |reached: bool, sample: Sample| Frame {
            seq: run.seq,
            body: Response::Run(RunReport {
                reached,
                actions: run.actions,
                sample,
            }),
        };
        let strain = f64::from(sample.strain);
        if (strain - run.goal).abs() <= run.tolerance {
            self.run = None;
            emit(finish(true, sample));
            return;
        }
        if run.actions >= run.max_actions {
            self.run = None;
            emit(finish(false, sample));
            return;
        }
        let Some((voltage_v, hold_us)) = self.tables.image().map(|image| {
            let second = if image.temperature_space() {
                f64::from(sample.temperature_c)
            } else {
                f64::from(self.voltage_v)
            };
            let input = PolicyInput {
                strain,
                second,
                heating: self.history.heating,
                major: self.history.major,
                goal: run.goal,
            };
            let v = self.approach.voltage(
                &image.policy(),
                &input,
                &self.history,
                f64::from(image.max_voltage_v()),
            );
            (
                v as f32,
                libm::round(f64::from(image.hold_s()) * 1e6) as u64,
            )
        }) else {
            self.run = None;
            emit(Frame {
                seq: run.seq,
                body: Response::Error(ErrorCode::NoTable),
            });
            return;
        };
        if let Err(code) = self.apply_at(voltage_v, run.next_us) {
            self.run = None;
            emit(Frame {
                seq: run.seq,
                body: Response::Error(code),
            });
            return;
        }
        run.actions += 1;
        run.next_us += hold_us.max(1);
        self.run = Some(run);
    }
}
