//! The goals and initial strains of a session, inside what the wire
//! reaches.
//!
//! The default goal range (0.1–3.2 %, [`GOAL_RANGE`]) is the thesis' wire
//! under its 2.8 V supply. Another wire (a fitted one, a weaker supply, a
//! warmer coolant) may not reach all of it on both branches: heating from
//! full martensite stops at the steady state of the supply limit, cooling
//! from full austenite at the coolant temperature. A session asks its plant
//! ([`Plant::reachable_range`]) and keeps its goals and the random initial
//! strains of episodes and evaluation cases [`MARGIN`] inside what it
//! reaches ([`GoalRange`]); goals given explicitly must lie inside it
//! ([`GoalRange::check`]). The `sma` command and the Python module both go
//! through here.
//!
//! ```
//! use sma_rl::goals::GoalRange;
//! use sma_rl::space::GOAL_RANGE;
//!
//! // A wire that reaches 0.02–3.0 % on both branches.
//! let r = GoalRange::new(GOAL_RANGE, Some((0.0002, 0.030))).unwrap();
//! assert!(r.narrowed());
//! assert_eq!(r.range, (0.001, 0.030 - 0.0005));
//! assert!(r.check("goals", &[0.03]).is_ok()); // an explicit goal may use the margin
//! assert!(r.check("goals", &[0.031]).is_err());
//! ```

use crate::eval::{Case, random_cases};
use crate::plant::{Branch, Plant};
use crate::space::{Discretisation, GOAL_RANGE, Space};

/// How far the goals and random initial strains of a session stay inside
/// the ends of what the wire reaches, strain fraction (0.05 %, the default
/// tolerance): at the very end of a branch the strain barely moves with
/// temperature, so the last bit is slow to reach and easy to miss.
pub const MARGIN: f64 = 0.0005;

/// The goal range of a session: what was asked for, within what the plant
/// reaches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalRange {
    /// What was asked for, fractions: [`GOAL_RANGE`], or a policy's range.
    pub requested: (f64, f64),
    /// What the session uses, fractions: `requested` kept [`MARGIN`] inside
    /// `reachable` (a single strain if what is reached is narrower than
    /// twice the margin).
    pub range: (f64, f64),
    /// What the plant reaches on both branches, fractions; `None` for a
    /// plant that does not say (a device), which leaves `requested` as it is.
    pub reachable: Option<(f64, f64)>,
}

/// Why goals or strains were refused.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum GoalError {
    /// A strain the plant does not reach on both branches. The message
    /// names its position and value; the caller prefixes the flag or
    /// argument it came from.
    Unreachable {
        /// Which list it is in: `"goals"` or `"initial"`.
        list: &'static str,
        /// Its position in the list given, from 0.
        index: usize,
        /// The strain, fraction.
        value: f64,
        /// What the plant reaches, fractions.
        reachable: (f64, f64),
    },
    /// The plant reaches no strain on both branches: heating from full
    /// martensite to the steady state at the supply limit stays below the
    /// strain that cooling from full austenite leaves at the coolant
    /// temperature.
    Empty {
        /// Top of the heating branch, fraction.
        heating_top: f64,
        /// Bottom of the cooling branch, fraction.
        cooling_bottom: f64,
    },
}

fn pct(strain: f64) -> f64 {
    // Percent without binary noise (3.3, not 3.3000000000000003).
    (strain * 1e6).round() / 1e4
}

/// Where the limits come from, for messages.
/// Every key the steady state at the supply limit follows from (`T∞ +
/// V² / (R h π d L)`): a wire too long to heat (`[wire] length_m = 1`)
/// must be traceable to its key.
const LIMITS: &str = "between the coolant temperature and the steady state at the supply limit \
                      (config keys wire.ambient_c, supply.max_voltage_v, wire.resistance_ohm, \
                      wire.length_m, wire.diameter_m, wire.convection_w_per_m2_k)";

impl core::fmt::Display for GoalError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            GoalError::Unreachable {
                index,
                value,
                reachable,
                ..
            } => write!(
                f,
                "value {} ({} %) is outside what the wire reaches on both branches, \
                 {:.2}–{:.2} % {LIMITS}",
                index + 1,
                pct(*value),
                reachable.0 * 100.0,
                reachable.1 * 100.0
            ),
            GoalError::Empty {
                heating_top,
                cooling_bottom,
            } => write!(
                f,
                "the wire reaches no strain on both branches: heated from full martensite it \
                 stops at {:.2} %, cooled from full austenite it stays at {:.2} % or more, {LIMITS}",
                heating_top * 100.0,
                cooling_bottom * 100.0
            ),
        }
    }
}

impl std::error::Error for GoalError {}

impl GoalRange {
    /// `requested` kept [`MARGIN`] inside `reachable` (see the fields).
    /// An error only if `reachable` is empty (`low > high`).
    pub fn new(requested: (f64, f64), reachable: Option<(f64, f64)>) -> Result<Self, GoalError> {
        let range = match reachable {
            None => requested,
            Some((lo, hi)) if lo > hi => {
                return Err(GoalError::Empty {
                    heating_top: hi,
                    cooling_bottom: lo,
                });
            }
            Some((lo, hi)) => {
                let (a, b) = if hi - lo > 2.0 * MARGIN {
                    (lo + MARGIN, hi - MARGIN)
                } else {
                    let mid = 0.5 * (lo + hi);
                    (mid, mid)
                };
                (requested.0.max(a).min(b), requested.1.min(b).max(a))
            }
        };
        Ok(Self {
            requested,
            range,
            reachable,
        })
    }

    /// [`new`](Self::new) with what `plant` reaches.
    pub fn of_plant<P: Plant + ?Sized>(
        plant: &P,
        requested: (f64, f64),
    ) -> Result<Self, GoalError> {
        Self::new(requested, plant.reachable_range())
    }

    /// Whether the range is narrower than the one asked for.
    pub fn narrowed(&self) -> bool {
        self.range != self.requested
    }

    /// The range in percent, for reports and policy metadata.
    pub fn range_pct(&self) -> [f64; 2] {
        [pct(self.range.0), pct(self.range.1)]
    }

    /// What a narrowed range means, for a report (`what`: "goals",
    /// "cases"): `goals narrowed to 0.10–2.95 %: the wire does not reach
    /// 3.20 % on both branches (it reaches …)`; `None` if not narrowed.
    pub fn note(&self, what: &str) -> Option<String> {
        let reachable = self.reachable.filter(|_| self.narrowed())?;
        let mut missed = Vec::new();
        if self.range.0 > self.requested.0 {
            missed.push(format!("{:.2} %", self.requested.0 * 100.0));
        }
        if self.range.1 < self.requested.1 {
            missed.push(format!("{:.2} %", self.requested.1 * 100.0));
        }
        Some(format!(
            "{what} narrowed to {:.2}–{:.2} %: the wire does not reach {} on both branches; \
             it reaches {:.2}–{:.2} % {LIMITS}, less {} % at either end",
            self.range.0 * 100.0,
            self.range.1 * 100.0,
            missed.join(" or "),
            reachable.0 * 100.0,
            reachable.1 * 100.0,
            MARGIN * 100.0
        ))
    }

    /// Checks strains given explicitly (`list`: `"goals"`, `"initial"`)
    /// against what the plant reaches (without the margin: a goal at the
    /// very end is slow, not impossible); the first outside it is the error.
    /// Always `Ok` for a plant that does not say what it reaches.
    pub fn check(&self, list: &'static str, values: &[f64]) -> Result<(), GoalError> {
        let Some(reachable) = self.reachable else {
            return Ok(());
        };
        match values
            .iter()
            .position(|&v| !(v >= reachable.0 && v <= reachable.1))
        {
            Some(index) => Err(GoalError::Unreachable {
                list,
                index,
                value: values[index],
                reachable,
            }),
            None => Ok(()),
        }
    }

    /// The grids of a learning run ([`Discretisation::with_goal_range`]):
    /// goal nodes over this range, or exactly `goals`, which must be
    /// reached ([`check`](Self::check)).
    pub fn grids(
        &self,
        space: Space,
        v_max: f64,
        strain_range: (f64, f64),
        tolerance: f64,
        goals: Option<&[f64]>,
    ) -> Result<Discretisation, GoalError> {
        if let Some(g) = goals {
            self.check("goals", g)?;
        }
        Ok(Discretisation::with_goal_range(
            space,
            v_max,
            strain_range,
            tolerance,
            goals,
            self.range,
        ))
    }

    /// Evaluation cases: `n` random goals and initial strains in this range
    /// on `branches` ([`random_cases`]); a list of `goals` or `initial`
    /// strains replaces the drawn ones in turn; both lists give every
    /// combination instead ([`grid_cases`](crate::eval::grid_cases)). Lists
    /// are checked against what the plant reaches.
    pub fn cases(
        &self,
        n: usize,
        branches: &[Branch],
        seed: u64,
        goals: Option<&[f64]>,
        initial: Option<&[f64]>,
    ) -> Result<Vec<Case>, GoalError> {
        if let Some(g) = goals {
            self.check("goals", g)?;
        }
        if let Some(i) = initial {
            self.check("initial", i)?;
        }
        if let (Some(g), Some(i)) = (goals, initial) {
            return Ok(crate::eval::grid_cases(g, i, branches));
        }
        let mut c = random_cases(n, self.range, branches, seed);
        for (k, case) in c.iter_mut().enumerate() {
            if let Some(g) = goals {
                case.goal = g[k % g.len()];
            }
            if let Some(i) = initial {
                case.initial = i[k % i.len()];
            }
        }
        Ok(c)
    }
}

impl Default for GoalRange {
    /// [`GOAL_RANGE`], nothing known of the plant.
    fn default() -> Self {
        Self {
            requested: GOAL_RANGE,
            range: GOAL_RANGE,
            reachable: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_range_inside_what_is_reached_is_kept_and_an_empty_one_refused() {
        let r = GoalRange::new(GOAL_RANGE, Some((0.0, 0.033))).unwrap();
        assert!(!r.narrowed() && r.note("goals").is_none());
        assert_eq!(r.range, GOAL_RANGE);
        let r = GoalRange::new(GOAL_RANGE, Some((0.002, 0.0305))).unwrap();
        assert_eq!(r.range, (0.002 + MARGIN, 0.0305 - MARGIN));
        let note = r.note("goals").unwrap();
        assert!(note.starts_with("goals narrowed to 0.25–3.00 %"), "{note}");
        assert!(note.contains("0.10 % or 3.20 %"), "{note}");
        // Narrower than the margins: one strain, the middle.
        let r = GoalRange::new(GOAL_RANGE, Some((0.010, 0.0105))).unwrap();
        assert_eq!(r.range.0, r.range.1);
        assert!(r.range.0 > 0.010 && r.range.0 < 0.0105);
        let e = GoalRange::new(GOAL_RANGE, Some((0.02, 0.01))).unwrap_err();
        assert!(e.to_string().contains("no strain on both branches"), "{e}");
        // A wire too long to heat (`[wire] length_m = 1`, issue 22): the
        // message names every key the steady state follows from.
        for key in [
            "wire.length_m",
            "wire.resistance_ohm",
            "supply.max_voltage_v",
        ] {
            assert!(e.to_string().contains(key), "{key}: {e}");
        }
        // Nothing known: nothing changes, nothing is refused.
        let r = GoalRange::new(GOAL_RANGE, None).unwrap();
        assert!(!r.narrowed() && r.check("goals", &[1.0]).is_ok());
    }

    #[test]
    fn explicit_strains_outside_are_named_and_cases_stay_inside() {
        let r = GoalRange::new(GOAL_RANGE, Some((0.0, 0.025))).unwrap();
        let e = r.check("goals", &[0.01, 0.027]).unwrap_err();
        let text = e.to_string();
        assert!(text.starts_with("value 2 (2.7 %)"), "{text}");
        assert!(text.contains("0.00–2.50 %"), "{text}");
        let cases = r
            .cases(400, &[Branch::Heating, Branch::Cooling], 3, None, None)
            .unwrap();
        assert!(cases.iter().all(|c| {
            (r.range.0..=r.range.1).contains(&c.goal)
                && (r.range.0..=r.range.1).contains(&c.initial)
        }));
        assert!(matches!(
            r.cases(4, &[Branch::Heating], 3, None, Some(&[0.03])),
            Err(GoalError::Unreachable {
                list: "initial",
                ..
            })
        ));
    }
}
