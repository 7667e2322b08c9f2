//! What an assembly reports about its wires' loading: slack and overload.

use core::fmt;

/// Flags of an assembly's state, one bit per wire and kind (up to eight
/// wires): a wire *slack* (its solved force would be ≤ 0, so it carries
/// none and its length is set by the geometry), a wire *overloaded* (its
/// stress above its `mechanics.max_stress_mpa`), and the equilibrium
/// *unsolved* (the load needed a stress beyond twenty times the limit;
/// the force is held there). Slack is a condition to report (a controller
/// should not park a wire slack); overload and unsolved are faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Faults(u32);

impl Faults {
    /// Nothing to report.
    pub const NONE: Faults = Faults(0);
    /// The equilibrium needed a stress beyond twenty times a wire's limit.
    pub const UNSOLVED: Faults = Faults(1 << 16);
    /// The most wires the flags describe.
    pub const MAX_WIRES: usize = 8;

    /// Wire `wire` is slack.
    pub const fn slack(wire: usize) -> Faults {
        Faults(1 << (wire % Self::MAX_WIRES))
    }

    /// Wire `wire` is overloaded.
    pub const fn overload(wire: usize) -> Faults {
        Faults(1 << (8 + wire % Self::MAX_WIRES))
    }

    /// The raw bits: slack of wire `i` at bit `i`, overload at bit `8 + i`,
    /// unsolved at bit 16.
    pub const fn bits(self) -> u32 {
        self.0
    }

    /// Nothing set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// Every flag of `other` is set here.
    pub const fn contains(self, other: Faults) -> bool {
        self.0 & other.0 == other.0
    }

    /// The flags of both.
    #[must_use]
    pub const fn union(self, other: Faults) -> Faults {
        Faults(self.0 | other.0)
    }

    /// Whether a fault is set (an overload or an unsolved equilibrium; a
    /// slack wire is not a fault).
    pub const fn is_fault(self) -> bool {
        self.0 & !0xff != 0
    }

    /// Whether some wire is slack.
    pub const fn any_slack(self) -> bool {
        self.0 & 0xff != 0
    }
}

impl core::ops::BitOr for Faults {
    type Output = Faults;
    fn bitor(self, rhs: Faults) -> Faults {
        self.union(rhs)
    }
}

impl core::ops::BitOrAssign for Faults {
    fn bitor_assign(&mut self, rhs: Faults) {
        *self = self.union(rhs);
    }
}

impl fmt::Display for Faults {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_empty() {
            return f.write_str("none");
        }
        let mut first = true;
        let mut item = |f: &mut fmt::Formatter<'_>, what: &str, wire: Option<usize>| {
            let sep = if first { "" } else { ", " };
            first = false;
            match wire {
                Some(w) => write!(f, "{sep}wire {w} {what}"),
                None => write!(f, "{sep}{what}"),
            }
        };
        for w in 0..Self::MAX_WIRES {
            if self.contains(Self::overload(w)) {
                item(f, "overloaded", Some(w))?;
            }
            if self.contains(Self::slack(w)) {
                item(f, "slack", Some(w))?;
            }
        }
        if self.contains(Self::UNSOLVED) {
            item(f, "equilibrium unsolved", None)?;
        }
        Ok(())
    }
}
