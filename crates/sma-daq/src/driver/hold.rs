//! Timed requests and their lost replies: waiting for a reply that comes
//! after device time ([`Daq::hold`]), and recovering a `Hold` whose reply
//! did not come (see the module docs of [`driver`](super)).

use std::time::{Duration, Instant};

use super::{Daq, DaqError, FAULT_FLAGS};
use crate::protocol::{Endpoint, Sample, endpoint, status};

impl Daq {
    /// Waits for the reply to `seq` (a request of endpoint `E` that
    /// answers after `device_s` of device time), sending heartbeats to keep
    /// the watchdog fed. With `on_stream`, streamed samples are handed to it
    /// as they come (otherwise they stay queued); it returns `false` to give
    /// up, and then this returns `None`. A refusal is an error.
    pub(super) async fn await_timed<E: Endpoint>(
        &mut self,
        seq: u16,
        device_s: f64,
        mut on_stream: Option<&mut dyn FnMut(&Sample) -> bool>,
    ) -> Result<Option<E::Reply>, DaqError> {
        let scale = f64::from(self.info().time_scale).max(1e-6);
        let wall = Duration::from_secs_f64(device_s / scale);
        let deadline = Instant::now() + wall + self.timeout;
        let beat = self.heartbeat_period();
        loop {
            let next_beat = (Instant::now() + beat).min(deadline);
            let reply = self.receive(seq, next_beat).await?;
            if let Some(f) = on_stream.as_mut() {
                let mut go_on = true;
                while let Some(s) = self.stream.pop_front() {
                    go_on &= f(&s.body);
                }
                if !go_on {
                    return Ok(None);
                }
            }
            match reply {
                Some(reply) => return self.typed::<E>(reply).map(Some),
                None if Instant::now() >= deadline => {
                    return Err(DaqError::Timeout {
                        port: self.port_name.clone(),
                        request: E::NAME,
                        waited_ms: (wall + self.timeout).as_millis() as u64,
                        attempts: 1,
                    });
                }
                None => {
                    // Heartbeat without waiting for its Ack (it is dropped on receipt).
                    let hb = self.next_seq();
                    self.send(hb, &endpoint::Heartbeat.request()).await?;
                }
            }
        }
    }

    /// Holds `voltage_v` for `duration_s` of device time and returns the
    /// sample at its end; heartbeats keep the watchdog fed meanwhile. A late
    /// or lost reply is recovered as the module docs say.
    pub async fn hold(&mut self, voltage_v: f64, duration_s: f64) -> Result<Sample, DaqError> {
        let hold = endpoint::Hold {
            voltage_v: voltage_v as f32,
            duration_s: duration_s as f32,
        };
        self.timed(&hold, voltage_v, duration_s, None).await
    }

    /// A fast move (`Move`, on a device with
    /// [`MOVES`](crate::protocol::capability::MOVES)): `drive_v` for
    /// `drive_s`, then `hold_v` for `hold_s`, switched on the device's
    /// clock; the sample at its end. Streamed samples that arrive meanwhile
    /// are passed to `on_stream` (otherwise they stay queued). Recovered
    /// like a [`hold`](Self::hold) of `hold_v`.
    pub async fn apply_move(
        &mut self,
        drive_v: f64,
        drive_s: f64,
        hold_v: f64,
        hold_s: f64,
        on_stream: Option<&mut dyn FnMut(&Sample) -> bool>,
    ) -> Result<Sample, DaqError> {
        let mv = endpoint::Move {
            drive_v: drive_v as f32,
            drive_s: drive_s as f32,
            hold_v: hold_v as f32,
            hold_s: hold_s as f32,
        };
        self.timed(&mv, hold_v, drive_s + hold_s, on_stream).await
    }

    /// Sends a timed request (`Hold`, `Move`) ending at `final_v` after
    /// `duration_s` and waits for its sample, recovering a lost reply once.
    async fn timed<E: Endpoint<Reply = Sample>>(
        &mut self,
        request: &E,
        final_v: f64,
        duration_s: f64,
        mut on_stream: Option<&mut dyn FnMut(&Sample) -> bool>,
    ) -> Result<Sample, DaqError> {
        let mut sent_again = false;
        loop {
            let seq = self.next_seq();
            self.send(seq, &request.request()).await?;
            let passed = on_stream
                .as_mut()
                .map(|f| &mut **f as &mut dyn FnMut(&Sample) -> bool);
            match self.await_timed::<E>(seq, duration_s, passed).await {
                Ok(Some(s)) => return Ok(s),
                Ok(None) => {
                    return Err(DaqError::Interrupted {
                        port: self.port_name.clone(),
                    });
                }
                Err(DaqError::Timeout { .. }) => {}
                Err(e) => return Err(e),
            }
            match self.recover_hold::<E>(seq, final_v).await? {
                Some(s) => return Ok(s),
                None if !sent_again => sent_again = true,
                None => {
                    return Err(DaqError::Timeout {
                        port: self.port_name.clone(),
                        request: E::NAME,
                        waited_ms: 0,
                        attempts: 2,
                    });
                }
            }
        }
    }

    /// After a `Hold` or a `Move` (sequence `seq`) got no reply in time: its
    /// outcome sample, or `None` if the device never ran it.
    async fn recover_hold<E: Endpoint<Reply = Sample>>(
        &mut self,
        seq: u16,
        voltage_v: f64,
    ) -> Result<Option<Sample>, DaqError> {
        self.late_seq = Some(seq);
        self.late = None;
        let outcome = self.recover_hold_inner::<E>(seq, voltage_v).await;
        self.late_seq = None;
        self.late = None;
        outcome
    }

    async fn recover_hold_inner<E: Endpoint<Reply = Sample>>(
        &mut self,
        seq: u16,
        voltage_v: f64,
    ) -> Result<Option<Sample>, DaqError> {
        let begin = Instant::now();
        let late = |daq: &mut Self| -> Option<Result<Option<Sample>, DaqError>> {
            let reply = daq.late.take()?;
            Some(daq.typed::<E>(reply).map(Some))
        };
        loop {
            if let Some(r) = late(self) {
                return r;
            }
            if self.stopping() {
                self.halt().await;
                return Err(DaqError::Interrupted {
                    port: self.port_name.clone(),
                });
            }
            let s = match self.read_sample().await {
                Ok(s) => s,
                Err(DaqError::Timeout { .. }) if begin.elapsed() < self.patience => continue,
                Err(DaqError::Timeout { attempts, .. }) => {
                    return Err(DaqError::Timeout {
                        port: self.port_name.clone(),
                        request: E::NAME,
                        waited_ms: begin.elapsed().as_millis() as u64,
                        attempts,
                    });
                }
                Err(e) => return Err(e),
            };
            if let Some(r) = late(self) {
                return r;
            }
            if s.status & FAULT_FLAGS != 0 {
                return Err(DaqError::Faulted {
                    port: self.port_name.clone(),
                    status: s.status,
                });
            }
            if s.status & status::HOLDING != 0 {
                // Still on it: wait a while for the late reply.
                self.wait_for_late(seq).await?;
                continue;
            }
            let commanded = (voltage_v as f32).clamp(0.0, self.info().limits.max_voltage_v);
            // The commanded voltage, not the measured one: a sagging supply
            // must not make a hold that ran look like one that did not.
            return Ok(
                ((s.commanded_v - commanded).abs() <= 1e-6 * commanded.max(1.0)).then_some(s),
            );
        }
    }

    /// How often the host sends a frame while it waits: a quarter of the
    /// watchdog in force (at least 10 ms).
    pub(super) fn heartbeat_period(&self) -> Duration {
        Duration::from_millis(u64::from(self.info().limits.watchdog_ms / 4).max(10))
    }

    /// Waits up to a heartbeat period (at most the timeout) for the late
    /// reply to `seq` and keeps it in `late`; the caller's next
    /// `ReadSample` feeds the watchdog.
    pub(super) async fn wait_for_late(&mut self, seq: u16) -> Result<(), DaqError> {
        let wait = self.heartbeat_period().min(self.timeout);
        if let Some(reply) = self.receive(seq, Instant::now() + wait).await? {
            self.late = Some(reply);
        }
        Ok(())
    }
}
