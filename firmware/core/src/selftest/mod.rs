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
use sma_daq::protocol::{Frame, Limits, Request, Response, RunReport, SensedBy};
use sma_daq::rig::SimRig;
use sma_daq::store::MappedFlash;
use sma_model::Rng;
use sma_model::sensing::EstimatorInput;
use sma_policy::GOAL_RANGE;
use sma_policy::settle::{Settle, SettleSummary};

use crate::clock::Clock;
use crate::memory;
use crate::sim::SimDevice;

/// Every call the self-test makes into sma-policy, in one place: the
/// table format and its lookup are changing, and this is what follows.
pub(crate) mod policy {
    use sma_model::Rng;
    use sma_model::sensing::{Reading, StrainEstimator};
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

    /// Readings spread over a wire's resistance (±15 % of `reference_ohm`)
    /// and temperature, driven and at rest, heating and cooling.
    pub struct Readings([Reading; 64]);

    impl Readings {
        pub fn random(rng: &mut Rng, reference_ohm: f64) -> Self {
            let mut readings = [Reading {
                voltage_v: 0.0,
                current_a: 0.0,
                temperature_c: 0.0,
                heating: false,
                driven: false,
            }; 64];
            for r in readings.iter_mut() {
                let current_a = rng.range(0.02, 1.0);
                *r = Reading {
                    voltage_v: current_a * reference_ohm * rng.range(0.85, 1.15),
                    current_a,
                    temperature_c: rng.range(20.0, 110.0),
                    heating: rng.below(2) == 1,
                    driven: rng.below(4) != 0,
                };
            }
            Self(readings)
        }
    }

    /// `n` estimates of `estimator`; the sum of their strains.
    pub fn estimates(estimator: &StrainEstimator, readings: &Readings, n: u32) -> f64 {
        let mut sum = 0.0;
        for i in 0..n as usize {
            sum += estimator
                .estimate(&readings.0[i % readings.0.len()])
                .unwrap_or(0.0);
        }
        sum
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

mod costs;
use costs::{calibrate, estimate_cost, lookup_cost, request_cost, twin_cost};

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
    (goal, tolerance): (f64, f64),
    sensor: Option<SensedBy>,
) -> Result<GoalRun, &'static str> {
    let (goal_strain, tolerance_f32) = (goal as f32, tolerance as f32);
    let body = match sensor {
        None => Request::RunToGoal {
            goal_strain,
            tolerance: tolerance_f32,
            max_actions: 30,
        },
        Some(sensor) => Request::RunToGoalSensed {
            goal_strain,
            tolerance: tolerance_f32,
            max_actions: 30,
            sensor,
        },
    };
    let req = Frame { seq, body };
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
    sensor: Option<SensedBy>,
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
        } = run_to(device, out, 100 + k, (goal, tolerance), sensor)?;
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
    let estimate_ticks = estimate_cost(device, &mut Rng::new(3), 2000)?;
    let runs = chained_runs(device, out, &mut rng, tolerance, None)?;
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
        "selftest: decision: the costliest device instant of a run (its polls together: a decision with the model beside the wire takes three polls at one device time) {:.0} instructions",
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
    sensed_runs(
        device,
        out,
        &mut rng,
        tolerance,
        estimate_ticks,
        insns_per_tick,
    )?;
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

/// The sensor a sensed run reads with the active table's sensing map, if
/// it carries one.
fn sensed_by<C: Clock, F: MappedFlash>(device: &SimDevice<C, F>) -> Option<SensedBy> {
    let block = device.tables.image()?.sensing()?.ok()?;
    Some(match block.estimator.input {
        EstimatorInput::Thermocouple => SensedBy::ResistanceTemperature,
        EstimatorInput::Power => SensedBy::Resistance,
    })
}

/// With a table that carries a sensing map: prints one estimate's cost,
/// puts the table's own model on the chip as the wire (its `R(ξ, T)` is
/// what the map reads: the default wire's resistance does not change with
/// its phase), and runs the goals again closed on the estimate
/// (`RunToGoalSensed`: the position channel unread), scored by the wire's
/// true strain. What it measures is the cost: the map was calibrated on
/// the rig's wire, not on this model of it, so the accuracy here is not
/// the rig's (which the host measures, docs/self-sensing.md) and does not
/// fail the self-test.
fn sensed_runs<C: Clock, F: MappedFlash>(
    device: &mut SimDevice<C, F>,
    out: &mut dyn Write,
    rng: &mut Rng,
    tolerance: f64,
    estimate_ticks: Option<f64>,
    insns_per_tick: f64,
) -> Result<(), &'static str> {
    let (Some(sensor), Some(ticks)) = (sensed_by(device), estimate_ticks) else {
        say!(
            out,
            "selftest: estimate: none (the image carries no sensing map: runs on the position only)"
        );
        return Ok(());
    };
    let name = sensor.sensor().name();
    say!(
        out,
        "selftest: estimate: the strain from the wire's resistance (the table's sensing map, --sensor {}), {:.0} instructions an estimate",
        name,
        ticks * insns_per_tick
    );
    let config = match device.tables.image().and_then(|i| i.model()) {
        Some(Ok(block)) => *block.config(),
        _ => return Err("a table with a sensing map but no valid model to put on the chip"),
    };
    let Ok(mut rig) = SimRig::new(&config) else {
        return Err("the table's model is not a wire");
    };
    let now = device.board.now_us();
    rig.start_at(now);
    let calibration = rig.calibration();
    device.board.rig = rig;
    if device.set_calibration(calibration).is_err() {
        return Err("the table's model gave a calibration the device refused");
    }
    let runs = chained_runs(device, out, rng, tolerance, Some(sensor))?;
    say!(
        out,
        "selftest: sensed runs (--sensor {}, the table's model as the wire, its position unread; a map calibrated on a rig's wire reads this model only as well as the model fits that wire): {}/{} goals reached within +-{:.3} % by the true strain in {} actions (worst true error {:.4} %); control step {:.0} instructions without the wire's physics, costliest step {:.0}, costliest decision {:.0}",
        name,
        runs.reached,
        GOALS,
        tolerance * 100.0,
        runs.actions,
        runs.worst * 100.0,
        runs.control_ticks * insns_per_tick,
        runs.max_step_ticks as f64 * insns_per_tick,
        runs.max_instant_ticks as f64 * insns_per_tick
    );
    Ok(())
}
