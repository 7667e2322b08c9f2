//! One `sma adapt` session on the rig: record, then fit, learn and test
//! until the target is met or the budget is spent.

use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::Instant;

use clap::Parser;
use sma_model::{ModelConfig, Rng};
use sma_rl::eval::{Case, PolicyController, evaluate_chained};
use sma_rl::plant::{Branch, Plant};
use sma_rl::policy::Policy;

use super::rig::{Cases, Rig, RigError};
use super::{
    AdaptArgs, Iteration, LearnCli, forc_plan, goal_range, meets, sample_steps, save_state, usage,
    write_rows,
};
use crate::error::CliError;

pub(super) fn session(
    cfg: &ModelConfig,
    args: &AdaptArgs,
    dir: &Path,
    rig: &mut Rig<'_>,
    tol: f64,
) -> Result<(), CliError> {
    let stop = crate::signals::stop_flag();
    let plant_err = |e: RigError| match e {
        RigError::Plant(e) => CliError::from(e),
        RigError::Cli(e) => e,
        RigError::Budget => CliError::Usage("the rig-time budget is spent".into()),
    };
    if !rig.state.recorded {
        let plan = forc_plan(rig.plant.max_voltage_v());
        crate::outln!(
            "adapt: recording {} holds of {} s ({:.0} s of rig time) on {}",
            plan.len(),
            args.hold,
            plan.len() as f64 * args.hold,
            rig.state.rig
        )?;
        rig.anchor = None;
        rig.observe().map_err(plant_err)?;
        let steps = sample_steps(args.hold, args.sample);
        for &v in &plan {
            for &step in &steps {
                if stop.load(Ordering::Relaxed) {
                    save_state(dir, rig.state)?;
                    return Err(CliError::Interrupted);
                }
                match rig.hold_for(v, step) {
                    Ok(_) => {}
                    Err(RigError::Budget) => {
                        save_state(dir, rig.state)?;
                        return Err(usage(format!(
                            "--budget-s {}: spent during the record ({} of {} holds; the link's \
                             latency runs on the device clock too): give more, or a coarser --sample",
                            args.budget_s,
                            rig.state.record_holds,
                            plan.len()
                        )));
                    }
                    Err(e) => return Err(plant_err(e)),
                }
            }
            rig.state.record_holds += 1;
        }
        rig.state.recorded = true;
        rig.plant.rest();
        save_state(dir, rig.state)?;
    }
    let mut rng = Rng::new(args.seed ^ 0xada9_7000);
    // Skip the goals of iterations already run, so a resumed session draws new ones.
    for _ in 0..rig.state.iterations.len() * args.test_cases {
        rng.uniform();
    }
    while rig.state.iterations.len() < args.max_iterations {
        let k = rig.state.iterations.len() + 1;
        // A test costs about three actions a case; do not start one that cannot finish.
        let test_s = args.test_cases as f64 * 3.0 * args.hold;
        if !rig.fits(test_s.min(args.budget_s * 0.1)) {
            crate::outln!(
                "adapt: {:.0} s of rig time left, too little for another test",
                args.budget_s - rig.state.rig_time_s
            )?;
            break;
        }
        // Fit everything recorded so far.
        let csv = dir.join("rig.csv");
        write_rows(&csv, &rig.state.rows, rig.length_mm)?;
        let fitted = dir.join(format!("fitted-{k}.toml"));
        crate::commands::fit::run(
            cfg,
            &crate::commands::fit::FitArgs::new(csv.clone(), fitted.clone()),
        )?;
        let fitted_cfg = crate::config::load(Some(&fitted))?;
        // Learn in simulation on the fitted wire.
        let policy_path = dir.join(format!("policy-{k}.json"));
        let mut argv: Vec<String> = vec![
            "learn".into(),
            "--out".into(),
            policy_path.display().to_string(),
            "--tolerance".into(),
            args.tolerance.to_string(),
            // The policy makes fast moves (the default of `sma learn`) with
            // the fitted wire's time constant; `--hold` is the records'.
            "--seed".into(),
            (args.seed + k as u64 - 1).to_string(),
            "--quiet".into(),
        ];
        if let Some(e) = args.episodes {
            argv.push("--episodes".into());
            argv.push(e.to_string());
        }
        let learn = LearnCli::try_parse_from(&argv)
            .map_err(|e| usage(format!("adapt's learning flags: {e}")))?;
        let wall = Instant::now();
        let learned = crate::commands::learn::run(&fitted_cfg, &learn.args);
        // An interrupted learn saves its Q table beside the policy (hundreds
        // of MB); a resumed session learns this iteration again from the
        // fit, so nothing reads it.
        let _ = std::fs::remove_file(policy_path.with_extension("ckpt"));
        learned?;
        let learn_wall_s = wall.elapsed().as_secs_f64();
        let policy = Policy::load(&policy_path).map_err(|e| CliError::Usage(e.to_string()))?;
        if stop.load(Ordering::Relaxed) {
            return Err(CliError::Interrupted);
        }
        // Test on the rig: chained random goals in the policy's range.
        let (lo, hi) = goal_range(&policy);
        let cases: Vec<Case> = (0..args.test_cases)
            .map(|_| Case {
                goal: rng.range(lo, hi),
                initial: 0.0,
                branch: Branch::Heating,
            })
            .collect();
        let mut controller = PolicyController::new(&policy);
        // A new phase on the rig: rig time counts from its first sample.
        rig.anchor = None;
        let mut log = rig.log.take();
        let (report, error) = {
            let mut observer = Cases {
                log: &mut log,
                tolerance: tol,
                iteration: k,
            };
            evaluate_chained(rig, &mut controller, &cases, tol, 30, &mut observer)
        };
        rig.log = log;
        // The wire rests at 0 V while the host fits and learns: a device's
        // watchdog would trip on a voltage left on through a silent host.
        rig.plant.rest();
        // A test cut by the budget (`rig.spent`) keeps what it ran.
        if let Some(e) = error.filter(|e| !matches!(e, RigError::Budget)) {
            return Err(plant_err(e));
        }
        let it = Iteration {
            iteration: k,
            rig_time_s: rig.state.rig_time_s,
            cases: report.cases.len(),
            success_rate: report.success_rate,
            mean_actions: report.mean_actions,
            max_actions: report.max_actions,
            learn_wall_s,
            policy: policy_path.display().to_string(),
            fitted: fitted.display().to_string(),
        };
        crate::outln!(
            "adapt: iteration {k}: {:.1} % of {} rig cases within ±{} % (mean {:.2} actions, max {}); \
             rig time {:.0} / {:.0} s",
            it.success_rate * 100.0,
            it.cases,
            args.tolerance,
            it.mean_actions,
            it.max_actions,
            rig.state.rig_time_s,
            args.budget_s
        )?;
        let done = it.cases == args.test_cases && meets(&it, args);
        // A test cut short by the budget is kept only if it ran most cases.
        if it.cases * 2 >= args.test_cases {
            rig.state.iterations.push(it);
        }
        save_state(dir, rig.state)?;
        if stop.load(Ordering::Relaxed) {
            return Err(CliError::Interrupted);
        }
        if done || rig.spent {
            break;
        }
    }
    Ok(())
}
