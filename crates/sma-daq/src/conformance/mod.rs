//! `sma conformance`: the promises of `docs/protocol.md` checked against a
//! device, one [`Check`] each, with the evidence (what was sent, what came
//! back).
//!
//! Every check is listed in [`ALL`] with its promise and the section of
//! `docs/protocol.md` that makes it; `docs/protocol.md` ("Building your own
//! device") has the same table, held true by a test. The checks speak raw
//! frames ([`RawLink`]; not [`crate::driver::Daq`], which would retry,
//! resynchronize and hide what the device did). Those that could drive
//! current through the wire of a device that broke its promise run only
//! with [`Options::allow_power`], and keep within the limits the device
//! reported; without it they are skipped, saying so. The device is left
//! at 0 V, streams stopped, any transfer abandoned, its limits as they
//! were, however the run ends ([`run`]).

mod defs;
mod framing;
mod holds;
mod limits;
mod link;
mod requests;
mod safety;
mod standalone;
mod streams;
mod tables;

pub use defs::{ALL, Def};
pub use link::{RawLink, Reply, raw_of, wire_frame, wire_of};

use std::time::Duration;

use crate::protocol::{DeviceInfo, Limits, Request};

/// A check's result.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    /// The device kept the promise.
    Pass,
    /// It did not.
    Fail,
    /// Not run (why is in the evidence).
    Skip,
}

impl Outcome {
    /// `PASS`, `FAIL` or `SKIP`.
    pub fn label(self) -> &'static str {
        match self {
            Outcome::Pass => "PASS",
            Outcome::Fail => "FAIL",
            Outcome::Skip => "SKIP",
        }
    }
}

/// One promise of the protocol, checked.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Check {
    /// Short name (`bad-crc`, …), as in [`ALL`].
    pub name: &'static str,
    /// What `docs/protocol.md` promises.
    pub promise: &'static str,
    /// The section of `docs/protocol.md` that promises it.
    pub section: &'static str,
    /// Whether the device kept it.
    pub result: Outcome,
    /// What was sent and what came back (or why the check was skipped).
    pub evidence: String,
}

/// How the suite runs.
#[derive(Debug, Clone, Copy)]
pub struct Options {
    /// Run the checks that drive current through the wire.
    pub allow_power: bool,
    /// The watchdog the watchdog checks set, ms (the board's ceiling if
    /// lower): fed for twice that, then starved for twice that. Long
    /// enough that a loaded host (or an emulator that stalls its guest)
    /// does not starve it by accident while it is fed.
    pub watchdog_ms: u32,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            allow_power: false,
            watchdog_ms: 1000,
        }
    }
}

/// The outcome of a run: every check, in order, the device's `Hello` and
/// the I/O error or interruption that ended it early, if any.
#[derive(Debug)]
pub struct Report {
    /// The checks, in the order of [`ALL`].
    pub checks: Vec<Check>,
    /// What the device said it is.
    pub info: Option<DeviceInfo>,
    /// What ended the run early.
    pub error: Option<std::io::Error>,
}

/// The state of a run: the link, the sequence numbers, what the device
/// said it is, and the checks so far.
pub struct Suite<'a> {
    link: &'a mut RawLink,
    seq: u16,
    info: DeviceInfo,
    opts: Options,
    checks: Vec<Check>,
    stop: &'a dyn Fn() -> bool,
    /// A check latched a fault on purpose and has not cleared it yet: the
    /// run, if it ends now, clears it (the device is left as it was found).
    own_fault: bool,
}

/// A request sent and what came back.
pub struct Exchange {
    /// The request's sequence number.
    pub seq: u16,
    /// The reply.
    pub reply: Reply,
    /// `Request → reply`, for the evidence.
    pub line: String,
    /// Where its reply came among those of one `Suite::ask_all` (none:
    /// it did not come).
    pub order: Option<usize>,
}

impl<'a> Suite<'a> {
    fn next_seq(&mut self) -> u16 {
        self.seq = self.seq.wrapping_add(1).max(1);
        self.seq
    }

    /// Sends `request` and waits for its reply.
    async fn ask(&mut self, request: &Request<'_>) -> std::io::Result<Exchange> {
        let seq = self.next_seq();
        self.link.send(seq, request).await?;
        let (reply, late) = self.link.reply_to(seq).await?;
        let line = exchange_line(request, &reply, late);
        Ok(Exchange {
            seq,
            reply,
            line,
            order: Some(0),
        })
    }

    /// Sends every one of `requests` in one write, then reads their
    /// replies, in whatever order they come (a device must take frames as
    /// fast as the link brings them: one whose clock jumps while the host
    /// is quiet sees them all before it moves on). The replies of those
    /// at the indices in `later` (a hold's, which comes when it ends) are
    /// not waited for: their exchange says what came meanwhile, if
    /// anything.
    async fn ask_all(
        &mut self,
        requests: &[Request<'_>],
        later: &[usize],
    ) -> std::io::Result<Vec<Exchange>> {
        let mut bytes = Vec::new();
        let mut seqs = Vec::new();
        for r in requests {
            let seq = self.next_seq();
            bytes.extend(wire_frame(seq, r));
            seqs.push(seq);
        }
        self.link.write(&bytes).await?;
        let mut replies: Vec<Option<Reply>> = vec![None; requests.len()];
        let mut order: Vec<Option<usize>> = vec![None; requests.len()];
        let mut n = 0;
        let awaited = |replies: &[Option<Reply>]| {
            replies
                .iter()
                .enumerate()
                .all(|(i, r)| r.is_some() || later.contains(&i))
        };
        let mut other = 0;
        while !awaited(&replies) {
            let reply = self.link.reply().await?;
            let Reply::Frame(f) = &reply else { break };
            match seqs.iter().position(|&q| q == f.seq) {
                Some(i) if replies[i].is_none() => {
                    replies[i] = Some(reply);
                    order[i] = Some(n);
                    n += 1;
                }
                _ => other += 1,
            }
        }
        let mut out = Vec::new();
        for (((r, seq), reply), order) in requests.iter().zip(seqs).zip(replies).zip(order) {
            let reply = reply.unwrap_or(Reply::Silence);
            let line = exchange_line(r, &reply, 0);
            out.push(Exchange {
                seq,
                reply,
                line,
                order,
            });
        }
        if other > 0 {
            if let Some(last) = out.last_mut() {
                last.line
                    .push_str(&format!(" ({other} other frame(s) came meanwhile)"));
            }
        }
        Ok(out)
    }

    /// Sends each of `requests`; whether every one was answered with
    /// `Error(code)` under its number, and the exchanges.
    async fn refused(
        &mut self,
        requests: &[Request<'_>],
        code: crate::protocol::ErrorCode,
    ) -> std::io::Result<(bool, String)> {
        let mut all = true;
        let mut lines = Vec::new();
        for r in requests {
            let ex = self.ask(r).await?;
            all &= ex.reply.is_error(ex.seq, code);
            lines.push(ex.line);
        }
        Ok((all, lines.join("; ")))
    }

    fn record(&mut self, def: &Def, passed: bool, evidence: String) {
        self.push(
            def,
            if passed { Outcome::Pass } else { Outcome::Fail },
            evidence,
        );
    }

    fn skip(&mut self, def: &Def, reason: impl Into<String>) {
        self.push(def, Outcome::Skip, reason.into());
    }

    fn push(&mut self, def: &Def, result: Outcome, evidence: String) {
        self.checks.push(Check {
            name: def.name,
            promise: def.promise,
            section: def.section,
            result,
            evidence,
        });
    }

    /// Whether the checks that drive current may run; if not, `defs` are
    /// skipped saying why.
    fn power(&mut self, defs: &[&Def]) -> bool {
        if !self.opts.allow_power {
            for d in defs {
                self.skip(d, "drives current through the wire: needs --allow-power");
            }
        }
        self.opts.allow_power
    }

    /// Whether the device has capability bit `bit`; if not, `defs` are
    /// skipped, naming it.
    fn capable(&mut self, bit: u32, defs: &[&Def]) -> bool {
        let has = self.info.capabilities & bit != 0;
        if !has {
            let name = crate::protocol::capability::names(bit)
                .next()
                .unwrap_or("?");
            for d in defs {
                self.skip(d, format!("the device lacks the {name} capability"));
            }
        }
        has
    }

    /// A small voltage within the device's limit, for checks that must
    /// command one: a tenth of `max_voltage_v`, at most 0.5 V.
    fn small_v(&self) -> f32 {
        (self.info.limits.max_voltage_v * 0.1).min(0.5)
    }

    /// `device_s` of device time as wall-clock time.
    fn wall(&self, device_s: f64) -> Duration {
        Duration::from_secs_f64(device_s / f64::from(self.info.time_scale).max(1e-6))
    }

    /// Ends the run early if the user asked (Ctrl-C).
    fn go_on(&self) -> std::io::Result<()> {
        if (self.stop)() {
            Err(std::io::Error::new(
                std::io::ErrorKind::Interrupted,
                "interrupted",
            ))
        } else {
            Ok(())
        }
    }

    /// Waits `wall` of real time, feeding the watchdog every `every`.
    async fn rest(&mut self, wall: Duration, every: Duration) -> std::io::Result<()> {
        let end = std::time::Instant::now() + wall;
        while std::time::Instant::now() < end {
            self.go_on()?;
            self.ask(&Request::Heartbeat).await?;
            let left = end.saturating_duration_since(std::time::Instant::now());
            tokio::time::sleep(left.min(every)).await;
        }
        Ok(())
    }

    /// Waits up to `wait` for the reply under `seq` (a hold's, a move's or
    /// a run's, which come when it ends), skipping streamed samples and
    /// feeding the watchdog meanwhile with `Heartbeat`s (whose `Ack`s are
    /// skipped too).
    async fn await_reply(&mut self, seq: u16, wait: Duration) -> std::io::Result<Reply> {
        let deadline = std::time::Instant::now() + wait;
        let every = Duration::from_millis(u64::from(self.info.limits.watchdog_ms / 4).max(1));
        let mut beats = Vec::new();
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return Ok(Reply::Silence);
            }
            let reply = self.link.next(left.min(every)).await?;
            match &reply {
                Reply::Silence => {
                    self.go_on()?;
                    let beat = self.next_seq();
                    self.link.send(beat, &Request::Heartbeat).await?;
                    beats.push(beat);
                }
                Reply::Frame(f) if matches!(f.body, crate::protocol::Response::Stream(_)) => {}
                Reply::Frame(f)
                    if f.seq != seq
                        && beats.contains(&f.seq)
                        && f.body == crate::protocol::Response::Ack => {}
                _ => return Ok(reply),
            }
        }
    }

    /// Sets `limits`, whether the device took them, and the exchange.
    async fn set_limits(&mut self, limits: Limits) -> std::io::Result<(bool, String)> {
        let ex = self.ask(&Request::SetLimits(limits)).await?;
        Ok((ex.reply.is_ack(ex.seq), ex.line))
    }
}

fn exchange_line(request: &Request<'_>, reply: &Reply, late: usize) -> String {
    if late > 0 {
        format!("sent {request:?} → got {reply} (after {late} reply(s) under other numbers)")
    } else {
        format!("sent {request:?} → got {reply}")
    }
}

/// Runs every check on `link`, in the order of [`ALL`]; `stop` is asked
/// between steps (Ctrl-C). An I/O error of the port or `stop` ends the
/// run; the checks so far are kept, and the device is put back at 0 V
/// in every case (as far as the port still works).
pub async fn run(link: &mut RawLink, opts: Options, stop: &dyn Fn() -> bool) -> Report {
    let (info, mut checks, mut error) = match framing::handshake(link).await {
        Ok((info, checks)) => (info, checks, None),
        Err(e) => (None, Vec::new(), Some(e)),
    };
    let Some(info) = info else {
        let reason = if error.is_some() {
            "the port failed"
        } else {
            "no handshake: the device did not answer Hello"
        };
        for d in ALL.iter().skip(checks.len()) {
            checks.push(Check {
                name: d.name,
                promise: d.promise,
                section: d.section,
                result: Outcome::Skip,
                evidence: reason.into(),
            });
        }
        return Report {
            checks,
            info: None,
            error,
        };
    };
    let mut suite = Suite {
        link,
        seq: 100,
        info,
        opts,
        checks,
        stop,
        own_fault: false,
    };
    if let Err(e) = suite_body(&mut suite).await {
        error = Some(e);
    }
    let _ = leave_safe(&mut suite).await;
    Report {
        checks: suite.checks,
        info: Some(info),
        error,
    }
}

async fn suite_body(s: &mut Suite<'_>) -> std::io::Result<()> {
    framing::run(s).await?;
    s.go_on()?;
    requests::run(s).await?;
    s.go_on()?;
    limits::run(s).await?;
    s.go_on()?;
    streams::run(s).await?;
    s.go_on()?;
    holds::run(s).await?;
    s.go_on()?;
    tables::run(s).await?;
    s.go_on()?;
    safety::watchdog(s).await?;
    s.go_on()?;
    safety::over_temperature(s).await?;
    s.go_on()?;
    standalone::run(s).await
}

/// 0 V, no stream, no transfer, the limits as they were at the start, and
/// no fault the suite latched itself.
async fn leave_safe(s: &mut Suite<'_>) -> std::io::Result<()> {
    if s.own_fault {
        s.ask(&Request::ClearFault).await?;
    }
    for r in [
        Request::Stop,
        Request::StopStream,
        Request::SetVoltage { voltage_v: 0.0 },
        Request::SetLimits(s.info.limits),
        Request::Hello,
    ] {
        s.ask(&r).await?;
    }
    Ok(())
}
