//! The closed loop a policy runs on a wire, host and device alike: the
//! table looked up by [`Approach`] (reversal memory, brackets, corrections,
//! the cycle guard), each of the first [`TWIN_MOVES`](ClosedLoop::TWIN_MOVES)
//! moves of a goal given by the policy's model run beside the wire
//! ([`Twin`]) where that model can follow the wire. `no_std`, no allocator:
//! `sma_rl`'s `PolicyController` and a device's standalone `RunToGoal`
//! (`sma_daq::device`) are this code.

use crate::lookup::{Actions, Approach, History, Nodes, PolicyInput, PolicyRef};
use crate::twin::Twin;

/// The last move the twin gave: the strain it left, its aim, its direction.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Aimed {
    from: f64,
    aim: f64,
    heating: bool,
}

/// The closed loop of a policy on a wire ([module docs](self)).
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    approach: Approach,
    twin: Option<Twin>,
    tolerance: f64,
    /// Moves since the goal began.
    moves: u32,
    /// The voltage of the last move, V.
    last_v: Option<f64>,
    last_aim: Option<Aimed>,
    /// Consecutive twin moves that went less than [`CREEP`](Self::CREEP)
    /// of the way.
    creeps: u32,
}

impl ClosedLoop {
    /// Moves per goal given by the [`Twin`]; the table's [`Approach`] makes
    /// the rest (measured on the flexinol and dynalloy rigs: fewer cut off
    /// good approaches, more let a model that is wrong there run on).
    pub const TWIN_MOVES: u32 = 6;
    /// A twin move that goes less than this fraction of the way it aimed
    /// creeps.
    pub const CREEP: f64 = 0.5;
    /// Largest stretch of a creeping step.
    pub const STRETCH: f64 = 2.0;

    /// The loop with `twin` (`None`: the table's [`Approach`] alone).
    pub fn new(twin: Option<Twin>) -> Self {
        Self {
            approach: Approach::new(),
            twin,
            tolerance: 0.0005,
            moves: 0,
            last_v: None,
            last_aim: None,
            creeps: 0,
        }
    }

    /// Whether the policy's model runs beside the wire.
    pub fn has_twin(&self) -> bool {
        self.twin.is_some()
    }

    /// The twin, if any.
    pub fn twin(&self) -> Option<&Twin> {
        self.twin.as_ref()
    }

    /// A goal begins, within `tolerance` (fraction), the wire measured at
    /// `strain` after `history`. `chained`: the wire was moved by nobody
    /// but this loop since its last move, so what it knows of the wire's
    /// state (reversal points, the twin's model) stays valid; otherwise the
    /// reversal memory restarts and the twin is placed on the major branch
    /// of the history's direction at `strain`. The offset of the twin
    /// carries over either way.
    pub fn begin(&mut self, chained: bool, tolerance: f64, strain: f64, history: &History) {
        if !chained {
            self.approach.forget();
        }
        self.approach.begin(tolerance);
        self.tolerance = tolerance;
        if let Some(twin) = self.twin.as_mut() {
            if chained && twin.is_anchored() {
                // The last goal's last move, measured now.
                twin.observe(strain);
            } else {
                twin.reach(history.heating, strain);
            }
        }
        self.last_v = None;
        self.moves = 0;
        self.last_aim = None;
        self.creeps = 0;
    }

    /// The voltage of the next move for the measured `input` (its `goal`
    /// is the goal), after `history`, under a supply of `v_max`.
    pub fn act<G: Nodes, T: Actions>(
        &mut self,
        table: &PolicyRef<'_, G, T>,
        input: &PolicyInput,
        history: &History,
        v_max: f64,
    ) -> f64 {
        self.moves += 1;
        let hint = self.twin_hint(input.strain, input.goal, v_max);
        let v = self
            .approach
            .voltage_with_hint(table, input, history, v_max, hint);
        if let Some(twin) = self.twin.as_mut() {
            twin.applied(v);
        }
        self.last_v = Some(v);
        v
    }

    /// The twin's move from `strain` towards `goal`, if it gives one.
    fn twin_hint(&mut self, strain: f64, goal: f64, v_max: f64) -> Option<f64> {
        let twin = self.twin.as_mut()?;
        twin.observe(strain);
        // A model that has not brought the wire to the goal in this many
        // moves does not describe it here: the table's approach, on all
        // that was measured, takes over.
        if self.moves > Self::TWIN_MOVES {
            return None;
        }
        // Aim a little short, as the table's moves do: an undershoot is
        // continued cheaply, an overshoot costs a reversal.
        let short = Approach::AIM * self.tolerance;
        let heating = strain < goal;
        let aim = if heating { goal - short } else { goal + short };
        let mut v = twin.voltage_for(aim)?;
        // Creeping: a second move in a row of this direction that went less
        // than CREEP of the way the model said (the wire is less steep here
        // than its model, and each move creeps a hundredth of a per cent):
        // stretch the step by what it went, at most STRETCH times.
        if let Some(last) = self.last_aim {
            let went = (strain - last.from) / (last.aim - last.from);
            let creeping = last.heating == heating && went > 0.0 && went < Self::CREEP;
            if creeping && self.creeps >= 1 {
                let last_v = self.last_v.unwrap_or(0.0);
                let step = v * v - last_v * last_v;
                v = libm::sqrt(
                    (last_v * last_v + step / went.max(1.0 / Self::STRETCH))
                        .clamp(0.0, v_max * v_max),
                );
            }
            self.creeps = if creeping { self.creeps + 1 } else { 0 };
        }
        self.last_aim = Some(Aimed {
            from: strain,
            aim,
            heating,
        });
        Some(v)
    }
}
