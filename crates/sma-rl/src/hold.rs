//! What the assemblies' controllers share: a table of hold voltages
//! learned from outcomes ([`HoldTable`]), and the settle of a case from its
//! samples ([`settled`]).
//!
//! A [`HoldTable`] holds, for each row (a class of move: its direction,
//! whether it reverses the last motion, where it starts, … as the
//! assembly defines them) and each goal node, the hold voltage whose
//! settled outcome is that goal. It is learned by **hindsight**: every
//! move, whatever goal it pursued, teaches its row that its voltage lands
//! where it landed (the two goal nodes bracketing the landing move toward
//! the voltage by `η`), as the Sarsa learner's all-goals relabelling
//! teaches every goal from one transition. The pair (`pair::control`)
//! holds its signed voltage per row; the platform (`platform::control`)
//! one wire's voltage, shared by its three wires.

/// A learned table of hold voltages (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HoldTable {
    /// Goal nodes, ascending (a fraction of the wire length).
    pub goals: Vec<f64>,
    /// The range the start cells divide, in the goals' unit.
    pub range: (f64, f64),
    /// The supply limit, V: a hold is within `±max_voltage_v`.
    pub max_voltage_v: f64,
    /// Holds, V: row after row, each of `goals.len()` nodes.
    pub holds: Vec<f32>,
}

impl HoldTable {
    /// A table of `rows` rows over `goals`, every row the straight line
    /// from `lo_v` at the bottom of `line` to `hi_v` at its top (a first
    /// guess the learning replaces).
    pub fn lines(
        goals: Vec<f64>,
        range: (f64, f64),
        max_voltage_v: f64,
        rows: usize,
        line: ((f64, f64), (f64, f64)),
    ) -> Self {
        let ((g0, lo_v), (g1, hi_v)) = line;
        let one: Vec<f32> = goals
            .iter()
            .map(|&g| {
                let x = ((g - g0) / (g1 - g0)).clamp(0.0, 1.0);
                (lo_v + x * (hi_v - lo_v)) as f32
            })
            .collect();
        let holds = (0..rows).flat_map(|_| one.iter().copied()).collect();
        Self {
            goals,
            range,
            max_voltage_v,
            holds,
        }
    }

    /// Goal nodes every `step` across `lo..=hi`.
    pub fn grid(lo: f64, hi: f64, step: f64) -> Vec<f64> {
        let n = ((hi - lo) / step).round() as usize + 1;
        (0..n)
            .map(|i| lo + (hi - lo) * i as f64 / (n - 1).max(1) as f64)
            .collect()
    }

    /// The table's size as an image would store it (`f32` holds and goal
    /// nodes), bytes.
    pub fn bytes(&self) -> usize {
        self.holds.len() * 4 + self.goals.len() * 4
    }

    /// Rows held.
    pub fn rows(&self) -> usize {
        self.holds.len() / self.goals.len().max(1)
    }

    /// Which of `cells` equal cells across [`range`](Self::range) `at` is in.
    pub fn cell(&self, at: f64, cells: usize) -> usize {
        let x = (at - self.range.0) / (self.range.1 - self.range.0);
        ((x * cells as f64).floor().max(0.0) as usize).min(cells - 1)
    }

    /// The bracketing node and the weight of the upper one.
    fn bracket(&self, g: f64) -> (usize, f64) {
        let n = self.goals.len();
        if n < 2 || g <= self.goals[0] {
            return (0, 0.0);
        }
        if g >= self.goals[n - 1] {
            return (n - 2, 1.0);
        }
        let k = self.goals.partition_point(|&x| x <= g) - 1;
        let w = (g - self.goals[k]) / (self.goals[k + 1] - self.goals[k]);
        (k, w)
    }

    /// The hold of row `row` for goal `g`, interpolated and within the
    /// supply, V.
    pub fn at(&self, row: usize, g: f64) -> f64 {
        let r = row * self.goals.len();
        if self.goals.len() < 2 {
            return f64::from(self.holds[r]);
        }
        let (k, w) = self.bracket(g);
        let (a, b) = (
            f64::from(self.holds[r + k]),
            f64::from(self.holds[r + k + 1]),
        );
        (a + w * (b - a)).clamp(-self.max_voltage_v, self.max_voltage_v)
    }

    /// Hindsight: a move of row `row` with hold `u` settled at `landed`;
    /// the nodes bracketing it move toward `u` by `eta`. A landing outside
    /// the goal nodes teaches nothing.
    pub fn teach_row(&mut self, row: usize, landed: f64, u: f64, eta: f64) {
        if self.goals.len() < 2
            || landed < self.goals[0]
            || landed > self.goals[self.goals.len() - 1]
        {
            return;
        }
        let r = row * self.goals.len();
        let (k, w) = self.bracket(landed);
        for (i, wi) in [(k, 1.0 - w), (k + 1, w)] {
            let h = &mut self.holds[r + i];
            *h += (eta * wi * (u - f64::from(*h))) as f32;
        }
    }
}

/// A case's outcome from its samples `(time, inside the tolerance)`, the
/// first at the case's start `t0`: whether it ended inside and stayed
/// there to the end, and the settle time (from `t0` to the first sample
/// of the last run inside; the whole case when it did not end inside), s.
pub fn settled(samples: &[(f64, bool)], t0: f64) -> (bool, f64) {
    let first_of_last_run = samples
        .iter()
        .rposition(|&(_, inside)| !inside)
        .map_or(0, |i| i + 1);
    let success = first_of_last_run < samples.len();
    let end_t = samples.last().map_or(t0, |p| p.0);
    let settle_s = if success {
        samples[first_of_last_run].0 - t0
    } else {
        end_t - t0
    };
    (success, settle_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_settle_is_the_start_of_the_last_run_inside() {
        let s = [
            (0.0, false),
            (1.0, true),
            (2.0, false),
            (3.0, true),
            (4.0, true),
        ];
        assert_eq!(settled(&s, 0.0), (true, 3.0));
        let s = [(0.0, true), (1.0, false)];
        assert_eq!(settled(&s, 0.0), (false, 1.0));
        assert_eq!(settled(&[(0.5, true)], 0.0), (true, 0.5));
    }

    #[test]
    fn a_row_is_taught_where_it_landed_and_no_other() {
        let mut t = HoldTable::lines(
            vec![0.0, 1.0, 2.0],
            (0.0, 2.0),
            3.0,
            2,
            ((0.0, 0.0), (2.0, 2.0)),
        );
        t.teach_row(1, 0.5, 2.5, 1.0);
        assert_eq!(t.at(0, 0.5), 0.5, "row 0 untouched");
        assert!((t.at(1, 0.0) - 1.25).abs() < 1e-6 && (t.at(1, 1.0) - 1.75).abs() < 1e-6);
        t.teach_row(1, 5.0, 0.0, 1.0);
        assert!(
            (t.at(1, 2.0) - 2.0).abs() < 1e-6,
            "outside the nodes: nothing"
        );
        assert_eq!(t.rows(), 2);
        assert_eq!(t.cell(1.9, 4), 3);
    }
}

/// The states of an assembly's samples while a session records them (the
/// time history of a log: every wire's temperature, stress and strain).
/// Off by default: a plant that is not recording keeps nothing.
#[derive(Debug, Clone, Default)]
pub struct Recorder<const N: usize> {
    states: Option<Vec<sma_model::assembly::AssemblyState<N>>>,
}

impl<const N: usize> Recorder<N> {
    /// Starts recording.
    pub fn start(&mut self) {
        self.states.get_or_insert_with(Vec::new);
    }

    /// Keeps `state`, if recording.
    pub fn push(&mut self, state: &sma_model::assembly::AssemblyState<N>) {
        if let Some(v) = self.states.as_mut() {
            v.push(*state);
        }
    }

    /// Drops what was kept and starts again from `state` (a case's start),
    /// if recording.
    pub fn restart(&mut self, state: &sma_model::assembly::AssemblyState<N>) {
        if let Some(v) = self.states.as_mut() {
            v.clear();
            v.push(*state);
        }
    }

    /// What was kept since the last restart; recording goes on.
    pub fn take(&mut self) -> Vec<sma_model::assembly::AssemblyState<N>> {
        self.states.as_mut().map(std::mem::take).unwrap_or_default()
    }
}
