//! The self-test: runs the active policy on the on-chip wire with no
//! serial link, through the same device logic a host would drive (24 goals
//! in random order, each from where the last left the wire), and prints
//! what it measured. A board's `selftest` binary gives it a device and an
//! output (semihosting), prints `selftest: PASS` or `selftest: FAIL: …`
//! and exits with the result.
//!
//! It measures with the board's clock (run QEMU with `-icount shift=0` so
//! that time counts instructions; a calibration loop of known length
//! converts): the table lookup, a protocol request handled end to end, a
//! control step of a standalone run; and the memory: flash and static RAM
//! from cortex-m-rt's linker symbols, the stack's high-water mark from the
//! painted stack (cortex-m-rt's `paint-stack` feature).
//!
//! The lines it prints are parsed by CI (`crates/sma-cli/tests/firmware.rs`)
//! and quoted in the docs: keep their format.

use core::fmt::Write;

use sma_daq::device::Board;
use sma_daq::protocol::{Frame, Limits, MAX_WIRE_FRAME, Request, Response, RunReport, encode};
use sma_daq::store::MappedFlash;
use sma_model::Rng;
use sma_policy::GOAL_RANGE;
use sma_policy::settle::{Settle, SettleSummary};

use crate::clock::Clock;
use crate::memory;
use crate::sim::SimDevice;

/// Every call the self-test makes into sma-policy, in one place: the
/// table format and its lookup are changing, and this is what follows.
mod policy {
    use sma_model::Rng;
    use sma_policy::GOAL_RANGE;
    use sma_policy::image::Image;
    use sma_policy::lookup::PolicyInput;

    /// Inputs spread over the table's range.
    pub struct Inputs([PolicyInput; 64]);

    impl Inputs {
        pub fn random(rng: &mut Rng) -> Self {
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
                    goal: rng.range(GOAL_RANGE.0, GOAL_RANGE.1),
                };
            }
            Self(inputs)
        }
    }

    /// `n` moves of the twin of `image`'s model (the policy's model beside
    /// the wire, `sma_policy::twin`): each asks the voltage for a random
    /// aim, then observes a strain up to 0.1 % beside it (so that the offset
    /// is solved for). The sum of the voltages; `None` without a model.
    pub fn twin_moves(image: &Image<'_>, rng: &mut Rng, n: u32) -> Option<f64> {
        let mut twin = image.model()?.ok()?.twin()?;
        twin.reach(true, 0.01);
        let mut sum = 0.0;
        for _ in 0..n {
            let aim = rng.range(GOAL_RANGE.0, GOAL_RANGE.1);
            let v = twin.voltage_for(aim)?;
            twin.applied(v);
            twin.observe(aim + rng.range(-0.001, 0.001));
            sum += v;
        }
        Some(sum)
    }

    /// `n` lookups in `image`; the sum of their voltages (so that none is
    /// optimised away).
    pub fn lookups(image: &Image<'_>, inputs: &Inputs, n: u32) -> f64 {
        let policy = image.policy();
        let mut sum = 0.0;
        for i in 0..n as usize {
            sum += policy.lookup(&inputs.0[i % inputs.0.len()]);
        }
        sum
    }
}

/// Writes a line; an output that fails loses the line, not the test.
macro_rules! say {
    ($out:expr, $($arg:tt)*) => {{
        let _ = writeln!($out, $($arg)*);
    }};
}

/// How often a goal's run samples the on-chip wire for its settling time,
/// µs of device time (10 ms, as `sma test` samples the simulated wire).
const SAMPLE_US: u64 = 10_000;

/// The on-chip wire's true state, brought to device time `t_us`, into `track`.
fn sample_wire<C: Clock, F: MappedFlash>(
    device: &mut SimDevice<C, F>,
    track: &mut Settle,
    t_us: u64,
) {
    device.board.advance_to(t_us);
    let (strain, temperature_c) = (device.board.rig.strain(), device.board.rig.temperature_c());
    track.sample(t_us as f64 * 1e-6, strain, temperature_c);
}

/// What one goal's run gave: its report, the wire's track, and the ticks
/// [`run_to`] counts.
struct GoalRun {
    report: RunReport,
    track: Settle,
    /// The clock ticks the sampling took beside the physics.
    sampling_ticks: u64,
    /// The costliest step (one poll), without the physics.
    max_step_ticks: u64,
    /// The costliest device instant (its polls together), without the
    /// physics.
    max_instant_ticks: u64,
}

/// Runs the device until a run reports; the clock jumps from event to
/// event, and to every [`SAMPLE_US`] between them, where the wire is
/// sampled into a [`Settle`]. Also returns the clock ticks the sampling
/// took beside the physics (which `physics_ticks` counts), so that the
/// cost of a control step leaves it out, and the ticks of the costliest
/// step (one poll) and of the costliest device instant (the polls at one
/// device time together: a decision whose fast move is planned at the next
/// poll is both), both without the physics.
fn run_to<C: Clock, F: MappedFlash>(
    device: &mut SimDevice<C, F>,
    out: &mut dyn Write,
    seq: u16,
    goal: f64,
    tolerance: f64,
) -> Result<GoalRun, &'static str> {
    let req = Frame {
        seq,
        body: Request::RunToGoal {
            goal_strain: goal as f32,
            tolerance: tolerance as f32,
            max_actions: 30,
        },
    };
    let start_us = device.board.now_us();
    let mut track = Settle::new(goal, tolerance, start_us as f64 * 1e-6);
    let mut sampling_ticks = 0u64;
    let mut max_step_ticks = 0u64;
    // The polls at the same device time, and their ticks so far.
    let (mut instant_us, mut instant_ticks, mut max_instant_ticks) = (u64::MAX, 0u64, 0u64);
    let mut next_sample_us = start_us;
    if let Some(reply) = device.handle(&req) {
        say!(out, "selftest: RunToGoal refused: {:?}", reply.body);
        return Err("the device refused a run");
    }
    let mut report = None;
    let mut failed = false;
    for _ in 0..1_000_000 {
        let event_us = device.next_event_us();
        if event_us.is_none_or(|t| next_sample_us < t) {
            // Only a sample is due before the next event: the wire alone.
            let t0 = device.board.clock().ticks();
            let physics0 = device.board.physics_ticks();
            device.board.skip_to(next_sample_us);
            sample_wire(device, &mut track, next_sample_us);
            next_sample_us += SAMPLE_US;
            let spent = device.board.clock().ticks() - t0;
            let physics = device.board.physics_ticks() - physics0;
            sampling_ticks += spent.saturating_sub(physics);
            continue;
        }
        if let Some(t) = event_us {
            device.board.skip_to(t);
        }
        let t0 = device.board.clock().ticks();
        let physics0 = device.board.physics_ticks();
        device.poll(&mut |f| {
            if f.seq == seq {
                match f.body {
                    Response::Run(r) => report = Some(r),
                    other => {
                        say!(out, "selftest: run ended with {:?}", other);
                        failed = true;
                    }
                }
            }
        });
        // The costliest step, without the on-chip wire's physics.
        let spent = device.board.clock().ticks() - t0;
        let physics = device.board.physics_ticks() - physics0;
        let step = spent.saturating_sub(physics);
        max_step_ticks = max_step_ticks.max(step);
        // The event's device time (the clock moves on while it runs).
        let at_us = event_us.unwrap_or(u64::MAX);
        if at_us != instant_us || event_us.is_none() {
            (instant_us, instant_ticks) = (at_us, 0);
        }
        instant_ticks += step;
        max_instant_ticks = max_instant_ticks.max(instant_ticks);
        if failed {
            return Err("a run failed");
        }
        if let Some(r) = report {
            // The wire where the run ended.
            sample_wire(device, &mut track, r.sample.time_us);
            return Ok(GoalRun {
                report: r,
                track,
                sampling_ticks,
                max_step_ticks,
                max_instant_ticks,
            });
        }
    }
    Err("a run did not end")
}

/// Instructions per SysTick tick: `delay(n)` is n two-instruction loop turns.
fn calibrate<C: Clock, F: MappedFlash>(device: &mut SimDevice<C, F>, out: &mut dyn Write) -> f64 {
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
fn twin_cost<C: Clock, F: MappedFlash>(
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
fn lookup_cost<C: Clock, F: MappedFlash>(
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
fn request_cost<C: Clock, F: MappedFlash>(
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

/// Standalone runs to this many goals, chained.
const GOALS: usize = 24;

/// What the chained runs found.
struct Runs {
    reached: u16,
    actions: u32,
    worst: f64,
    settle: Option<SettleSummary>,
    peak_c: f64,
    /// Ticks an action takes, with and without the on-chip wire's physics.
    run_ticks: f64,
    control_ticks: f64,
    /// Ticks of the costliest step of a run (one `poll`), without the
    /// physics.
    max_step_ticks: u64,
    /// Ticks of the costliest device instant (its polls together: a
    /// decision planned in two), without the physics.
    max_instant_ticks: u64,
}

/// Standalone runs: goals in random order, each from where the last left
/// the wire, each reported as it ends.
fn chained_runs<C: Clock, F: MappedFlash>(
    device: &mut SimDevice<C, F>,
    out: &mut dyn Write,
    rng: &mut Rng,
    tolerance: f64,
) -> Result<Runs, &'static str> {
    let mut reached = 0;
    let mut actions = 0u32;
    let mut worst = 0.0f64;
    let mut settle_s = [f64::NAN; GOALS];
    let mut settled = 0usize;
    let mut peak_c = f64::NEG_INFINITY;
    let mut sampling_ticks = 0u64;
    let (mut max_step_ticks, mut max_instant_ticks) = (0u64, 0u64);
    let t0 = device.board.clock().ticks();
    let physics0 = device.board.physics_ticks();
    for k in 0..GOALS as u16 {
        // The goal range less 0.1 % at each end (the ends are what the
        // wire reaches only on one branch's side of its tolerance).
        let goal = rng.range(GOAL_RANGE.0 + 0.001, GOAL_RANGE.1 - 0.001);
        let GoalRun {
            report: r,
            track,
            sampling_ticks: sampled,
            max_step_ticks: step,
            max_instant_ticks: instant,
        } = run_to(device, out, 100 + k, goal, tolerance)?;
        sampling_ticks += sampled;
        max_step_ticks = max_step_ticks.max(step);
        max_instant_ticks = max_instant_ticks.max(instant);
        let true_error = device.board.rig.strain() - goal;
        worst = worst.max(true_error.abs());
        actions += u32::from(r.actions);
        peak_c = peak_c.max(track.peak_c());
        let settle = track.settle_s();
        if let Some(s) = settle {
            settle_s[settled] = s;
            settled += 1;
        }
        say!(
            out,
            "selftest: goal {:.3} %: settle {}{:.2} s, peak {:.1} °C, {} actions, {:.2} s device time",
            goal * 100.0,
            if settle.is_some() {
                ""
            } else {
                "(not settled) "
            },
            settle.unwrap_or(f64::NAN),
            track.peak_c(),
            r.actions,
            r.sample.time_us as f64 * 1e-6 - track.start_s()
        );
        if r.reached && true_error.abs() <= tolerance {
            reached += 1;
        } else {
            say!(
                out,
                "selftest: goal {:.3} % not reached: {:.3} % after {} actions",
                goal * 100.0,
                f64::from(r.sample.strain) * 100.0,
                r.actions
            );
        }
    }
    let run_total = (device.board.clock().ticks() - t0).saturating_sub(sampling_ticks);
    let physics = device.board.physics_ticks() - physics0;
    Ok(Runs {
        reached,
        actions,
        worst,
        settle: SettleSummary::of(&mut settle_s[..settled]),
        peak_c,
        run_ticks: run_total as f64 / f64::from(actions.max(1)),
        control_ticks: run_total.saturating_sub(physics) as f64 / f64::from(actions.max(1)),
        max_step_ticks,
        max_instant_ticks,
    })
}

/// The self-test on `device` (the on-chip wire, the tables found at start),
/// printing to `out`. `load_hint` completes the message when no table is
/// there (how to load one on this board). `Ok` if every goal was reached
/// within the table's tolerance; `Err` says what failed.
pub fn run<C: Clock, F: MappedFlash>(
    device: &mut SimDevice<C, F>,
    out: &mut dyn Write,
    load_hint: &str,
) -> Result<(), &'static str> {
    let insns_per_tick = calibrate(device, out);
    let Some(info) = device.tables.info() else {
        say!(
            out,
            "selftest: no valid policy table in slot A or B; load one with {}",
            load_hint
        );
        return Err("no valid policy table in slot A or B");
    };
    say!(
        out,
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
        return Err("the board's own watchdog ceiling was refused");
    }
    let n = 2000u32;
    let mut rng = Rng::new(1);
    let lookup_ticks = lookup_cost(device, &mut rng, n)?;
    let request_ticks = request_cost(device, n)?;
    let twin_ticks = twin_cost(device, &mut Rng::new(2), 200)?;
    let tolerance = f64::from(info.tolerance);
    let runs = chained_runs(device, out, &mut rng, tolerance)?;
    let mem = memory::Usage::now();
    let (mean_settle_s, p95_settle_s, max_settle_s) =
        runs.settle.map_or((f64::NAN, f64::NAN, f64::NAN), |s| {
            (s.mean_s, s.p95_s, s.max_s)
        });
    let goals = GOALS as u16;
    say!(
        out,
        "selftest: runs: {}/{} goals reached within +-{:.3} % in {} actions (worst true error {:.4} %)",
        runs.reached,
        goals,
        tolerance * 100.0,
        runs.actions,
        runs.worst * 100.0
    );
    say!(
        out,
        "selftest: settle: mean {:.2} s, p95 {:.2} s, max {:.2} s; peak {:.1} °C (cutoff {:.1} °C); {}/{} within ±{:.3} %",
        mean_settle_s,
        p95_settle_s,
        max_settle_s,
        runs.peak_c,
        device.limits().max_temperature_c,
        runs.reached,
        goals,
        tolerance * 100.0
    );
    say!(
        out,
        "selftest: cost: lookup {:.0} instructions; ReadSample request to reply {:.0}; control step of a run {:.0} (incl. the on-chip wire simulation), {:.0} without it, costliest step {:.0}",
        lookup_ticks * insns_per_tick,
        request_ticks * insns_per_tick,
        runs.run_ticks * insns_per_tick,
        runs.control_ticks * insns_per_tick,
        runs.max_step_ticks as f64 * insns_per_tick
    );
    say!(
        out,
        "selftest: decision: the costliest device instant of a run (its polls together: a decision with the model beside the wire plans its fast move at the next poll) {:.0} instructions",
        runs.max_instant_ticks as f64 * insns_per_tick
    );
    match twin_ticks {
        Some(t) => say!(
            out,
            "selftest: twin: the policy's model beside the wire, {:.0} instructions a move (observe and voltage)",
            t * insns_per_tick
        ),
        None => say!(
            out,
            "selftest: twin: none (the image carries no model: the table runs alone)"
        ),
    }
    say!(
        out,
        "selftest: memory: flash {} bytes (code and constants), static RAM {} bytes, stack high-water {} bytes",
        mem.flash,
        mem.static_ram,
        mem.stack_high_water
    );
    if runs.reached == goals {
        Ok(())
    } else {
        Err("some goals were not reached")
    }
}
