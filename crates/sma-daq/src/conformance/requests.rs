//! Each request's reply and error codes (protocol.md, "Messages", "Which
//! error, when"), and holds ("Timing").

use std::time::Instant;

use super::Suite;
use super::defs::*;
use crate::protocol::{Calibration, ErrorCode, Limits, Request, capability, status};

/// The plain requests and their refusals.
pub(super) async fn run(s: &mut Suite<'_>) -> std::io::Result<()> {
    let a = s.ask(&Request::ReadSample).await?;
    let b = s.ask(&Request::ReadSample).await?;
    let (sa, sb) = (a.reply.sample(a.seq), b.reply.sample(b.seq));
    s.record(
        &READ_SAMPLE,
        matches!((sa, sb), (Some(x), Some(y)) if y.time_us >= x.time_us),
        format!("{}; {}", a.line, b.line),
    );
    let ex = s.ask(&Request::Heartbeat).await?;
    s.record(&HEARTBEAT, ex.reply.is_ack(ex.seq), ex.line);
    let ex = s.ask(&Request::SetVoltage { voltage_v: 0.0 }).await?;
    let ok = ex
        .reply
        .sample(ex.seq)
        .is_some_and(|x| x.commanded_v == 0.0 && x.status & status::CLAMPED == 0);
    s.record(&SET_VOLTAGE_ZERO, ok, ex.line);
    let (ok, ev) = s
        .refused(
            &[
                Request::SetVoltage {
                    voltage_v: f32::NAN,
                },
                Request::SetVoltage {
                    voltage_v: f32::INFINITY,
                },
            ],
            ErrorCode::BadValue,
        )
        .await?;
    s.record(&SET_VOLTAGE_NOT_FINITE, ok, ev);
    clamped(s).await?;
    let good = Calibration::default();
    let (ok, ev) = s
        .refused(
            &[
                Request::SetCalibration(Calibration {
                    thermocouple_c_per_count: 0.0,
                    ..good
                }),
                Request::SetCalibration(Calibration {
                    thermocouple_offset_c: f32::NAN,
                    ..good
                }),
                Request::SetCalibration(Calibration {
                    position_mm_per_count: -1.0,
                    ..good
                }),
                Request::SetCalibration(Calibration {
                    length_mm: 0.0,
                    ..good
                }),
            ],
            ErrorCode::BadValue,
        )
        .await?;
    s.record(&CALIBRATION_INVALID, ok, ev);
    if s.capable(capability::MOVES, &[&MOVE_BAD_VALUE]) {
        let mv = |drive_v, drive_s, hold_v, hold_s| Request::Move {
            drive_v,
            drive_s,
            hold_v,
            hold_s,
        };
        let (ok, ev) = s
            .refused(
                &[
                    mv(0.0, -1.0, 0.0, 1.0),
                    mv(0.0, 1.0, 0.0, 1.0e6),
                    mv(0.0, f32::NAN, 0.0, 1.0),
                    mv(0.0, 1.0, f32::NAN, 1.0),
                    mv(f32::NAN, 1.0, 0.0, 1.0),
                ],
                ErrorCode::BadValue,
            )
            .await?;
        s.record(&MOVE_BAD_VALUE, ok, ev);
    }
    let ex = s.ask(&Request::ClearFault).await?;
    let after = s.ask(&Request::ReadSample).await?;
    let ok = ex.reply.is_ack(ex.seq)
        && after
            .reply
            .sample(after.seq)
            .is_some_and(|x| x.status & status::FAULTS == 0);
    s.record(&CLEAR_FAULT, ok, format!("{}; {}", ex.line, after.line));
    Ok(())
}

/// `set-voltage-clamped`, under a limit of [`Suite::small_v`] so that the
/// clamp is tried without the full supply.
async fn clamped(s: &mut Suite<'_>) -> std::io::Result<()> {
    if !s.power(&[&SET_VOLTAGE_CLAMPED]) {
        return Ok(());
    }
    let v = s.small_v();
    let low = Limits {
        max_voltage_v: v,
        ..s.info.limits
    };
    let (took, mut ev) = s.set_limits(low).await?;
    let mut ok = took;
    let mut expect = |ex: &super::Exchange, commanded: f32, clamped: bool| {
        ok &= ex.reply.sample(ex.seq).is_some_and(|x| {
            x.commanded_v == commanded && (x.status & status::CLAMPED != 0) == clamped
        });
        ev.push_str(&format!("; {}", ex.line));
    };
    let above = s.ask(&Request::SetVoltage { voltage_v: v + 1.0 }).await?;
    expect(&above, v, true);
    let below = s.ask(&Request::SetVoltage { voltage_v: -1.0 }).await?;
    expect(&below, 0.0, true);
    let zero = s.ask(&Request::SetVoltage { voltage_v: 0.0 }).await?;
    expect(&zero, 0.0, false);
    let (restored, line) = s.set_limits(s.info.limits).await?;
    ok &= restored;
    ev.push_str(&format!("; {line}"));
    s.record(&SET_VOLTAGE_CLAMPED, ok, ev);
    Ok(())
}

/// The hold checks, all at 0 V.
pub(super) async fn holds(s: &mut Suite<'_>) -> std::io::Result<()> {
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
    hold_end(s).await
}

/// A long hold at 0 V: what is refused and what is fine during it, then
/// `Stop`.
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
    let (took, mut ev) = s.set_limits(tight).await?;
    let duration_s = (3600.0 * s.info.time_scale).min(999_000.0);
    let hold = Request::Hold {
        voltage_v: 0.0,
        duration_s,
    };
    let seq = s.next_seq();
    s.link.send(seq, &hold).await?;
    ev.push_str(&format!("; sent {hold:?} as seq {seq}"));
    let mut ok = took;
    let during = s.ask(&Request::ReadSample).await?;
    ok &= during
        .reply
        .sample(during.seq)
        .is_some_and(|x| x.status & status::HOLDING != 0);
    ev.push_str(&format!("; {}", during.line));
    let mut busy = vec![
        Request::SetVoltage { voltage_v: 0.0 },
        Request::Hold {
            voltage_v: 0.0,
            duration_s: 1.0,
        },
        Request::SetLimits(limits),
    ];
    if s.info.capabilities & capability::POLICY_TABLE != 0 {
        busy.push(Request::TableBegin {
            length: 1024,
            crc32: 0,
        });
    }
    let (refused, line) = s.refused(&busy, ErrorCode::Busy).await?;
    ok &= refused;
    ev.push_str(&format!("; {line}"));
    for r in [Request::Heartbeat, Request::SetLimits(tighter)] {
        let ex = s.ask(&r).await?;
        ok &= ex.reply.is_ack(ex.seq);
        ev.push_str(&format!("; {}", ex.line));
    }
    s.record(&HOLD_BUSY, ok, ev);
    let stop = s.ask(&Request::Stop).await?;
    let after = s.ask(&Request::ReadSample).await?;
    let ok = stop.reply.is_ack(stop.seq)
        && after
            .reply
            .sample(after.seq)
            .is_some_and(|x| x.status & status::HOLDING == 0 && x.commanded_v == 0.0);
    let (restored, line) = s.set_limits(limits).await?;
    s.record(
        &STOP_ENDS_HOLD,
        ok && restored,
        format!("{}; {}; {line}", stop.line, after.line),
    );
    Ok(())
}

/// A short hold at 0 V answered with the sample at its end.
async fn hold_end(s: &mut Suite<'_>) -> std::io::Result<()> {
    let before = s.ask(&Request::ReadSample).await?;
    let Some(t0) = before.reply.sample(before.seq) else {
        s.skip(
            &HOLD_END,
            format!("no sample to time it from: {}", before.line),
        );
        return Ok(());
    };
    let duration_s = 0.2 * s.info.time_scale;
    let hold = Request::Hold {
        voltage_v: 0.0,
        duration_s,
    };
    let seq = s.next_seq();
    let sent = Instant::now();
    s.link.send(seq, &hold).await?;
    let wait = s.wall(f64::from(duration_s)) + s.link.timeout();
    let reply = s.await_reply(seq, wait).await?;
    let end = reply.sample(seq);
    let elapsed_us = sent.elapsed().as_secs_f64() * f64::from(s.info.time_scale) * 1e6;
    let d_us = (f64::from(duration_s) * 1e6).round() as u64;
    let ok = end.is_some_and(|x| {
        x.time_us >= t0.time_us + d_us
            && (x.time_us as f64) <= t0.time_us as f64 + d_us as f64 + elapsed_us + 1e3
            && x.status & status::HOLDING == 0
    });
    s.record(
        &HOLD_END,
        ok,
        format!(
            "{}; sent {hold:?} as seq {seq} → got {reply} (expected time_us from {} to {:.0}: the sample before plus the duration, at most plus the {:.0} µs of device time the exchange took)",
            before.line,
            t0.time_us + d_us,
            t0.time_us as f64 + d_us as f64 + elapsed_us,
            elapsed_us
        ),
    );
    Ok(())
}
