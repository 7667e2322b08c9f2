//! Running cases on a plant: one, a set, or a chain (each from where the
//! last ended).

use super::track::Track;
use super::{Case, CaseObserver, CaseResult, Controller, Quiet, Report, TraceStep, summarise};
use crate::lookup::History;
use crate::plant::{Branch, Observation, Plant};

/// Runs one case.
pub fn run_case<P: Plant>(
    plant: &mut P,
    controller: &mut dyn Controller,
    case: &Case,
    tolerance: f64,
    max_actions: u32,
) -> Result<CaseResult, P::Error> {
    run_observed(
        plant,
        controller,
        0,
        case,
        tolerance,
        max_actions,
        &mut Quiet,
        None,
    )
}

#[allow(clippy::too_many_arguments)]
fn run_observed<P: Plant>(
    plant: &mut P,
    controller: &mut dyn Controller,
    index: usize,
    case: &Case,
    tolerance: f64,
    max_actions: u32,
    observer: &mut dyn CaseObserver,
    chain: Option<&mut Chain>,
) -> Result<CaseResult, P::Error> {
    let (mut obs, mut history, mut thermal_v, case) = match &chain {
        None => {
            let obs = plant.reach(case.branch, case.initial)?;
            let h = History::after_reach(case.branch == Branch::Heating, obs.voltage_v);
            // A reach ends at a steady state of the voltage it reports.
            (obs, h, obs.voltage_v, *case)
        }
        Some(c) => {
            let h = &c.history;
            let obs = plant.observe()?;
            let branch = if h.heating {
                Branch::Heating
            } else {
                Branch::Cooling
            };
            let here = Case {
                goal: case.goal,
                initial: obs.strain,
                branch,
            };
            (obs, *h, c.thermal_v, here)
        }
    };
    let case = &case;
    observer.start(index, case, &obs);
    // An estimated strain is brought within half the tolerance, so that
    // the wire ends within it too (`sensing::aim`).
    let aim = sma_model::sensing::aim(tolerance, plant.guard());
    controller.set_tolerance(aim);
    controller.begin(case.goal, &obs, &history);
    let limit_s = plant.least_time_s(case.goal, tolerance);
    let actuation = controller.actuation();
    let v_max = plant.max_voltage_v();
    let resistance_ohm = plant.resistance_ohm();
    let within = |o: &Observation| (o.strain - case.goal).abs() <= tolerance;
    let arrived = |o: &Observation| (o.strain - case.goal).abs() <= aim;
    let mut track = Track::new(&obs, case.goal, tolerance);
    let mut actions = 0;
    let mut trace = Vec::new();
    while !arrived(&obs) && actions < max_actions {
        let v = controller
            .act(&obs, &history, case.goal)
            .clamp(0.0, plant.max_voltage_v());
        let mv = controller.plan(thermal_v, v, v_max, plant.hold_s());
        // The first action's samples wait until it is known when it began.
        let first = actions == 0;
        let mut pending: Vec<Observation> = Vec::new();
        obs = plant.apply_move(
            &mv,
            Some(&mut |o: &Observation| {
                if first {
                    pending.push(*o);
                } else {
                    track.sample(o, resistance_ohm);
                    observer.sample(index, o);
                }
            }),
        )?;
        if first {
            track.begin_at(obs.time_s - mv.duration_s());
            for o in &pending {
                track.sample(o, resistance_ohm);
                observer.sample(index, o);
            }
        }
        track.sample(&obs, resistance_ohm);
        thermal_v = actuation.relax(thermal_v, &mv);
        history.after_hold(v, plant.max_voltage_v());
        observer.action(index, actions + 1, v, &obs);
        trace.push(TraceStep {
            voltage_v: v,
            drive_v: mv.drive_v,
            drive_s: mv.drive_s,
            duration_s: mv.duration_s(),
            strain_pct: obs.strain * 100.0,
            temperature_c: obs.temperature_c,
        });
        actions += 1;
    }
    if let Some(c) = chain {
        *c = Chain { history, thermal_v };
    }
    let success = within(&obs);
    Ok(CaseResult {
        goal_pct: case.goal * 100.0,
        initial_pct: case.initial * 100.0,
        initial_branch: case.branch,
        final_pct: obs.strain * 100.0,
        error_pct: (obs.strain - case.goal) * 100.0,
        true_error_pct: plant.true_strain().map(|s| (s - case.goal) * 100.0),
        measured_final_pct: obs.position_strain.map(|s| s * 100.0),
        measured_error_pct: obs.position_strain.map(|s| (s - case.goal) * 100.0),
        measured_success: obs
            .position_strain
            .map(|s| (s - case.goal).abs() <= tolerance),
        settle_s: track.settle.settle_s().filter(|_| success),
        limit_s,
        duration_s: obs.time_s - track.start_s,
        started_s: Some(track.start_s),
        ended_s: Some(obs.time_s),
        peak_temperature_c: track.settle.peak_c(),
        actions,
        success,
        energy_j: track.energy_j,
        trace,
        error: None,
    })
}

/// What a chain of cases carries from one case to the next.
#[derive(Debug, Clone, Copy)]
struct Chain {
    history: History,
    /// The thermal state ([`sma_policy::pulse`]), V.
    thermal_v: f64,
}

/// Runs every case (until the observer stops it) and summarises the cases run.
/// A plant error ends it with that error unless the observer's
/// [`failed`](CaseObserver::failed) chooses to go on.
pub fn evaluate<P: Plant>(
    plant: &mut P,
    controller: &mut dyn Controller,
    cases: &[Case],
    tolerance: f64,
    max_actions: u32,
    observer: &mut dyn CaseObserver,
) -> Result<Report, P::Error> {
    match evaluate_until(plant, controller, cases, tolerance, max_actions, observer) {
        (report, None) => Ok(report),
        (_, Some(e)) => Err(e),
    }
}

/// [`evaluate`], keeping the report of the cases run before an error that
/// ended the evaluation: the report, and that error if there was one.
pub fn evaluate_until<P: Plant>(
    plant: &mut P,
    controller: &mut dyn Controller,
    cases: &[Case],
    tolerance: f64,
    max_actions: u32,
    observer: &mut dyn CaseObserver,
) -> (Report, Option<P::Error>) {
    evaluate_cases(
        plant,
        controller,
        cases,
        tolerance,
        max_actions,
        observer,
        false,
    )
}

/// Runs the goals of `cases` one after the other, each from where the last
/// ended (no reset between them, so no rig time spent on resets): the
/// controller keeps what it learned of the wire from case to case. Each
/// case's initial strain and branch are the ones it found. Otherwise as
/// [`evaluate_until`].
pub fn evaluate_chained<P: Plant>(
    plant: &mut P,
    controller: &mut dyn Controller,
    cases: &[Case],
    tolerance: f64,
    max_actions: u32,
    observer: &mut dyn CaseObserver,
) -> (Report, Option<P::Error>) {
    evaluate_cases(
        plant,
        controller,
        cases,
        tolerance,
        max_actions,
        observer,
        true,
    )
}

fn evaluate_cases<P: Plant>(
    plant: &mut P,
    controller: &mut dyn Controller,
    cases: &[Case],
    tolerance: f64,
    max_actions: u32,
    observer: &mut dyn CaseObserver,
    chained: bool,
) -> (Report, Option<P::Error>) {
    let mut results = Vec::with_capacity(cases.len());
    let mut error = None;
    controller.set_chained(chained);
    // A chain starts from the wire as it is: after 0 V it sits at the foot
    // of the major heating branch; otherwise its history is unknown, and the
    // controller learns it as it moves.
    let mut chain = if chained {
        match plant.observe() {
            Ok(o) => Some(Chain {
                history: History::after_reach(o.voltage_v <= 0.0, o.voltage_v),
                // The wire's temperature is not known to be a steady state:
                // the voltage it reports is the best guess there is.
                thermal_v: o.voltage_v,
            }),
            Err(e) => return (summarise(controller.name(), tolerance, results), Some(e)),
        }
    } else {
        None
    };
    for (i, case) in cases.iter().enumerate() {
        let result = match run_observed(
            plant,
            controller,
            i,
            case,
            tolerance,
            max_actions,
            observer,
            chain.as_mut(),
        ) {
            Ok(r) => r,
            Err(e) if observer.failed(i, case, &e) => CaseResult {
                goal_pct: case.goal * 100.0,
                initial_pct: case.initial * 100.0,
                initial_branch: case.branch,
                final_pct: f64::NAN,
                error_pct: f64::NAN,
                true_error_pct: None,
                measured_final_pct: None,
                measured_error_pct: None,
                measured_success: None,
                settle_s: None,
                limit_s: None,
                duration_s: 0.0,
                started_s: None,
                ended_s: None,
                peak_temperature_c: f64::NAN,
                actions: 0,
                success: false,
                energy_j: 0.0,
                trace: Vec::new(),
                error: Some(e.to_string()),
            },
            Err(e) => {
                error = Some(e);
                break;
            }
        };
        let keep_going = observer.end(i, &result);
        results.push(result);
        if !keep_going {
            break;
        }
    }
    (summarise(controller.name(), tolerance, results), error)
}
