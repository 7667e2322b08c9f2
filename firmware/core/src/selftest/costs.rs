//! What the self-test measures beside the runs, each in SysTick ticks: the
//! clock's calibration, the table lookup, a protocol request, a move of
//! the twin, one estimate of the strain from the wire's resistance.

use core::fmt::Write;

use sma_daq::protocol::{Frame, MAX_WIRE_FRAME, Request, encode};
use sma_daq::store::MappedFlash;
use sma_model::Rng;

use super::policy;
use crate::clock::Clock;
use crate::sim::SimDevice;

/// Instructions per SysTick tick: `delay(n)` is n two-instruction loop turns.
pub(super) fn calibrate<C: Clock, F: MappedFlash>(
    device: &mut SimDevice<C, F>,
    out: &mut dyn Write,
) -> f64 {
    let t0 = device.board.clock().ticks();
    cortex_m::asm::delay(500_000);
    let calib_ticks = (device.board.clock().ticks() - t0).max(1);
    let insns_per_tick = 1_000_000.0 / calib_ticks as f64;
    say!(
        out,
        "selftest: calibration: 1000000 instructions in {} SysTick ticks ({:.2} instructions per tick)",
        calib_ticks,
        insns_per_tick
    );
    insns_per_tick
}

/// Ticks a move of the twin takes (observe and voltage), over `n` moves;
/// `None` for a table without a model.
pub(super) fn twin_cost<C: Clock, F: MappedFlash>(
    device: &mut SimDevice<C, F>,
    rng: &mut Rng,
    n: u32,
) -> Result<Option<f64>, &'static str> {
    let t0 = device.board.clock().ticks();
    let sum = match device.tables.image() {
        Some(image) => policy::twin_moves(&image, rng, n),
        None => return Err("the active table did not verify"),
    };
    let ticks = (device.board.clock().ticks() - t0) as f64 / f64::from(n);
    match sum {
        Some(s) if !s.is_finite() => Err("the twin gave a non-finite voltage"),
        Some(_) => Ok(Some(ticks)),
        None => Ok(None),
    }
}

/// Ticks a table lookup takes, over `n` lookups of random inputs.
pub(super) fn lookup_cost<C: Clock, F: MappedFlash>(
    device: &mut SimDevice<C, F>,
    rng: &mut Rng,
    n: u32,
) -> Result<f64, &'static str> {
    let inputs = policy::Inputs::random(rng);
    let t0 = device.board.clock().ticks();
    let sum = match device.tables.image() {
        Some(image) => policy::lookups(&image, &inputs, n),
        None => return Err("the active table did not verify"),
    };
    let lookup_ticks = (device.board.clock().ticks() - t0) as f64 / f64::from(n);
    if !sum.is_finite() {
        return Err("the lookup gave a non-finite voltage");
    }
    Ok(lookup_ticks)
}

/// Ticks a protocol request takes end to end (bytes in, decode, handle,
/// encode the reply), over `n` ReadSamples.
pub(super) fn request_cost<C: Clock, F: MappedFlash>(
    device: &mut SimDevice<C, F>,
    n: u32,
) -> Result<f64, &'static str> {
    let mut wire = [0u8; MAX_WIRE_FRAME];
    let mut encoded = [0u8; MAX_WIRE_FRAME];
    let Ok(len) = encode(
        &Frame {
            seq: 9,
            body: Request::ReadSample,
        },
        &mut wire,
    ) else {
        return Err("a ReadSample did not encode");
    };
    let mut replies = 0u32;
    let t0 = device.board.clock().ticks();
    for _ in 0..n {
        for &b in &wire[..len] {
            device.feed(b, &mut |reply| {
                if encode(&reply, &mut encoded).is_ok() && reply.seq == 9 {
                    replies += 1;
                }
            });
        }
    }
    let request_ticks = (device.board.clock().ticks() - t0) as f64 / f64::from(n);
    if replies != n {
        return Err("a ReadSample went unanswered");
    }
    Ok(request_ticks)
}

/// Ticks one estimate of the strain from the wire's resistance takes
/// (`StrainEstimator::estimate` of the table's sensing map), over `n`
/// readings spread over the wire's resistance and temperature; `None` for
/// a table without a map.
pub(super) fn estimate_cost<C: Clock, F: MappedFlash>(
    device: &mut SimDevice<C, F>,
    rng: &mut Rng,
    n: u32,
) -> Result<Option<f64>, &'static str> {
    let Some(image) = device.tables.image() else {
        return Err("the active table did not verify");
    };
    let Some(block) = image.sensing() else {
        return Ok(None);
    };
    let Ok(block) = block else {
        return Err("the table's sensing block did not verify");
    };
    let readings = policy::Readings::random(rng, block.estimator.reference_ohm);
    let t0 = device.board.clock().ticks();
    let sum = policy::estimates(&block.estimator, &readings, n);
    let ticks = (device.board.clock().ticks() - t0) as f64 / f64::from(n);
    if !sum.is_finite() {
        return Err("the estimate gave a non-finite strain");
    }
    Ok(Some(ticks))
}
