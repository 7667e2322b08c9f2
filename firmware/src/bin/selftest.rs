//! Self-test: runs the flashed policy on the on-chip wire with no serial
//! link, through the same device logic a host would drive, and reports
//! over semihosting. The exit code is the result: 0 if every goal was
//! reached within the table's tolerance.
//!
//! It also measures, with SysTick (run QEMU with `-icount shift=0` so that
//! time counts instructions; a calibration loop of known length converts):
//! the table lookup, a protocol request handled end to end, a control step
//! of a standalone run; and the memory: flash and static RAM from the
//! linker's symbols, the stack's high-water mark from the painted stack.

#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use panic_semihosting as _;
use sma_daq::protocol::{Frame, Limits, MAX_WIRE_FRAME, Request, Response, RunReport, encode};
use sma_firmware::FirmwareDevice;
use sma_firmware::clock::Clock;
use sma_model::Rng;
use sma_policy::lookup::PolicyInput;

unsafe extern "C" {
    static __sidata: u32;
    static __sdata: u32;
    static __edata: u32;
    static __ebss: u32;
    static _stack_start: u32;
    static _stack_end: u32;
}

fn addr(sym: &u32) -> usize {
    sym as *const u32 as usize
}

/// Deepest stack use since reset: the painted words no longer 0xCCCCCCCC.
fn stack_high_water() -> usize {
    // SAFETY: only the symbols' addresses are taken.
    let (bottom, top) = unsafe { (addr(&_stack_end), addr(&_stack_start)) };
    let mut p = bottom;
    while p < top {
        // SAFETY: [bottom, top) is RAM, the stack region painted at reset.
        let word = unsafe { core::ptr::read_volatile(p as *const u32) };
        if word != 0xCCCC_CCCC {
            break;
        }
        p += 4;
    }
    top - p
}

fn fail(message: &str) -> ! {
    hprintln!("selftest: FAIL: {}", message);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}

/// Runs the device until a run reports; the clock jumps from event to event.
fn run_to(device: &mut FirmwareDevice, seq: u16, goal: f64, tolerance: f64) -> RunReport {
    let req = Frame {
        seq,
        body: Request::RunToGoal {
            goal_strain: goal as f32,
            tolerance: tolerance as f32,
            max_actions: 30,
        },
    };
    if let Some(reply) = device.handle(&req) {
        hprintln!("selftest: RunToGoal refused: {:?}", reply.body);
        fail("the device refused a run");
    }
    let mut report = None;
    for _ in 0..10_000 {
        if let Some(t) = device.next_event_us() {
            device.board.skip_to(t);
        }
        device.poll(&mut |f| {
            if f.seq == seq {
                match f.body {
                    Response::Run(r) => report = Some(r),
                    other => {
                        hprintln!("selftest: run ended with {:?}", other);
                        fail("a run failed");
                    }
                }
            }
        });
        if let Some(r) = report {
            return r;
        }
    }
    fail("a run did not end")
}

#[entry]
fn main() -> ! {
    let cp = cortex_m::Peripherals::take().expect("first and only take");
    let mut clock = Clock::new(cp.SYST);

    // Calibration: delay(n) is n two-instruction loop turns.
    let t0 = clock.ticks();
    cortex_m::asm::delay(500_000);
    let calib_ticks = (clock.ticks() - t0).max(1);
    let insns_per_tick = 1_000_000.0 / calib_ticks as f64;
    hprintln!(
        "selftest: calibration: 1000000 instructions in {} SysTick ticks ({:.2} instructions per tick)",
        calib_ticks,
        insns_per_tick
    );

    // SAFETY: called once.
    let mut device = unsafe { sma_firmware::device(clock) };
    let Some(info) = device.tables.info() else {
        fail(
            "no valid policy table in slot A or B; load one with \
             -device loader,file=policy.bin,addr=0x00100000",
        )
    };
    hprintln!(
        "selftest: table in slot {} (generation {}): {} bytes, CRC-32 {:#010x}, {}x{}x{} nodes, {} actions, tolerance {:.3} %",
        ["A", "B"][usize::from(info.slot.min(1))],
        info.generation,
        info.length,
        info.crc32,
        info.counts[0],
        info.counts[1],
        info.counts[2],
        info.counts[3],
        f64::from(info.tolerance) * 100.0
    );
    // Standalone: no host feeds the watchdog, so it gets the longest the
    // board allows (each run starts with a request, which feeds it).
    let ceilings = device.ceilings().limits;
    if device
        .set_limits(Limits {
            watchdog_ms: ceilings.watchdog_ms,
            ..device.limits()
        })
        .is_err()
    {
        fail("the board's own watchdog ceiling was refused");
    }

    // The table lookup alone.
    let n = 2000u32;
    let mut rng = Rng::new(1);
    let mut inputs = [PolicyInput {
        strain: 0.0,
        second: 0.0,
        heating: false,
        major: false,
        goal: 0.0,
    }; 64];
    for input in inputs.iter_mut() {
        *input = PolicyInput {
            strain: rng.range(0.0, 0.033),
            second: rng.range(0.0, 2.8),
            heating: rng.below(2) == 1,
            major: rng.below(2) == 1,
            goal: rng.range(0.001, 0.032),
        };
    }
    let mut sum = 0.0;
    let t0 = device.board.clock().ticks();
    {
        let image = device.tables.image().expect("checked above");
        let policy = image.policy();
        for i in 0..n {
            sum += policy.lookup(&inputs[i as usize % inputs.len()]);
        }
    }
    let lookup_ticks = (device.board.clock().ticks() - t0) as f64 / f64::from(n);
    if !sum.is_finite() {
        fail("the lookup gave a non-finite voltage");
    }

    // A protocol request end to end: bytes in, decode, handle, encode the reply.
    let mut wire = [0u8; MAX_WIRE_FRAME];
    let mut out = [0u8; MAX_WIRE_FRAME];
    let len = encode(
        &Frame {
            seq: 9,
            body: Request::ReadSample,
        },
        &mut wire,
    )
    .expect("fits");
    let mut replies = 0u32;
    let t0 = device.board.clock().ticks();
    for _ in 0..n {
        for &b in &wire[..len] {
            if let Some(reply) = device.feed(b) {
                if encode(&reply, &mut out).is_ok() && reply.seq == 9 {
                    replies += 1;
                }
            }
        }
    }
    let request_ticks = (device.board.clock().ticks() - t0) as f64 / f64::from(n);
    if replies != n {
        fail("a ReadSample went unanswered");
    }

    // Standalone runs: goals in random order, each from where the last left the wire.
    let tolerance = f64::from(info.tolerance);
    let goals = 24;
    let mut reached = 0;
    let mut actions = 0u32;
    let mut worst = 0.0f64;
    let t0 = device.board.clock().ticks();
    for k in 0..goals {
        let goal = rng.range(0.002, 0.031);
        let r = run_to(&mut device, 100 + k, goal, tolerance);
        let true_error = device.board.rig.strain() - goal;
        worst = worst.max(true_error.abs());
        actions += u32::from(r.actions);
        if r.reached && true_error.abs() <= tolerance {
            reached += 1;
        } else {
            hprintln!(
                "selftest: goal {:.3} % not reached: {:.3} % after {} actions",
                goal * 100.0,
                f64::from(r.sample.strain) * 100.0,
                r.actions
            );
        }
    }
    let run_ticks = (device.board.clock().ticks() - t0) as f64 / f64::from(actions.max(1));

    // Memory.
    // SAFETY: only the symbols' addresses are taken.
    let (sidata, sdata, edata, ebss) = unsafe {
        (
            addr(&__sidata),
            addr(&__sdata),
            addr(&__edata),
            addr(&__ebss),
        )
    };
    let flash_used = sidata + (edata - sdata);
    let static_ram = ebss - sdata;
    let stack = stack_high_water();

    hprintln!(
        "selftest: runs: {}/{} goals reached within +-{:.3} % in {} actions (worst true error {:.4} %)",
        reached,
        goals,
        tolerance * 100.0,
        actions,
        worst * 100.0
    );
    hprintln!(
        "selftest: cost: lookup {:.0} instructions; ReadSample request to reply {:.0}; control step of a run {:.0} (incl. the on-chip wire simulation)",
        lookup_ticks * insns_per_tick,
        request_ticks * insns_per_tick,
        run_ticks * insns_per_tick
    );
    hprintln!(
        "selftest: memory: flash {} bytes (code and constants), static RAM {} bytes, stack high-water {} bytes",
        flash_used,
        static_ram,
        stack
    );
    if reached == goals {
        hprintln!("selftest: PASS");
        debug::exit(debug::EXIT_SUCCESS);
    } else {
        fail("some goals were not reached");
    }
    loop {
        cortex_m::asm::wfi();
    }
}
