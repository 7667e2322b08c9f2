//! Holds (protocol.md, "Timing: holds, streams and `time_scale`"), all at
//! 0 V.

use super::defs::*;
use super::{Reply, Suite};
use crate::protocol::{
    ErrorCode, Limits, MAX_STREAM_HZ, MIN_STREAM_HZ, Request, capability, status,
};

/// Holds tried before a device whose clock jumps while the host is quiet
/// (the QEMU firmware's) is taken to end every hold before the requests
/// sent with it are handled.
const ROUNDS: usize = 40;

/// What a request during a hold must be answered with.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Expect {
    /// `Error(Busy)`.
    Busy,
    /// `Ack`.
    Ack,
    /// A `Sample` with `HOLDING` set.
    Holding,
}

impl Expect {
    fn met(self, reply: &Reply, seq: u16) -> bool {
        match self {
            Expect::Busy => reply.is_error(seq, ErrorCode::Busy),
            Expect::Ack => reply.is_ack(seq),
            Expect::Holding => reply
                .sample(seq)
                .is_some_and(|x| x.status & status::HOLDING != 0),
        }
    }
}

/// The hold checks.
pub(super) async fn run(s: &mut Suite<'_>) -> std::io::Result<()> {
    let (ok, ev) = s
        .refused(
            &[
                Request::Hold {
                    voltage_v: 0.0,
                    duration_s: -1.0,
                },
                Request::Hold {
                    voltage_v: 0.0,
                    duration_s: 1.0e6,
                },
                Request::Hold {
                    voltage_v: 0.0,
                    duration_s: f32::NAN,
                },
                Request::Hold {
                    voltage_v: f32::NAN,
                    duration_s: 1.0,
                },
            ],
            ErrorCode::BadValue,
        )
        .await?;
    s.record(&HOLD_BAD_VALUE, ok, ev);
    hold_busy(s).await?;
    stop_ends_hold(s).await?;
    hold_end(s).await
}

/// Sends a long hold at 0 V and `items` in one write, and judges each item
/// whose reply came before the hold's (a device answers in device-time
/// order, so those were handled while it ran); the others go again with a
/// new hold, up to [`ROUNDS`] times. A hold still running is ended with
/// `Stop`. Whether every item was judged and met, and the evidence.
async fn during_hold(
    s: &mut Suite<'_>,
    items: &[(Request<'_>, Expect)],
) -> std::io::Result<(bool, String)> {
    let duration_s = (3600.0 * s.info.time_scale).min(999_000.0);
    let hold = Request::Hold {
        voltage_v: 0.0,
        duration_s,
    };
    // A slow stream meanwhile: a device whose clock jumps to its next
    // event jumps to the next sample, not to the hold's end, so the hold
    // lasts while it sends some 100,000 samples.
    let ts = f64::from(s.info.time_scale).max(1e-6);
    let top = (f64::from(s.info.max_stream_wall_hz) / ts).min(f64::from(MAX_STREAM_HZ));
    let rate_hz = (1e5 / f64::from(duration_s)).clamp(f64::from(MIN_STREAM_HZ), top) as f32;
    let stream = s.ask(&Request::StartStream { rate_hz }).await?;
    let mut ok = stream.reply.is_ack(stream.seq);
    let mut ev = vec![stream.line];
    let mut left: Vec<usize> = (0..items.len()).collect();
    let mut round = 0;
    while !left.is_empty() && round < ROUNDS {
        round += 1;
        let mut batch = vec![hold.clone()];
        batch.extend(left.iter().map(|&i| items[i].0.clone()));
        let exchanges = s.ask_all(&batch, &[0]).await?;
        let ended = exchanges[0].order;
        let mut still = Vec::new();
        for (&i, ex) in left.iter().zip(&exchanges[1..]) {
            let during = match (ended, ex.order) {
                (Some(h), Some(o)) => o < h,
                _ => true,
            };
            if during {
                ok &= items[i].1.met(&ex.reply, ex.seq);
                ev.push(ex.line.clone());
            } else {
                still.push(i);
            }
        }
        match ended {
            None => {
                s.ask(&Request::Stop).await?;
            }
            Some(_) => ev.push(format!(
                "(hold {round} ended before {} of its requests were handled: {})",
                still.len(),
                exchanges[0].reply
            )),
        }
        left = still;
    }
    s.ask(&Request::StopStream).await?;
    if !left.is_empty() {
        ok = false;
        ev.push(format!(
            "each of {ROUNDS} holds ended before {} request(s) sent with it were handled",
            left.len()
        ));
    }
    Ok((
        ok,
        format!(
            "a stream, and during a Hold at 0 V for {duration_s} s, sent in one write with it: {}",
            ev.join("; ")
        ),
    ))
}

/// What is refused and what is fine during a hold.
async fn hold_busy(s: &mut Suite<'_>) -> std::io::Result<()> {
    let limits = s.info.limits;
    // Limits a little tighter than those in force, so that the hold can
    // be asked to loosen them (back) and to tighten them further.
    let tight = Limits {
        max_temperature_c: limits.max_temperature_c - 1.0,
        ..limits
    };
    let tighter = Limits {
        max_temperature_c: limits.max_temperature_c - 2.0,
        ..limits
    };
    let (took, set) = s.set_limits(tight).await?;
    let mut items = vec![
        (Request::ReadSample, Expect::Holding),
        (Request::SetVoltage { voltage_v: 0.0 }, Expect::Busy),
        (
            Request::Hold {
                voltage_v: 0.0,
                duration_s: 1.0,
            },
            Expect::Busy,
        ),
        (Request::SetLimits(limits), Expect::Busy),
        (Request::Heartbeat, Expect::Ack),
        (Request::SetLimits(tighter), Expect::Ack),
    ];
    if s.info.capabilities & capability::POLICY_TABLE != 0 {
        items.push((
            Request::TableBegin {
                length: 1024,
                crc32: 0,
            },
            Expect::Busy,
        ));
    }
    let (ok, ev) = during_hold(s, &items).await?;
    let (back, restore) = s.set_limits(limits).await?;
    s.record(
        &HOLD_BUSY,
        took && ok && back,
        format!("{set}; {ev}; {restore}"),
    );
    Ok(())
}

/// `Stop` during a hold: `Ack`, then no `HOLDING` and 0 V.
async fn stop_ends_hold(s: &mut Suite<'_>) -> std::io::Result<()> {
    let (stopped, mut ev) = during_hold(s, &[(Request::Stop, Expect::Ack)]).await?;
    let after = s.ask(&Request::ReadSample).await?;
    let ok = stopped
        && after
            .reply
            .sample(after.seq)
            .is_some_and(|x| x.status & status::HOLDING == 0 && x.commanded_v == 0.0);
    ev.push_str(&format!("; {}", after.line));
    s.record(&STOP_ENDS_HOLD, ok, ev);
    Ok(())
}

/// A short hold at 0 V answered with the sample at its end: its start is
/// between the samples asked for just before and just after it, in the
/// same write.
async fn hold_end(s: &mut Suite<'_>) -> std::io::Result<()> {
    let duration_s = 0.2 * s.info.time_scale;
    let batch = [
        Request::ReadSample,
        Request::Hold {
            voltage_v: 0.0,
            duration_s,
        },
        Request::ReadSample,
    ];
    let ex = s.ask_all(&batch, &[1]).await?;
    let (before, after) = (ex[0].reply.sample(ex[0].seq), ex[2].reply.sample(ex[2].seq));
    let (Some(a), Some(b)) = (before, after) else {
        s.record(
            &HOLD_END,
            false,
            format!("no samples around the hold: {}; {}", ex[0].line, ex[2].line),
        );
        return Ok(());
    };
    let seq = ex[1].seq;
    let wait = s.wall(f64::from(duration_s)) + s.link.timeout();
    let reply = if ex[1].reply == super::Reply::Silence {
        s.await_reply(seq, wait).await?
    } else {
        ex[1].reply.clone()
    };
    let d_us = (f64::from(duration_s) * 1e6).round() as u64;
    // The sample after it was taken during the hold, or (on a device whose
    // clock jumped to the hold's end) after it.
    let ok = reply.sample(seq).is_some_and(|x| {
        (a.time_us + d_us..=b.time_us + d_us).contains(&x.time_us)
            && x.status & status::HOLDING == 0
            && (b.status & status::HOLDING != 0 || b.time_us >= x.time_us)
    });
    s.record(
        &HOLD_END,
        ok,
        format!(
            "{}; sent {:?} as seq {seq}; {}; then the hold's reply: {reply} (expected time_us in {}..={}: the samples around its start plus the duration)",
            ex[0].line,
            batch[1],
            ex[2].line,
            a.time_us + d_us,
            b.time_us + d_us
        ),
    );
    Ok(())
}
