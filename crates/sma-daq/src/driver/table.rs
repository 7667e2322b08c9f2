//! Policy tables on the device: reading the active one, the transfer
//! (begin, chunks, commit, verify after a lost commit) and standalone runs
//! of it to a goal.

use std::time::{Duration, Instant};

use super::{Daq, DaqError, FAULT_FLAGS, image_crc};
use crate::protocol::{
    Endpoint, ErrorCode, MAX_CHUNK, Request, RunReport, Sample, SensedBy, TableInfo, capability,
    endpoint, status,
};

impl Daq {
    /// [`call`](Self::call) with at least 10 s to answer.
    async fn slow_call<E: Endpoint>(&mut self, request: &E) -> Result<E::Reply, DaqError> {
        let saved = self.timeout;
        self.timeout = saved.max(Duration::from_secs(10));
        let reply = self.call(request).await;
        self.timeout = saved;
        reply
    }

    /// The active policy table, `None` if the device has none (or no tables).
    pub async fn table_info(&mut self) -> Result<Option<TableInfo>, DaqError> {
        if self.info().capabilities & capability::POLICY_TABLE == 0 {
            return Ok(None);
        }
        match self.call(&endpoint::TableVerify).await {
            Ok(info) => Ok(Some(info)),
            Err(DaqError::Refused {
                code: ErrorCode::NoTable,
                ..
            }) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// Transfers a policy image into the device's inactive slot and makes it
    /// active once the device has verified it. `bytes` are sent as they are
    /// and `crc32` is announced for them ([`announced_crc`](Self::announced_crc)
    /// of the true image: a transfer damaged on the way is refused at
    /// commit). A lost commit reply is resolved with `TableVerify`: the
    /// transfer succeeded if the active table has the image's length and
    /// CRC and a newer generation than before. `progress` hears
    /// the bytes sent so far and may stop the transfer by returning `false`
    /// (the old table stays active). Returns the new active table.
    pub async fn flash_table(
        &mut self,
        bytes: &[u8],
        crc32: u32,
        progress: &mut dyn FnMut(usize) -> bool,
    ) -> Result<TableInfo, DaqError> {
        self.require(capability::POLICY_TABLE, "flash a policy table")?;
        let before = self.table_info().await?;
        // Erasing and verifying a slot can take a while on a real chip.
        self.slow_call(&endpoint::TableBegin {
            length: bytes.len() as u32,
            crc32,
        })
        .await?;
        let mut sent = 0;
        for chunk in bytes.chunks(MAX_CHUNK) {
            self.call(&endpoint::TableChunk {
                offset: sent as u32,
                data: chunk,
            })
            .await?;
            sent += chunk.len();
            if !progress(sent) {
                return Err(DaqError::Stopped {
                    port: self.port_name.clone(),
                    sent,
                    total: bytes.len(),
                });
            }
        }
        match self.slow_call(&endpoint::TableCommit).await {
            Ok(info) => Ok(info),
            Err(DaqError::Timeout { .. }) => {
                // The reply was lost (or late): the active table says
                // whether the commit happened.
                let now = self.table_info().await?;
                let ours = now.filter(|t| {
                    t.length as usize == bytes.len()
                        && t.crc32 == image_crc(bytes)
                        && before.is_none_or(|b| t.generation > b.generation)
                });
                ours.ok_or(DaqError::CommitLost {
                    port: self.port_name.clone(),
                })
            }
            Err(e) => Err(e),
        }
    }

    /// Asks the device to reach `goal_strain` (fraction) within `tolerance`
    /// by its own table lookup, in at most `max_actions` actions of
    /// `hold_s` device seconds each; streamed samples are passed to
    /// `on_sample` as they come, and it may cancel the run by returning
    /// `false` (the device is told to stop, 0 V). Heartbeats keep the
    /// watchdog fed meanwhile.
    pub async fn run_to_goal(
        &mut self,
        goal_strain: f64,
        tolerance: f64,
        max_actions: u16,
        hold_s: f64,
        on_sample: &mut dyn FnMut(&Sample) -> bool,
    ) -> Result<RunReport, DaqError> {
        let run = endpoint::RunToGoal {
            goal_strain: goal_strain as f32,
            tolerance: tolerance as f32,
            max_actions,
        };
        self.run_request(run.request(), max_actions, hold_s, on_sample)
            .await
    }

    /// [`run_to_goal`](Self::run_to_goal) closed on the wire's own
    /// resistance (`RunToGoalSensed`): the device estimates the strain with
    /// its table's sensing map for `sensor` and never reads its position
    /// channel; the report's sample, and the streamed ones, carry the
    /// estimate as `strain` ([`status::SENSED`]).
    /// A device without the map, the current sense or the thermocouple is
    /// refused by name ([`DaqError::NoSense`]).
    pub async fn run_to_goal_sensed(
        &mut self,
        [goal_strain, tolerance]: [f64; 2],
        max_actions: u16,
        hold_s: f64,
        sensor: SensedBy,
        on_sample: &mut dyn FnMut(&Sample) -> bool,
    ) -> Result<RunReport, DaqError> {
        let run = endpoint::RunToGoalSensed {
            goal_strain: goal_strain as f32,
            tolerance: tolerance as f32,
            max_actions,
            sensor,
        };
        let what = |code: ErrorCode| match code {
            ErrorCode::NoSensingMap => Some(
                "the device's table has no resistance-to-strain map for it (the device answered \
                 NoSensingMap); flash a policy calibrated with `sma adapt --sensor …`, whose \
                 image carries its map",
            ),
            ErrorCode::NoCurrentSense => {
                Some("the device does not measure the wire's current (it answered NoCurrentSense)")
            }
            ErrorCode::NoThermocouple => {
                Some("the device has no thermocouple (it answered NoThermocouple)")
            }
            _ => None,
        };
        match self
            .run_request(run.request(), max_actions, hold_s, on_sample)
            .await
        {
            Err(DaqError::Refused { port, code, .. }) if what(code).is_some() => {
                Err(DaqError::NoSense {
                    port,
                    sensor: sensor.sensor().name(),
                    what: what(code).unwrap_or_default().to_string(),
                })
            }
            other => other,
        }
    }

    /// Sends a run's `request` and follows it to its report.
    async fn run_request(
        &mut self,
        request: Request<'_>,
        max_actions: u16,
        hold_s: f64,
        on_sample: &mut dyn FnMut(&Sample) -> bool,
    ) -> Result<RunReport, DaqError> {
        self.require(capability::POLICY_TABLE, "run to a goal on its own")?;
        let seq = self.next_seq();
        self.send(seq, &request).await?;
        let device_s = f64::from(max_actions) * hold_s;
        let outcome = match self
            .await_timed::<endpoint::RunToGoal>(seq, device_s, Some(&mut *on_sample))
            .await
        {
            Err(DaqError::Timeout { .. }) => self.recover_run(seq, device_s, on_sample).await?,
            other => other?,
        };
        match outcome {
            Some(report) => Ok(report),
            None => {
                self.call(&endpoint::Stop).await?;
                Err(DaqError::Cancelled {
                    port: self.port_name.clone(),
                })
            }
        }
    }

    /// A run whose report did not come within its device time at the
    /// device's time scale plus the timeout. A device can be slower than its
    /// time scale says (an emulator computing the wire's physics: its clock
    /// runs slower while it works), so the host asks for samples: while
    /// they say `RUNNING`, the device's clock has not gone a whole run's
    /// time (`device_s`) past the first of them and the device answers
    /// within [`Daq::patience`], it waits for the report, passing streamed
    /// samples on; a latched fault is an error; a device no longer running
    /// without a report (lost) or one running past that bound is a timeout.
    async fn recover_run(
        &mut self,
        seq: u16,
        device_s: f64,
        on_sample: &mut dyn FnMut(&Sample) -> bool,
    ) -> Result<Option<RunReport>, DaqError> {
        self.late_seq = Some(seq);
        self.late = None;
        let outcome = self.recover_run_inner(seq, device_s, on_sample).await;
        self.late_seq = None;
        self.late = None;
        outcome
    }

    async fn recover_run_inner(
        &mut self,
        seq: u16,
        device_s: f64,
        on_sample: &mut dyn FnMut(&Sample) -> bool,
    ) -> Result<Option<RunReport>, DaqError> {
        let begin = Instant::now();
        let mut answered = Instant::now();
        let mut first_us = None;
        let timeout = |daq: &Self, attempts: u32| DaqError::Timeout {
            port: daq.port_name.clone(),
            request: "RunToGoal",
            waited_ms: begin.elapsed().as_millis() as u64,
            attempts,
        };
        loop {
            let mut go_on = true;
            while let Some(s) = self.stream.pop_front() {
                go_on &= on_sample(&s.body);
            }
            if let Some(reply) = self.late.take() {
                return self.typed::<endpoint::RunToGoal>(reply).map(Some);
            }
            if !go_on || self.stopping() {
                return Ok(None);
            }
            let s = match self.read_sample().await {
                Ok(s) => s,
                Err(DaqError::Timeout { .. }) if answered.elapsed() < self.patience => continue,
                Err(DaqError::Timeout { attempts, .. }) => return Err(timeout(self, attempts)),
                Err(e) => return Err(e),
            };
            answered = Instant::now();
            if self.late.is_some() {
                continue;
            }
            if s.status & FAULT_FLAGS != 0 {
                return Err(DaqError::Faulted {
                    port: self.port_name.clone(),
                    status: s.status,
                });
            }
            let first = *first_us.get_or_insert(s.time_us);
            let within = (s.time_us.saturating_sub(first) as f64) * 1e-6 <= device_s;
            if s.status & status::RUNNING == 0 || !within {
                return Err(timeout(self, 1));
            }
            // Still running: wait a while for the report.
            self.wait_for_late(seq).await?;
        }
    }
}
