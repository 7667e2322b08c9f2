//! The timed parts of the device: [`Device::poll`] (stream samples, hold
//! completions, run steps, bounded per call), the watchdog and the
//! temperature cutoff, and when the next event is due.

use super::{Board, Device, Hold, MAX_EVENTS_PER_POLL, Phase, Tables};
use crate::protocol::{ErrorCode, Frame, Response, status};

impl<B: Board, T: Tables> Device<B, T> {
    /// Real time since the last frame from the host, µs.
    pub fn host_silence_us(&mut self) -> u64 {
        self.board.wall_us().saturating_sub(self.last_host_us)
    }

    /// Runs the timed parts: safety checks, stream samples and hold
    /// completions, each passed to `emit`. Call it often. Its work is
    /// bounded whatever the host asked for: the watchdog and the
    /// temperature check run on every call, then at most
    /// [`MAX_EVENTS_PER_POLL`] stream samples and run steps.
    pub fn poll(&mut self, emit: &mut dyn FnMut(Frame<Response>)) {
        self.poll_to_now(emit);
    }

    /// [`poll`](Self::poll), returning the device time it ran the events to.
    pub(super) fn poll_to_now(&mut self, emit: &mut dyn FnMut(Frame<Response>)) -> u64 {
        self.check_watchdog(emit);
        if self.flags & status::OVER_TEMPERATURE == 0 && self.board.sensors_lost() {
            self.cancel_all(emit);
            let now = self.board.now_us();
            self.cut(status::OVER_TEMPERATURE, now);
        }
        let now = self.board.now_us();
        self.skip_missed_samples(now);
        // Stream samples, a hold's end (or a move's switch) and run steps due
        // up to now, each at its own time and in time order.
        for _ in 0..MAX_EVENTS_PER_POLL {
            let h = self.hold.map(|h| h.end_us).filter(|&t| t <= now);
            let s = self.stream.map(|s| s.next_us).filter(|&t| t <= now);
            let r = self.run.map(|r| r.next_us).filter(|&t| t <= now);
            // A hold's end comes first among the events due at or after
            // it: a move's wire must not be moved past its switch at the
            // forcing voltage, and a hold's reply must not follow samples
            // stamped after it.
            match (h, s, r) {
                (Some(th), s, r) if s.is_none_or(|ts| th <= ts) && r.is_none_or(|tr| th <= tr) => {
                    self.hold_event(emit);
                }
                (_, Some(ts), r) if r.is_none_or(|tr| ts <= tr) => self.stream_event(ts, emit),
                (_, _, Some(tr)) => {
                    self.run_event(tr, emit);
                    // A decision that chooses or plans its move at the
                    // next poll: this poll's share of the work is done.
                    if self.run.is_some_and(|r| {
                        matches!(r.phase, Phase::Planned { .. } | Phase::Observed { .. })
                    }) {
                        break;
                    }
                }
                _ => break,
            }
        }
        // Events left over wait for the next poll; the safety check does not.
        let checked_at = self.earliest_due(now);
        if self.switch_due().is_some_and(|t| t <= checked_at) {
            self.switch_move(emit);
        }
        // A hold that has ended is measured at its own end, before the
        // wire is moved on to the check's time (on a time-scaled board a
        // late poll would otherwise stamp a later state with the hold's end).
        if let Some(h) = self
            .hold
            .filter(|h| checked_at >= h.end_us && h.then.is_none())
        {
            self.check_temperature(h.end_us, false);
            if !self.tripped_since(h.trips) {
                self.hold = None;
                let sample = self.sample_at(h.end_us);
                emit(Frame {
                    seq: h.seq,
                    body: Response::Sample(sample),
                });
            }
        }
        self.check_temperature(checked_at, false);
        if let Some(h) = self.hold {
            if self.tripped_since(h.trips) {
                self.hold = None;
                emit(Frame {
                    seq: h.seq,
                    body: Response::Error(ErrorCode::Faulted),
                });
            } else if checked_at >= h.end_us && h.then.is_none() {
                self.hold = None;
                let sample = self.sample_at(h.end_us);
                emit(Frame {
                    seq: h.seq,
                    body: Response::Sample(sample),
                });
            }
        }
        if let Some(r) = self.run {
            if self.faulted() {
                self.run = None;
                emit(Frame {
                    seq: r.seq,
                    body: Response::Error(ErrorCode::Faulted),
                });
            }
        }
        now
    }

    /// The end of a hold, or of a move's forcing, at its own time.
    fn hold_event(&mut self, emit: &mut dyn FnMut(Frame<Response>)) {
        let Some(h) = self.hold else { return };
        if h.then.is_some() {
            self.switch_move(emit);
            return;
        }
        self.check_temperature(h.end_us, false);
        self.hold = None;
        let body = if self.tripped_since(h.trips) {
            Response::Error(ErrorCode::Faulted)
        } else {
            Response::Sample(self.sample_at(h.end_us))
        };
        emit(Frame { seq: h.seq, body });
    }

    /// The stream's sample due at `ts`.
    fn stream_event(&mut self, ts: u64, emit: &mut dyn FnMut(Frame<Response>)) {
        let Some(mut st) = self.stream else { return };
        self.check_temperature(ts, false);
        let sample = self.sample_at(ts);
        emit(Frame {
            seq: st.seq,
            body: Response::Stream(sample),
        });
        st.seq = st.seq.wrapping_add(1);
        st.next_us = st.next_us.saturating_add(st.period_us);
        self.stream = Some(st);
    }

    /// The run's step due at `tr`.
    fn run_event(&mut self, tr: u64, emit: &mut dyn FnMut(Frame<Response>)) {
        let Some(run) = self.run else { return };
        self.check_temperature(tr, false);
        if self.faulted() {
            self.run = None;
            emit(Frame {
                seq: run.seq,
                body: Response::Error(ErrorCode::Faulted),
            });
        } else {
            self.run_step(run, emit);
        }
    }

    /// When a move's forcing ends, if one is in progress.
    fn switch_due(&self) -> Option<u64> {
        self.hold.filter(|h| h.then.is_some()).map(|h| h.end_us)
    }

    /// Ends a move's forcing at its own time: its hold voltage from then
    /// on, for its duration. A wire too hot then is cut (the hold ends with
    /// the fault, below); a voltage refused ends the move with the code.
    fn switch_move(&mut self, emit: &mut dyn FnMut(Frame<Response>)) {
        let Some(h) = self.hold else { return };
        let Some((hold_v, hold_us)) = h.then else {
            return;
        };
        self.check_temperature(h.end_us, false);
        if self.tripped_since(h.trips) {
            // The hold is answered with the fault by the code below.
            self.hold = Some(Hold { then: None, ..h });
            return;
        }
        match self.apply_at(hold_v, h.end_us) {
            Ok(()) => {
                self.hold = Some(Hold {
                    end_us: h.end_us.saturating_add(hold_us),
                    then: None,
                    ..h
                });
            }
            Err(code) => {
                self.hold = None;
                emit(Frame {
                    seq: h.seq,
                    body: Response::Error(code),
                });
            }
        }
    }

    /// No frame from the host for the watchdog time while anything is
    /// active: 0 V, everything cancelled, [`status::WATCHDOG`] latched.
    fn check_watchdog(&mut self, emit: &mut dyn FnMut(Frame<Response>)) {
        let wall = self.board.wall_us();
        let limit = u64::from(self.info.limits.watchdog_ms) * 1000;
        let active = self.voltage_v > 0.0
            || self.hold.is_some()
            || self.stream.is_some()
            || self.run.is_some();
        if !(active && wall.saturating_sub(self.last_host_us) > limit) {
            return;
        }
        self.cancel_all(emit);
        let now = self.board.now_us();
        self.cut(status::WATCHDOG, now);
    }

    /// The stream stopped, a hold and a run answered `Faulted` and ended.
    fn cancel_all(&mut self, emit: &mut dyn FnMut(Frame<Response>)) {
        self.stream = None;
        if let Some(h) = self.hold.take() {
            emit(Frame {
                seq: h.seq,
                body: Response::Error(ErrorCode::Faulted),
            });
        }
        if let Some(r) = self.run.take() {
            emit(Frame {
                seq: r.seq,
                body: Response::Error(ErrorCode::Faulted),
            });
        }
    }

    /// A stream more than [`MAX_EVENTS_PER_POLL`] periods behind (a slow
    /// loop, a clock that jumped) skips the samples it missed; its sequence
    /// number counts them, so the host sees the gap.
    fn skip_missed_samples(&mut self, now: u64) {
        let Some(mut st) = self.stream else { return };
        if st.next_us > now {
            return;
        }
        let behind = (now - st.next_us) / st.period_us + 1;
        let keep = MAX_EVENTS_PER_POLL as u64;
        if behind > keep {
            let skip = behind - keep;
            st.next_us = st.next_us.saturating_add(skip.saturating_mul(st.period_us));
            st.seq = st.seq.wrapping_add(skip as u16);
            self.stream = Some(st);
        }
    }

    /// `now`, or the time of the earliest stream sample or run step still
    /// due (left for the next poll), whichever is earlier: the physics may
    /// not run past an event that has yet to be sampled at its own time.
    fn earliest_due(&self, now: u64) -> u64 {
        [self.stream.map(|s| s.next_us), self.run.map(|r| r.next_us)]
            .into_iter()
            .flatten()
            .fold(now, u64::min)
    }

    /// Latches [`status::OVER_TEMPERATURE`] and cuts the voltage if the wire
    /// reads too hot at device time `t`: above the limit by the calibration,
    /// or above the board's raw ceiling whatever the calibration. Skipped at
    /// 0 V unless `even_at_zero`.
    pub(super) fn check_temperature(&mut self, t: u64, even_at_zero: bool) {
        if self.voltage_v <= 0.0 && !even_at_zero {
            return;
        }
        self.board.advance_to(t);
        let raw = self.board.thermocouple_raw();
        let temperature_c = self.calibration.temperature_c(raw);
        // A NaN reading counts as too hot.
        let too_hot = temperature_c.is_nan() || temperature_c > self.info.limits.max_temperature_c;
        if raw > self.ceilings.max_thermocouple_raw || too_hot {
            self.cut(status::OVER_TEMPERATURE, t);
        }
    }

    /// Device time of the next timed event (a stream sample or a hold's
    /// end), so a scheduler knows how long it may sleep.
    pub fn next_event_us(&self) -> Option<u64> {
        [
            self.stream.map(|s| s.next_us),
            self.hold.map(|h| h.end_us),
            self.run.map(|r| r.next_us),
        ]
        .into_iter()
        .flatten()
        .min()
    }
}
