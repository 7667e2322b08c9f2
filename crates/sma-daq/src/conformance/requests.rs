//! Each request's reply and error codes (protocol.md, "Messages", "Which
//! error, when").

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
    // Before any voltage: a fault a last host left latched would refuse it.
    let ex = s.ask(&Request::ClearFault).await?;
    let after = s.ask(&Request::ReadSample).await?;
    let ok = ex.reply.is_ack(ex.seq)
        && after
            .reply
            .sample(after.seq)
            .is_some_and(|x| x.status & status::FAULTS == 0);
    s.record(&CLEAR_FAULT, ok, format!("{}; {}", ex.line, after.line));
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
