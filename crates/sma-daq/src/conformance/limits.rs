//! Limits and ceilings (protocol.md, "Limits, ceilings and defaults").

use super::Suite;
use super::defs::*;
use crate::protocol::{ErrorCode, Limits, Request, Response};

/// The limits in force as `Hello` reports them, and the exchange.
async fn limits_now(s: &mut Suite<'_>) -> std::io::Result<(Option<Limits>, String)> {
    let ex = s.ask(&Request::Hello).await?;
    let limits = match ex.reply.under(ex.seq) {
        Some(Response::Hello(i)) => Some(i.limits),
        _ => None,
    };
    Ok((limits, ex.line))
}

/// Each of `cases` (what is wrong, the limits) refused with `BadValue`,
/// the limits unchanged after each.
async fn each_refused(
    s: &mut Suite<'_>,
    def: &Def,
    cases: &[(&str, Limits)],
) -> std::io::Result<()> {
    let mut ok = true;
    let mut ev = Vec::new();
    for (what, limits) in cases {
        let ex = s.ask(&Request::SetLimits(*limits)).await?;
        let (now, _) = limits_now(s).await?;
        let kept = now == Some(s.info.limits);
        ok &= ex.reply.is_error(ex.seq, ErrorCode::BadValue) && kept;
        ev.push(format!(
            "{what}: {}; limits after: {}",
            ex.line,
            match now {
                Some(_) if kept => "unchanged".to_string(),
                Some(l) => format!("changed to {l:?}"),
                None => "unread".to_string(),
            }
        ));
    }
    s.record(def, ok, ev.join("; "));
    Ok(())
}

/// The limits checks; the limits are as they were after them.
pub(super) async fn run(s: &mut Suite<'_>) -> std::io::Result<()> {
    let (l, c) = (s.info.limits, s.info.ceilings);
    each_refused(
        s,
        &LIMITS_ABOVE_CEILINGS,
        &[
            (
                &format!("max_voltage_v above its ceiling of {} V", c.max_voltage_v),
                Limits {
                    max_voltage_v: c.max_voltage_v + 0.5,
                    ..l
                },
            ),
            (
                &format!(
                    "max_temperature_c above its ceiling of {} °C",
                    c.max_temperature_c
                ),
                Limits {
                    max_temperature_c: c.max_temperature_c + 10.0,
                    ..l
                },
            ),
            (
                &format!("watchdog_ms above its ceiling of {} ms", c.watchdog_ms),
                Limits {
                    watchdog_ms: c.watchdog_ms.saturating_add(1),
                    ..l
                },
            ),
        ],
    )
    .await?;
    each_refused(
        s,
        &LIMITS_OUT_OF_RANGE,
        &[
            (
                "max_voltage_v not finite",
                Limits {
                    max_voltage_v: f32::NAN,
                    ..l
                },
            ),
            (
                "max_voltage_v negative",
                Limits {
                    max_voltage_v: -1.0,
                    ..l
                },
            ),
            (
                "max_temperature_c not finite",
                Limits {
                    max_temperature_c: f32::INFINITY,
                    ..l
                },
            ),
            (
                "watchdog_ms 0",
                Limits {
                    watchdog_ms: 0,
                    ..l
                },
            ),
        ],
    )
    .await?;
    let (took, set) = s.set_limits(c).await?;
    let (now, hello) = limits_now(s).await?;
    let (back, restore) = s.set_limits(l).await?;
    s.record(
        &LIMITS_AT_CEILINGS,
        took && now == Some(c) && back,
        format!("{set}; {hello}; restored: {restore}"),
    );
    Ok(())
}
