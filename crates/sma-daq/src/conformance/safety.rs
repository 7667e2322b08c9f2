//! The watchdog and the over-temperature latch (protocol.md, "Safety on
//! the device").

use std::time::Duration;

use super::Suite;
use super::defs::*;
use crate::protocol::{ErrorCode, Limits, MAX_STREAM_HZ, MIN_STREAM_HZ, Request, Sample, status};

/// A sample now, and the exchange.
async fn sample(s: &mut Suite<'_>) -> std::io::Result<(Option<Sample>, String)> {
    let ex = s.ask(&Request::ReadSample).await?;
    Ok((ex.reply.sample(ex.seq), ex.line))
}

/// The watchdog checks: fed, then starved while a stream (and with
/// `--allow-power` a small voltage) is on, then its latch. The limits,
/// the stream and the voltage are as before after them.
pub(super) async fn watchdog(s: &mut Suite<'_>) -> std::io::Result<()> {
    let w = s.info.ceilings.watchdog_ms.min(s.opts.watchdog_ms).max(1);
    let ts = f64::from(s.info.time_scale).max(1e-6);
    let top = (f64::from(s.info.max_stream_wall_hz) / ts).min(f64::from(MAX_STREAM_HZ));
    let rate_hz = (10.0 / ts).clamp(f64::from(MIN_STREAM_HZ), top) as f32;
    let (took, set) = s
        .set_limits(Limits {
            watchdog_ms: w,
            ..s.info.limits
        })
        .await?;
    let stream = s.ask(&Request::StartStream { rate_hz }).await?;
    let mut ev = format!("{set}; {}", stream.line);
    let v = if s.opts.allow_power { s.small_v() } else { 0.0 };
    if v > 0.0 {
        let ex = s.ask(&Request::SetVoltage { voltage_v: v }).await?;
        ev.push_str(&format!("; {}", ex.line));
    }
    let wall = Duration::from_millis(u64::from(w));
    s.rest(wall * 2, wall / 10).await?;
    let (fed, line) = sample(s).await?;
    let fed_ok = took
        && stream.reply.is_ack(stream.seq)
        && fed.is_some_and(|x| {
            x.status & status::WATCHDOG == 0
                && x.status & status::STREAMING != 0
                && x.commanded_v == v
        });
    s.record(
        &WATCHDOG_FED,
        fed_ok,
        format!(
            "{ev}; a Heartbeat every {} ms for {} ms; {line}",
            w / 5,
            3 * w
        ),
    );
    // Silence: twice the watchdog and a margin.
    s.own_fault = true;
    tokio::time::sleep(wall * 2 + Duration::from_millis(100)).await;
    let (after, line) = sample(s).await?;
    let tripped = after.is_some_and(|x| x.status & status::WATCHDOG != 0);
    let trip_ok = fed_ok
        && after
            .is_some_and(|x| tripped && x.status & status::STREAMING == 0 && x.commanded_v == 0.0);
    s.record(
        &WATCHDOG_TRIP,
        trip_ok,
        format!(
            "watchdog_ms {w}, a stream at {rate_hz} Hz{}; nothing sent for {} ms; {line}",
            if v > 0.0 {
                format!(" and {v} V")
            } else {
                String::new()
            },
            2 * w + 100
        ),
    );
    if tripped {
        latch(s, &WATCHDOG_LATCH, status::WATCHDOG).await?;
    } else {
        s.skip(
            &WATCHDOG_LATCH,
            "the watchdog did not trip: no latch to check",
        );
    }
    for r in [
        Request::StopStream,
        Request::SetVoltage { voltage_v: 0.0 },
        Request::SetLimits(s.info.limits),
    ] {
        s.ask(&r).await?;
    }
    Ok(())
}

/// After a trip that latched `flag`: voltages above 0 V (with
/// `--allow-power`) are `Faulted`, a 0 V hold is taken, `ClearFault`
/// clears the flag (and a small voltage is then taken).
async fn latch(s: &mut Suite<'_>, def: &Def, flag: u16) -> std::io::Result<()> {
    let mut ok = true;
    let mut ev = Vec::new();
    let (before, line) = sample(s).await?;
    ok &= before.is_some_and(|x| x.status & flag != 0);
    ev.push(line);
    let v = s.small_v();
    if s.opts.allow_power {
        let ex = s.ask(&Request::SetVoltage { voltage_v: v }).await?;
        ok &= ex.reply.is_error(ex.seq, ErrorCode::Faulted);
        ev.push(ex.line);
    }
    let hold = Request::Hold {
        voltage_v: 0.0,
        duration_s: 0.0,
    };
    let seq = s.next_seq();
    s.link.send(seq, &hold).await?;
    let wait = s.link.timeout();
    let reply = s.await_reply(seq, wait).await?;
    ok &= reply.sample(seq).is_some_and(|x| x.status & flag != 0);
    ev.push(format!("sent {hold:?} → got {reply}"));
    let clear = s.ask(&Request::ClearFault).await?;
    ok &= clear.reply.is_ack(clear.seq);
    s.own_fault = false;
    ev.push(clear.line);
    let (cleared, line) = sample(s).await?;
    ok &= cleared.is_some_and(|x| x.status & status::FAULTS == 0);
    ev.push(line);
    if s.opts.allow_power {
        let ex = s.ask(&Request::SetVoltage { voltage_v: v }).await?;
        ok &= ex.reply.sample(ex.seq).is_some_and(|x| x.commanded_v == v);
        ev.push(ex.line);
        s.ask(&Request::SetVoltage { voltage_v: 0.0 }).await?;
    }
    s.record(def, ok, ev.join("; "));
    Ok(())
}

/// The over-temperature checks (with `--allow-power`): the limit set
/// below the wire's temperature at rest, so that a conforming device trips
/// at the first voltage without driving any current, then put back.
pub(super) async fn over_temperature(s: &mut Suite<'_>) -> std::io::Result<()> {
    if !s.power(&[&OVER_TEMPERATURE_TRIP, &OVER_TEMPERATURE_LATCH]) {
        return Ok(());
    }
    let (now, line) = sample(s).await?;
    let Some(t) = now.map(|x| x.temperature_c).filter(|t| t.is_finite()) else {
        for d in [&OVER_TEMPERATURE_TRIP, &OVER_TEMPERATURE_LATCH] {
            s.skip(d, format!("no temperature to set the limit under: {line}"));
        }
        return Ok(());
    };
    let limit = (t - 20.0).min(s.info.limits.max_temperature_c);
    let (took, set) = s
        .set_limits(Limits {
            max_temperature_c: limit,
            ..s.info.limits
        })
        .await?;
    let v = s.small_v();
    s.own_fault = true;
    let ex = s.ask(&Request::SetVoltage { voltage_v: v }).await?;
    let (after, after_line) = sample(s).await?;
    let tripped = after.is_some_and(|x| x.status & status::OVER_TEMPERATURE != 0);
    s.record(
        &OVER_TEMPERATURE_TRIP,
        took && ex.reply.is_error(ex.seq, ErrorCode::Faulted)
            && tripped
            && after.is_some_and(|x| x.commanded_v == 0.0),
        format!(
            "the wire at {t} °C: {line}; {set}; {}; {after_line}",
            ex.line
        ),
    );
    let (back, restore) = s.set_limits(s.info.limits).await?;
    if tripped && back {
        latch(s, &OVER_TEMPERATURE_LATCH, status::OVER_TEMPERATURE).await?;
    } else {
        s.skip(
            &OVER_TEMPERATURE_LATCH,
            format!("no trip, or the limits not put back ({restore}): no latch to check"),
        );
    }
    s.ask(&Request::ClearFault).await?;
    s.own_fault = false;
    Ok(())
}
