//! Goal-conditioned Sarsa and Q-learning over a Q table `Q(s, a, g)`, with
//! all-goals relabelling.
//!
//! # The update
//!
//! For the goal being pursued, Sarsa (thesis Eq. 6):
//! `Q(s,a,g) ← Q(s,a,g) + η [r + γ Q(s',a',g) − Q(s,a,g)]`, with `a'` the
//! action actually taken next (ε-greedy); or Q-learning (Eq. 4) with
//! `max_a' Q(s',a',g)`.
//!
//! **All goals.** A transition's dynamics do not depend on the goal; only the
//! reward does. So every transition also updates every other goal cell `g`,
//! with its own reward and an off-policy (Q-learning) target, since the
//! behaviour policy was not pursuing `g`. One plant action thus teaches all
//! goals at once, which is what makes a rig's ~240 actions an hour enough.
//! `max_a' Q(s', a', g)` is kept in a value table updated with `Q`, so an
//! update costs O(goals), not O(goals × actions).
//!
//! # Hyperparameters and why
//!
//! | parameter | default | reason |
//! |---|---|---|
//! | η (step size) | 0.5 | the plant is deterministic up to sensor noise, but a state cell aliases many true states; 0.5 averages their outcomes without forgetting quickly |
//! | γ (discount) | 0.9 | a success in k actions is worth 0.9^(k−1): the greedy policy prefers fewer actions; an action that succeeds less than γ/(1+γ) ≈ 47 % of the time loses to a sure two-action route |
//! | ε schedule | thesis Table 1 | 0.7 for episodes 1–29 down to 0.05 from episode 140 |
//! | max actions | 30 | the thesis' episode length (30 × 15 s) |
//! | episodes | 1,000,000 | about 5 s of simulation; enough for every state cell an evaluation starts from to have tried its actions many times (see `docs/learning.md`) |

use crate::lookup::History;
use crate::plant::{Branch, Observation, Plant};
use crate::rng::Rng;
use crate::space::Discretisation;

pub use sma_policy::policy::Algorithm;

mod qtable;

pub use qtable::{LCB_WEIGHT, QTable};

/// An episodic ε schedule: `ε` is the value of the last step whose first
/// episode is at or before the current one.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Schedule {
    /// `(first_episode, epsilon)`, episodes counted from 1, ascending.
    pub steps: Vec<(u64, f64)>,
}

impl Schedule {
    /// The thesis' Table 1.
    pub fn table_1() -> Self {
        Self {
            steps: vec![
                (1, 0.7),
                (30, 0.6),
                (60, 0.5),
                (80, 0.3),
                (100, 0.2),
                (140, 0.05),
            ],
        }
    }

    /// Parses `"1:0.7,30:0.6,140:0.05"`, or `"table1"`.
    pub fn parse(text: &str) -> Result<Self, String> {
        if text.trim().eq_ignore_ascii_case("table1") {
            return Ok(Self::table_1());
        }
        let mut steps = Vec::new();
        for part in text.split(',') {
            let (e, v) = part
                .split_once(':')
                .ok_or_else(|| format!("schedule entry {part:?} is not EPISODE:EPSILON"))?;
            let e: u64 = e
                .trim()
                .parse()
                .map_err(|_| format!("schedule episode {e:?} is not a whole number"))?;
            let v: f64 = v
                .trim()
                .parse()
                .map_err(|_| format!("schedule epsilon {v:?} is not a number"))?;
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("schedule epsilon {v} is outside 0–1"));
            }
            if let Some(&(last, _)) = steps.last() {
                if e <= last {
                    return Err(format!("schedule episodes must ascend: {e} after {last}"));
                }
            } else if e != 1 {
                return Err(format!("schedule must start at episode 1, not {e}"));
            }
            steps.push((e, v));
        }
        if steps.is_empty() {
            return Err("schedule is empty".into());
        }
        Ok(Self { steps })
    }

    /// ε for `episode` (from 1).
    pub fn epsilon(&self, episode: u64) -> f64 {
        self.steps
            .iter()
            .take_while(|(e, _)| *e <= episode)
            .last()
            .map_or(self.steps[0].1, |&(_, v)| v)
    }
}

/// How each episode starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Start {
    /// A random initial strain on a random branch, reached through its
    /// history (costs reset holds on a rig, counted separately).
    #[default]
    Random,
    /// Where the previous episode ended (the thesis' rig practice).
    Continue,
}

/// Everything that shapes a learning run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LearnConfig {
    /// Update rule for the pursued goal.
    pub algorithm: Algorithm,
    /// Episodes to run (after [`done`](Self::done)).
    pub episodes: u64,
    /// Actions after which an episode gives up.
    pub max_actions: u32,
    /// Goal tolerance, strain fraction (0.0005 = ±0.05 %).
    pub tolerance: f64,
    /// Step size η.
    pub eta: f64,
    /// Discount γ.
    pub gamma: f64,
    /// ε schedule.
    pub schedule: Schedule,
    /// Seed of every random choice.
    pub seed: u64,
    /// Goals pursued in turn (alternating); `None` draws each episode's goal
    /// uniformly from the goal range.
    pub goals: Option<Vec<f64>>,
    /// How episodes start.
    pub start: Start,
    /// Neighbours averaged along strain when the policy table is exported
    /// (1 = plain 1-NN).
    pub knn: usize,
    /// Episodes already learned (when resuming a checkpoint): numbering, and
    /// so the ε schedule, continue after them.
    pub done: u64,
    /// Fast moves ([`sma_policy::pulse`]): each action forces the wire to
    /// the chosen voltage's steady state, then holds it for the dwell, so
    /// the table learns what those moves do. `None`: plain holds of the
    /// plant's action period (the thesis' 15 s).
    pub fast: Option<sma_policy::pulse::Fast>,
}

impl Default for LearnConfig {
    fn default() -> Self {
        Self {
            algorithm: Algorithm::Sarsa,
            episodes: 1_000_000,
            max_actions: 30,
            tolerance: 0.0005,
            eta: 0.5,
            gamma: 0.9,
            schedule: Schedule::table_1(),
            seed: 1,
            goals: None,
            start: Start::Random,
            knn: 1,
            done: 0,
            fast: None,
        }
    }
}

/// One episode, for learning curves.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeRecord {
    /// Episode number, from 1.
    pub episode: u64,
    /// Goal strain, fraction.
    pub goal: f64,
    /// Actions taken.
    pub actions: u32,
    /// Whether the goal was reached.
    pub success: bool,
    /// ε used.
    pub epsilon: f64,
}

/// One action of a learning run, for logs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionRecord {
    /// Episode number, from 1.
    pub episode: u64,
    /// Step within the episode, from 1.
    pub step: u32,
    /// State cell before the action.
    pub state: usize,
    /// Goal strain, fraction.
    pub goal: f64,
    /// Action index.
    pub action: usize,
    /// Voltage applied, V.
    pub voltage_v: f64,
    /// Reward for the pursued goal.
    pub reward: f64,
    /// ε in force.
    pub epsilon: f64,
    /// Measurement after the action.
    pub observation: Observation,
}

/// What a learning run did.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnOutcome {
    /// Episodes run.
    pub episodes: u64,
    /// Episodes that reached their goal.
    pub successes: u64,
    /// Plant actions taken while learning.
    pub plant_actions: u64,
    /// Holds spent reaching initial states.
    pub reset_actions: u64,
    /// Q updates made (transitions × goal cells).
    pub updates: u64,
    /// Every episode.
    pub history: Vec<EpisodeRecord>,
    /// Whether the run stopped early because the observer asked.
    pub interrupted: bool,
}

/// Receives progress and may stop the run.
pub trait Observer {
    /// When an episode starts, after its initial state is reached.
    fn episode_start(&mut self, _episode: u64, _goal: f64, _observation: &Observation) {}
    /// After each action; return `false` to stop after this episode's
    /// current step.
    fn action(&mut self, _record: &ActionRecord) -> bool {
        true
    }
    /// After each episode; return `false` to stop.
    fn episode(&mut self, _record: &EpisodeRecord) -> bool {
        true
    }
}

/// An observer that does nothing.
pub struct Silent;
impl Observer for Silent {}

/// The second state dimension of an observation.
pub fn second_of(disc: &Discretisation, obs: &Observation) -> f64 {
    match disc.space {
        crate::space::Space::VoltageStrain => obs.voltage_v,
        crate::space::Space::TemperatureStrain => obs.temperature_c,
    }
}

/// Runs `cfg.episodes` episodes on `plant`, updating `table`.
pub fn learn<P: Plant>(
    plant: &mut P,
    table: &mut QTable,
    cfg: &LearnConfig,
    observer: &mut dyn Observer,
) -> Result<LearnOutcome, P::Error> {
    match learn_until(plant, table, cfg, observer) {
        (outcome, None) => Ok(outcome),
        (_, Some(e)) => Err(e),
    }
}

/// [`learn`], keeping the outcome of what was done before a plant error
/// (a device that failed, or a session stopped mid-episode): the outcome
/// (`interrupted` set if an error ended it; an episode cut short by the
/// error is not counted, its updates stay in the table) and that error. `table` holds what was learned either way.
pub fn learn_until<P: Plant>(
    plant: &mut P,
    table: &mut QTable,
    cfg: &LearnConfig,
    observer: &mut dyn Observer,
) -> (LearnOutcome, Option<P::Error>) {
    let mut out = LearnOutcome {
        episodes: 0,
        successes: 0,
        plant_actions: 0,
        reset_actions: 0,
        updates: 0,
        history: Vec::new(),
        interrupted: false,
    };
    let actions_before = plant.actions();
    let resets_before = plant.reset_actions();
    let error = learn_into(plant, table, cfg, observer, &mut out).err();
    if error.is_some() {
        out.interrupted = true;
    }
    out.plant_actions = plant.actions() - actions_before;
    out.reset_actions = plant.reset_actions() - resets_before;
    (out, error)
}

/// The reward of a transition to `strain` for every goal cell at once:
/// 1 for the goals within `tol_learn` of it, else 0, or −1 for all of them
/// when the strain left the wire's range.
fn goal_rewards(
    rewards: &mut [f32],
    goal_nodes: &[f64],
    strain: f64,
    tol_learn: f64,
    out_of_bounds: bool,
) {
    rewards
        .iter_mut()
        .for_each(|r| *r = if out_of_bounds { -1.0 } else { 0.0 });
    let first = goal_nodes.partition_point(|&g| g < strain - tol_learn);
    let last = goal_nodes.partition_point(|&g| g <= strain + tol_learn);
    rewards[first..last].iter_mut().for_each(|r| *r = 1.0);
}

/// One update's rule: its step size, the discount, and for Sarsa the next
/// action chosen (`Some(None)`: the episode ended); `None` for Q-learning.
struct Update {
    step: f32,
    gamma: f32,
    sarsa_next: Option<Option<usize>>,
}

/// The all-goals relabelled update of `(s, a)` after the transition to
/// `s2`: every goal cell learns from the same transition with its own
/// reward; the pursued goal `gc` bootstraps from the next action under
/// Sarsa, every other goal (and Q-learning) from the best one.
#[inline]
fn update_all_goals(
    table: &mut QTable,
    (s, a, s2): (usize, usize, usize),
    gc: usize,
    rule: &Update,
    rewards: &[f32],
    row: &mut [f32],
) {
    // The row's values first, in one pass of independent loads (they are a
    // stride apart in memory), then the updates.
    row.iter_mut()
        .enumerate()
        .for_each(|(g, q)| *q = table.get(s, a, g));
    for (g, (&r, &q)) in rewards.iter().zip(row.iter()).enumerate() {
        let terminal = r > 0.0;
        let bootstrap = match rule.sarsa_next {
            _ if terminal => 0.0,
            Some(next) if g == gc => next.map_or(table.value(s2, g), |a2| table.get(s2, a2, g)),
            _ => table.value(s2, g),
        };
        table.set(s, a, g, q + rule.step * (r + rule.gamma * bootstrap - q));
    }
}

fn learn_into<P: Plant>(
    plant: &mut P,
    table: &mut QTable,
    cfg: &LearnConfig,
    observer: &mut dyn Observer,
    out: &mut LearnOutcome,
) -> Result<(), P::Error> {
    // A resumed run draws from its own stream, so it is reproducible too.
    let mut rng = Rng::new(cfg.seed ^ cfg.done.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let disc = table.disc.clone();
    let (na, ng) = (disc.action_voltages_v.len(), disc.goal_nodes.len());
    let tol_learn = disc.learning_tolerance(cfg.tolerance);
    let (lo_bound, hi_bound) = plant.strain_range();
    let (gamma, eta) = (cfg.gamma as f32, cfg.eta as f32);
    let goal_range = (disc.goal_nodes[0], disc.goal_nodes[ng - 1]);
    let mut obs = plant.observe()?;
    let v_max = plant.max_voltage_v();
    let mut history = History::after_reach(true, obs.voltage_v);
    // The thermal state the fast moves start from (see sma_policy::pulse).
    let mut thermal_v = obs.voltage_v;
    let mut rewards = vec![0f32; ng];
    let mut row = vec![0f32; ng];
    'episodes: for episode in cfg.done + 1..=cfg.done + cfg.episodes {
        let epsilon = cfg.schedule.epsilon(episode);
        let goal = match &cfg.goals {
            Some(g) => g[((episode - 1) % g.len() as u64) as usize],
            None => rng.range(goal_range.0, goal_range.1),
        };
        let gc = crate::lookup::nearest(&disc.goal_nodes, goal);
        if cfg.start == Start::Random {
            let branch = if rng.below(2) == 0 {
                Branch::Heating
            } else {
                Branch::Cooling
            };
            let strain = rng.range(goal_range.0, goal_range.1);
            obs = plant.reach(branch, strain)?;
            history = History::after_reach(branch == Branch::Heating, obs.voltage_v);
            thermal_v = obs.voltage_v;
        }
        let choose = |table: &QTable, s: usize, rng: &mut Rng| {
            if rng.uniform() < epsilon {
                rng.below(na)
            } else {
                table.greedy(s, gc, rng)
            }
        };
        observer.episode_start(episode, goal, &obs);
        let mut s = disc.state_cell(obs.strain, second_of(&disc, &obs), &history);
        let mut record = EpisodeRecord {
            episode,
            goal,
            actions: 0,
            success: (obs.strain - goal).abs() <= cfg.tolerance,
            epsilon,
        };
        let mut a = choose(table, s, &mut rng);
        while !record.success && record.actions < cfg.max_actions {
            let voltage_v = disc.action_voltages_v[a];
            obs = match cfg.fast {
                None => plant.apply(voltage_v)?,
                Some(fast) => {
                    let mv = fast.plan(thermal_v, voltage_v, v_max);
                    let o = plant.apply_move(&mv, None)?;
                    thermal_v = mv.segments().fold(thermal_v, |p, (v, d)| {
                        sma_policy::pulse::relax(p, v, d, fast.tau_s)
                    });
                    o
                }
            };
            record.actions += 1;
            history.after_hold(voltage_v, v_max);
            let s2 = disc.state_cell(obs.strain, second_of(&disc, &obs), &history);
            let tries = &mut table.tries[s * na + a];
            *tries = tries.saturating_add(1);
            // Sample average for the first visits, then the constant η: the
            // first update replaces the optimistic initial value outright.
            let step = eta.max(1.0 / f32::from(*tries));
            record.success = (obs.strain - goal).abs() <= cfg.tolerance;
            let next = (!record.success).then(|| choose(table, s2, &mut rng));
            let out_of_bounds =
                obs.strain < lo_bound - tol_learn || obs.strain > hi_bound + tol_learn;
            goal_rewards(
                &mut rewards,
                &disc.goal_nodes,
                obs.strain,
                tol_learn,
                out_of_bounds,
            );
            let sarsa_next = (cfg.algorithm == Algorithm::Sarsa).then_some(next);
            let rule = Update {
                step,
                gamma,
                sarsa_next,
            };
            update_all_goals(table, (s, a, s2), gc, &rule, &rewards, &mut row);
            out.updates += ng as u64;
            let keep_going = observer.action(&ActionRecord {
                episode,
                step: record.actions,
                state: s,
                goal,
                action: a,
                voltage_v,
                reward: f64::from(rewards[gc]),
                epsilon,
                observation: obs,
            });
            s = s2;
            if let Some(a2) = next {
                a = a2;
            }
            if !keep_going {
                out.interrupted = true;
                out.history.push(record);
                out.episodes += 1;
                out.successes += u64::from(record.success);
                break 'episodes;
            }
        }
        out.history.push(record);
        out.episodes += 1;
        out.successes += u64::from(record.success);
        if !observer.episode(&record) {
            out.interrupted = true;
            break;
        }
    }
    Ok(())
}
