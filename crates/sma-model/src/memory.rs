//! Reversal memory: the stack of alternating temperature extrema that gives
//! both hysteresis models their return-point memory and wiping-out property.
//!
//! # How it works
//!
//! Entry 0 is the *anchor*, the start of the outermost branch, which runs
//! toward saturation (full austenite when heating, full martensite when
//! cooling). A fresh model anchors at `(-∞, 0)` (full martensite, heating) or
//! `(+∞, 1)` (full austenite, cooling). Every later entry is a reversal
//! point, where the temperature changed direction. The current branch starts
//! at the top entry and runs toward the entry below it, its *closing point*.
//!
//! - **Reversal**: when the temperature changes direction, the current point
//!   is pushed and becomes the start of the new branch; the old start becomes
//!   its closing point.
//! - **Return-point memory**: when a branch reaches its closing point, the
//!   inner loop is closed: both points are popped, and the motion continues on
//!   the branch that the closing point was on.
//! - **Wiping out**: a move that goes past several closing points pops each
//!   loop it passes, in one update.
//!
//! # When the memory is full
//!
//! The capacity `CAP` (at least 2) is fixed so that the model needs no
//! allocator. When a reversal arrives and all `CAP` entries are in use, the
//! *oldest* entry (the anchor) is forgotten, the next one becomes the anchor,
//! and [`ReversalMemory::forgotten`] counts it. Every inner loop still closes
//! exactly. Only the outermost remembered branch has lost its closing point:
//! if the history later unwinds down to the new anchor, the model restarts
//! there, from the current point toward saturation. Strain therefore stays
//! continuous, bounded by the major loop and monotone along every branch even
//! after the memory overflowed; what is lost is the return to the forgotten,
//! outermost reversal points.

use crate::error::ParamError;

/// Direction of temperature motion along a branch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum Direction {
    /// Temperature rising: martensite transforms to austenite, the wire shortens.
    Heating,
    /// Temperature falling: austenite transforms back to martensite.
    Cooling,
}

impl Direction {
    /// The other direction.
    pub const fn reversed(self) -> Self {
        match self {
            Direction::Heating => Direction::Cooling,
            Direction::Cooling => Direction::Heating,
        }
    }
}

/// A point of the (temperature, phase fraction) history.
pub trait HistoryPoint: Copy {
    /// Temperature of the point, °C. May be ±∞ for a saturated anchor.
    fn temperature_c(&self) -> f64;

    /// Checks a point that did not come from the model (a deserialized
    /// state); the error names the refused field. The default refuses a
    /// NaN temperature; a model's points override it to check what else
    /// they store (phase fractions in 0–1).
    fn validate(&self) -> Result<(), ParamError> {
        temperature(self.temperature_c())
    }
}

/// Checks the temperature of a history point: any number, ±∞ included
/// (the temperature of a saturated anchor), but not NaN.
pub(crate) fn temperature(temperature_c: f64) -> Result<(), ParamError> {
    if temperature_c.is_nan() {
        return Err(ParamError::new(
            "temperature_c",
            temperature_c,
            "must be a number (±∞ only for a saturated anchor)",
        ));
    }
    Ok(())
}

/// Bounded stack of reversal points, generic over what each model stores
/// with a point. See the [module docs](self) for the rules.
///
/// Deserializing checks the state (a length within `1..=CAP`, every point
/// [valid](HistoryPoint::validate)) and refuses one that is not, so that a
/// crafted or damaged state is an error, never an out-of-bounds index later.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(bound(serialize = "P: serde::Serialize")))]
pub struct ReversalMemory<P, const CAP: usize> {
    #[cfg_attr(feature = "serde", serde(with = "serde_array"))]
    points: [P; CAP],
    len: usize,
    direction: Direction,
    stale_anchor: bool,
    current: P,
    forgotten: u64,
}

impl<P: HistoryPoint, const CAP: usize> ReversalMemory<P, CAP> {
    const CAP_AT_LEAST_TWO: () = assert!(CAP >= 2, "reversal memory needs CAP >= 2");

    /// A memory whose outermost branch starts at `anchor` and runs in
    /// `direction`, currently at `current`.
    pub fn new(anchor: P, direction: Direction, current: P) -> Self {
        let () = Self::CAP_AT_LEAST_TWO;
        Self {
            points: [anchor; CAP],
            len: 1,
            direction,
            stale_anchor: false,
            current,
            forgotten: 0,
        }
    }

    /// Forgets all history: as [`new`](Self::new), keeping the count of
    /// forgotten points.
    pub fn reset(&mut self, anchor: P, direction: Direction, current: P) {
        self.points[0] = anchor;
        self.len = 1;
        self.direction = direction;
        self.stale_anchor = false;
        self.current = current;
    }

    /// Prepares a move of the temperature to `temperature_c`: records a
    /// reversal if the direction changes, then closes every loop whose closing
    /// point the move reaches or passes (return-point memory, wiping out).
    ///
    /// Returns the direction of the move, or `None` if the temperature does not
    /// change. Afterwards [`start`](Self::start), [`target`](Self::target)
    /// and [`direction`](Self::direction) describe the branch on which the new
    /// temperature lies; the caller evaluates it and stores the result with
    /// [`set_current`](Self::set_current).
    pub fn prepare_move(&mut self, temperature_c: f64) -> Option<Direction> {
        let t = self.current.temperature_c();
        let direction = if temperature_c > t {
            Direction::Heating
        } else if temperature_c < t {
            Direction::Cooling
        } else {
            return None;
        };
        if direction != self.direction {
            self.push(self.current);
            self.direction = direction;
        }
        while self.len >= 2 {
            let closing = self.points[self.len - 2];
            let tc = closing.temperature_c();
            let reached = match direction {
                Direction::Heating => temperature_c >= tc,
                Direction::Cooling => temperature_c <= tc,
            };
            if !reached {
                break;
            }
            self.len -= 2;
            self.current = closing;
            if self.len == 0 || self.stale_anchor && self.len == 1 {
                // Either the anchor itself was passed, or the branch below was
                // forgotten: restart the outermost branch at the closing point.
                self.points[0] = closing;
                self.len = 1;
                self.stale_anchor = false;
            }
        }
        Some(direction)
    }

    fn push(&mut self, point: P) {
        if self.len == CAP {
            self.points.copy_within(1..CAP, 0);
            self.len -= 1;
            self.stale_anchor = true;
            // Saturating: a restored state may carry any count.
            self.forgotten = self.forgotten.saturating_add(1);
        }
        self.points[self.len] = point;
        self.len += 1;
    }

    /// Start of the current branch (the latest remembered reversal, or the anchor).
    pub fn start(&self) -> &P {
        &self.points[self.len - 1]
    }

    /// Closing point of the current branch, or `None` if the branch runs to
    /// saturation.
    pub fn target(&self) -> Option<&P> {
        (self.len >= 2).then(|| &self.points[self.len - 2])
    }

    /// Direction of the current branch.
    pub fn direction(&self) -> Direction {
        self.direction
    }

    /// The current point.
    pub fn current(&self) -> &P {
        &self.current
    }

    /// Stores the point reached by the last move.
    pub fn set_current(&mut self, point: P) {
        self.current = point;
    }

    /// Remembered points, anchor first.
    pub fn points(&self) -> &[P] {
        &self.points[..self.len]
    }

    /// Number of remembered points, anchor included (at most `CAP`).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: the anchor is always remembered.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// How many reversal points were forgotten because the memory was full.
    pub fn forgotten(&self) -> u64 {
        self.forgotten
    }

    /// The fixed capacity `CAP`.
    pub const fn capacity(&self) -> usize {
        CAP
    }
}

/// Why a deserialized [`ReversalMemory`] was refused.
#[cfg(feature = "serde")]
enum Invalid {
    /// A length outside `1..=cap`.
    Len { len: usize, cap: usize },
    /// The point at `index` (`None`: the current point) is not valid.
    Point {
        index: Option<usize>,
        error: ParamError,
    },
}

#[cfg(feature = "serde")]
impl core::fmt::Display for Invalid {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Invalid::Len { len, cap } => write!(
                f,
                "reversal memory: length {len} is not within 1..={cap} (its capacity)"
            ),
            Invalid::Point {
                index: Some(i),
                error,
            } => write!(f, "reversal memory: point {i}: {error}"),
            Invalid::Point { index: None, error } => {
                write!(f, "reversal memory: current point: {error}")
            }
        }
    }
}

#[cfg(feature = "serde")]
impl<P: HistoryPoint, const CAP: usize> ReversalMemory<P, CAP> {
    /// The checks of deserialization: what every method relies on.
    fn check(&self) -> Result<(), Invalid> {
        if !(1..=CAP).contains(&self.len) {
            return Err(Invalid::Len {
                len: self.len,
                cap: CAP,
            });
        }
        // Slots beyond `len` are never read, but they are copies of points
        // the model stored, so a state it wrote has them valid too.
        for (i, p) in self.points.iter().enumerate() {
            p.validate().map_err(|error| Invalid::Point {
                index: Some(i),
                error,
            })?;
        }
        self.current
            .validate()
            .map_err(|error| Invalid::Point { index: None, error })
    }
}

#[cfg(feature = "serde")]
impl<'de, P, const CAP: usize> serde::Deserialize<'de> for ReversalMemory<P, CAP>
where
    P: HistoryPoint + serde::Deserialize<'de>,
{
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        /// The serialized form: the fields of [`ReversalMemory`], in order.
        #[derive(serde::Deserialize)]
        #[serde(rename = "ReversalMemory")]
        #[serde(bound(deserialize = "P: serde::Deserialize<'de> + Copy"))]
        struct Repr<P, const CAP: usize> {
            #[serde(with = "serde_array")]
            points: [P; CAP],
            len: usize,
            direction: Direction,
            stale_anchor: bool,
            current: P,
            forgotten: u64,
        }
        let r = Repr::<P, CAP>::deserialize(d)?;
        let m = Self {
            points: r.points,
            len: r.len,
            direction: r.direction,
            stale_anchor: r.stale_anchor,
            current: r.current,
            forgotten: r.forgotten,
        };
        m.check().map_err(serde::de::Error::custom)?;
        Ok(m)
    }
}

#[cfg(feature = "serde")]
mod serde_array {
    //! serde for `[P; CAP]` with a const-generic `CAP` (serde's own impls stop at 32).
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer, P: Serialize, const N: usize>(
        a: &[P; N],
        s: S,
    ) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(N)?;
        for p in a {
            t.serialize_element(p)?;
        }
        t.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>, P: Deserialize<'de> + Copy, const N: usize>(
        d: D,
    ) -> Result<[P; N], D::Error> {
        struct V<P, const N: usize>(core::marker::PhantomData<P>);
        impl<'de, P: Deserialize<'de> + Copy, const N: usize> Visitor<'de> for V<P, N> {
            type Value = [P; N];
            fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                write!(f, "an array of {N} points")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[P; N], A::Error> {
                let first: P = seq
                    .next_element()?
                    .ok_or_else(|| A::Error::invalid_length(0, &self))?;
                let mut out = [first; N];
                for (i, slot) in out.iter_mut().enumerate().skip(1) {
                    *slot = seq
                        .next_element()?
                        .ok_or_else(|| A::Error::invalid_length(i, &self))?;
                }
                Ok(out)
            }
        }
        d.deserialize_tuple(N, V::<P, N>(core::marker::PhantomData))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, Copy, PartialEq)]
    struct T(f64);
    impl HistoryPoint for T {
        fn temperature_c(&self) -> f64 {
            self.0
        }
    }

    fn temps<const C: usize>(m: &ReversalMemory<T, C>) -> Vec<f64> {
        m.points().iter().map(|p| p.0).collect()
    }

    fn step<const C: usize>(m: &mut ReversalMemory<T, C>, t: f64) {
        m.prepare_move(t);
        m.set_current(T(t));
    }

    #[test]
    fn reversals_push_and_closing_pops() {
        let mut m = ReversalMemory::<T, 8>::new(T(f64::NEG_INFINITY), Direction::Heating, T(20.0));
        step(&mut m, 70.0);
        step(&mut m, 50.0); // reversal at 70
        step(&mut m, 60.0); // reversal at 50
        assert_eq!(temps(&m), [f64::NEG_INFINITY, 70.0, 50.0]);
        step(&mut m, 75.0); // passes 70: closes the 70/50 loop
        assert_eq!(temps(&m), [f64::NEG_INFINITY]);
        assert_eq!(m.direction(), Direction::Heating);
    }

    #[test]
    fn full_memory_forgets_the_oldest_and_reanchors() {
        let mut m = ReversalMemory::<T, 3>::new(T(f64::NEG_INFINITY), Direction::Heating, T(20.0));
        step(&mut m, 80.0);
        step(&mut m, 30.0); // [-inf, 80]
        step(&mut m, 70.0); // [-inf, 80, 30]
        step(&mut m, 40.0); // full: anchor forgotten -> [80, 30, 70]
        assert_eq!(temps(&m), [80.0, 30.0, 70.0]);
        assert_eq!(m.forgotten(), 1);
        // Reversal at 40 on a full memory forgets 80 as well -> [30, 70, 40];
        // passing 70 closes the 40/70 loop, and the forgotten branch below 30
        // makes the model restart at 70, toward saturation.
        step(&mut m, 75.0);
        assert_eq!(m.forgotten(), 2);
        assert_eq!(temps(&m), [70.0]);
        assert_eq!(m.direction(), Direction::Heating);
        assert!(m.target().is_none());
    }
}
