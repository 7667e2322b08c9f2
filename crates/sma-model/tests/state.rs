//! Deserialized states: every state the model writes reads back to the same
//! model, and a crafted or damaged one is refused with an error naming what
//! is wrong, never accepted into a model that panics later (an out-of-bounds
//! length, a NaN, a phase fraction beyond 0–1, invalid parameters).
//!
//! The states are in postcard, the format sma-py pickles them in. Crafted
//! states are written through mirrors of the private fields, in the same
//! order, so that each test changes exactly one value.
#![cfg(feature = "serde")]

use proptest::prelude::*;
use serde::Serialize;
use sma_model::preisach::PreisachPoint;
use sma_model::tanh::TanhPoint;
use sma_model::{
    Direction, Hysteresis, PhysicsParams, ReversalMemory, TanhHysteresis, TanhParams, ThermalModel,
    Wire, WireParams,
};

const CAP: usize = 4;
type Tanh = TanhHysteresis<CAP>;

/// The fields of `ReversalMemory`, in order.
#[derive(Serialize, Clone)]
struct MemoryMirror<P> {
    points: [P; CAP],
    len: usize,
    direction: Direction,
    stale_anchor: bool,
    current: P,
    forgotten: u64,
}

/// The fields of `TanhHysteresis`, in order.
#[derive(Serialize, Clone)]
struct TanhMirror {
    params: TanhParams,
    odds_ratio: f64,
    memory: MemoryMirror<TanhPoint>,
}

/// The fields of `Wire`, in order.
#[derive(Serialize, Clone)]
struct WireMirror {
    params: WireParams,
    physics: PhysicsParams,
    thermal: ThermalModel,
    hysteresis: TanhMirror,
    temperature_c: f64,
    phase_slope_per_c: f64,
    time_s: f64,
    voltage_v: f64,
}

fn point(temperature_c: f64, fraction: f64) -> TanhPoint {
    TanhPoint {
        temperature_c,
        fraction,
        heating: fraction,
        cooling: fraction,
    }
}

/// A state like one the model writes: anchored in full martensite, one
/// reversal at 62 °C, now at 50 °C.
fn tanh_mirror() -> TanhMirror {
    let p = TanhParams::default();
    let anchor = point(f64::NEG_INFINITY, 0.0);
    let reversal = point(62.0, 0.6);
    TanhMirror {
        params: p,
        odds_ratio: (2.0 * p.a_h_per_c * (p.ct_r_c - p.ct_l_c)).exp(),
        memory: MemoryMirror {
            points: [anchor, reversal, anchor, anchor],
            len: 2,
            direction: Direction::Cooling,
            stale_anchor: false,
            current: point(50.0, 0.5),
            forgotten: 0,
        },
    }
}

fn wire_mirror() -> WireMirror {
    let params = WireParams::default();
    WireMirror {
        params,
        physics: PhysicsParams::IDEAL,
        thermal: params.thermal(),
        hysteresis: tanh_mirror(),
        temperature_c: 50.0,
        phase_slope_per_c: 0.0,
        time_s: 30.0,
        voltage_v: 1.5,
    }
}

fn bytes<T: Serialize>(v: &T) -> Vec<u8> {
    postcard::to_allocvec(v).expect("serializes")
}

/// `state` cut short at `at`, or with the byte there changed to `byte`.
fn damaged(mut state: Vec<u8>, at: prop::sample::Index, byte: u8, cut: bool) -> Vec<u8> {
    let i = at.index(state.len());
    if cut {
        state.truncate(i);
    } else {
        state[i] = byte;
    }
    state
}

fn refused<T: serde::de::DeserializeOwned>(state: &[u8]) -> String {
    match postcard::from_bytes::<T>(state) {
        Ok(_) => panic!("a crafted state was accepted"),
        Err(e) => e.to_string(),
    }
}

/// postcard's errors drop serde's custom messages (it has no allocator);
/// TOML's keep them and write NaN and ±∞, so the messages are checked
/// through the same values there.
fn refused_toml<T: serde::de::DeserializeOwned, S: Serialize>(state: &S) -> String {
    let text = toml::to_string(state).expect("toml");
    match toml::from_str::<T>(&text) {
        Ok(_) => panic!("a crafted state was accepted: {text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn the_mirrors_are_the_format() {
    // Sanity for every test below: the untouched mirror reads back, and
    // writing the model again gives the same bytes.
    let m = tanh_mirror();
    let h: Tanh = postcard::from_bytes(&bytes(&m)).expect("a valid state");
    assert_eq!(bytes(&h), bytes(&m));
    assert_eq!(h.memory().len(), 2);
    assert_eq!(h.temperature_c(), 50.0);
    let w: Wire<Tanh> = postcard::from_bytes(&bytes(&wire_mirror())).expect("a valid state");
    assert_eq!(bytes(&w), bytes(&wire_mirror()));
}

#[test]
fn a_length_outside_the_capacity_is_refused() {
    for len in [0, CAP + 1, 1 << 40, usize::MAX] {
        let mut m = tanh_mirror();
        m.memory.len = len;
        refused::<Tanh>(&bytes(&m));
    }
    // With the message that says why.
    let mut m = tanh_mirror().memory;
    m.len = 5;
    let e = refused_toml::<ReversalMemory<TanhPoint, CAP>, _>(&m);
    assert!(e.contains("length 5 is not within 1..=4"), "{e}");
    // The full capacity is a length like any other.
    let mut m = tanh_mirror();
    m.memory.len = CAP;
    let mut h: Tanh = postcard::from_bytes(&bytes(&m)).expect("a full memory");
    h.update(70.0);
}

#[test]
fn nan_and_fractions_beyond_0_1_are_refused() {
    type Edit = fn(&mut MemoryMirror<TanhPoint>);
    let edits: [(Edit, &str); 7] = [
        (
            |m| m.points[1].temperature_c = f64::NAN,
            "point 1: `temperature_c`",
        ),
        (|m| m.points[0].fraction = 1.5, "point 0: `fraction`"),
        (|m| m.points[3].heating = -0.1, "point 3: `heating`"),
        (|m| m.points[1].cooling = f64::NAN, "point 1: `cooling`"),
        (
            |m| m.current.temperature_c = f64::NAN,
            "current point: `temperature_c`",
        ),
        (
            |m| m.current.fraction = f64::INFINITY,
            "current point: `fraction`",
        ),
        (
            |m| m.current.fraction = f64::NAN,
            "current point: `fraction`",
        ),
    ];
    for (edit, says) in edits {
        let mut m = tanh_mirror();
        edit(&mut m.memory);
        refused::<Tanh>(&bytes(&m));
        let e = refused_toml::<ReversalMemory<TanhPoint, CAP>, _>(&m.memory);
        assert!(e.contains(says), "{e} does not say {says}");
    }
    // ±∞ is the temperature of a saturated anchor, and allowed.
    let mut m = tanh_mirror();
    m.memory.points[0] = point(f64::INFINITY, 1.0);
    postcard::from_bytes::<Tanh>(&bytes(&m)).expect("an austenite anchor");
}

#[test]
fn a_preisach_point_is_checked_too() {
    let anchor = PreisachPoint {
        temperature_c: f64::NEG_INFINITY,
        fraction: 0.0,
    };
    let m = MemoryMirror {
        points: [anchor; CAP],
        len: 1,
        direction: Direction::Heating,
        stale_anchor: false,
        current: PreisachPoint {
            temperature_c: 21.0,
            fraction: 0.0,
        },
        forgotten: 0,
    };
    postcard::from_bytes::<ReversalMemory<PreisachPoint, CAP>>(&bytes(&m)).expect("valid");
    let mut bad = m.clone();
    bad.current.fraction = 2.0;
    let e = refused_toml::<ReversalMemory<PreisachPoint, CAP>, _>(&bad);
    assert!(e.contains("current point: `fraction` = 2"), "{e}");
    let mut bad = m;
    bad.points[2].temperature_c = f64::NAN;
    refused::<ReversalMemory<PreisachPoint, CAP>>(&bytes(&bad));
}

#[test]
fn invalid_parameters_are_refused_and_the_cache_recomputed() {
    let mut m = tanh_mirror();
    m.params.h = -0.033;
    let e = refused_toml::<Tanh, _>(&m);
    assert!(e.contains("tanh.h"), "{e}");
    let mut m = tanh_mirror();
    m.params.ct_r_c = m.params.ct_l_c - 1.0;
    refused::<Tanh>(&bytes(&m));
    // The odds ratio is a cache of the parameters: a wrong one is replaced.
    let good: Tanh = postcard::from_bytes(&bytes(&tanh_mirror())).expect("valid");
    let mut m = tanh_mirror();
    m.odds_ratio = f64::NAN;
    let mut h: Tanh = postcard::from_bytes(&bytes(&m)).expect("the cache is not trusted");
    assert_eq!(h, good);
    assert!(h.update(55.0).is_finite());
}

#[test]
fn a_wire_state_is_checked() {
    type Edit = fn(&mut WireMirror);
    let edits: [(Edit, &str); 6] = [
        (|w| w.params.length_m = 0.0, "wire.length_m"),
        (
            |w| w.physics.ambient_drift_period_s = -1.0,
            "physics.ambient_drift_period_s",
        ),
        (|w| w.temperature_c = f64::NAN, "temperature_c"),
        (|w| w.time_s = f64::INFINITY, "time_s"),
        (|w| w.voltage_v = f64::NAN, "voltage_v"),
        (|w| w.hysteresis.memory.len = 9, "length 9"),
    ];
    for (edit, says) in edits {
        let mut w = wire_mirror();
        edit(&mut w);
        refused::<Wire<Tanh>>(&bytes(&w));
        let e = refused_toml::<Wire<Tanh>, _>(&w);
        assert!(e.contains(says), "{e} does not say {says}");
    }
    // The thermal constants are derived from the parameters: recomputed.
    let mut w = wire_mirror();
    w.thermal.resistance_ohm = f64::NAN;
    let wire: Wire<Tanh> = postcard::from_bytes(&bytes(&w)).expect("recomputed");
    assert_eq!(*wire.thermal(), WireParams::default().thermal());
}

#[test]
fn a_count_of_forgotten_points_at_its_limit_saturates() {
    let mut m = tanh_mirror();
    m.memory.len = CAP;
    m.memory.points = [
        point(f64::NEG_INFINITY, 0.0),
        point(80.0, 0.9),
        point(30.0, 0.2),
        point(70.0, 0.6),
    ];
    m.memory.direction = Direction::Heating;
    m.memory.current = point(65.0, 0.55);
    m.memory.forgotten = u64::MAX;
    let mut h: Tanh = postcard::from_bytes(&bytes(&m)).expect("valid");
    h.update(40.0); // a reversal on a full memory forgets the anchor
    assert_eq!(h.forgotten_reversals(), u64::MAX);
}

/// Temperatures a rig reaches.
fn history() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(0.0..130.0f64, 0..40)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// What the model writes reads back to the same model, which goes on
    /// exactly as the original.
    #[test]
    fn states_the_model_writes_read_back(austenite: bool, past in history(), future in history()) {
        let p = WireParams::default();
        let mut h = Tanh::new(TanhParams::default(), 21.0);
        if austenite {
            h.reset_austenite(90.0);
        }
        let mut wire = Wire::new(p, h).expect("valid");
        for &t in &past {
            wire.hold(wire.thermal().voltage_for_steady_state(t).unwrap_or(0.0), 5.0).expect("hold");
        }
        let mut back: Wire<Tanh> = postcard::from_bytes(&bytes(&wire)).expect("reads back");
        prop_assert_eq!(&back, &wire);
        for &t in &future {
            let v = wire.thermal().voltage_for_steady_state(t).unwrap_or(0.0);
            prop_assert_eq!(back.hold(v, 5.0).expect("hold"), wire.hold(v, 5.0).expect("hold"));
        }
    }

    /// Any damage to a state (one byte changed, or the state cut short)
    /// is refused or gives a model that keeps its invariants: no panic,
    /// a length within the capacity, strain within the major loop.
    #[test]
    fn damaged_states_never_make_a_panicking_model(
        past in history(),
        at in any::<prop::sample::Index>(),
        byte in any::<u8>(),
        cut in any::<bool>(),
        future in history(),
    ) {
        let mut h = Tanh::new(TanhParams::default(), 21.0);
        for &t in &past {
            h.update(t);
        }
        let state = damaged(bytes(&h), at, byte, cut);
        if let Ok(mut h) = postcard::from_bytes::<Tanh>(&state) {
            prop_assert!((1..=CAP).contains(&h.memory().len()));
            for &t in &future {
                let s = h.update(t);
                let (lo, hi) = (h.major_heating_strain(t), h.major_cooling_strain(t));
                // Rounding is relative: a damaged `h` may make strains huge.
                let tol = 1e-12 * lo.abs().max(hi.abs()).max(1.0);
                prop_assert!(s >= lo - tol && s <= hi + tol, "strain {} outside [{}, {}]", s, lo, hi);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// The same for a whole wire (what `pickle` in sma-py reads back): a
    /// damaged state is refused, or every hold afterwards either refuses its
    /// input or gives a finite state with a phase fraction within 0–1.
    #[test]
    fn damaged_wire_states_never_make_a_panicking_wire(
        past in history(),
        at in any::<prop::sample::Index>(),
        byte in any::<u8>(),
        cut in any::<bool>(),
        future in history(),
    ) {
        let mut wire = Wire::new(WireParams::default(), Tanh::new(TanhParams::default(), 21.0))
            .expect("valid");
        for &t in &past {
            wire.hold(wire.thermal().voltage_for_steady_state(t).unwrap_or(0.0), 5.0).expect("hold");
        }
        let state = damaged(bytes(&wire), at, byte, cut);
        if let Ok(mut wire) = postcard::from_bytes::<Wire<Tanh>>(&state) {
            for &t in &future {
                let v = wire.thermal().voltage_for_steady_state(t).unwrap_or(0.0);
                if let Ok(s) = wire.hold(v, 5.0) {
                    prop_assert!(s.temperature_c.is_finite() && s.strain.is_finite(), "{:?}", s);
                    prop_assert!((0.0..=1.0).contains(&s.phase_fraction), "{:?}", s);
                }
            }
        }
    }
}

/// The learner's hysteresis (what sma-py pickles) reads back whole: the
/// tanh model as it is, the Preisach model from its parameters and memory.
#[test]
fn the_learners_hysteresis_reads_back_either_model() {
    use sma_model::{LearnerHysteresis, ModelConfig, Preisach};
    let cfg = ModelConfig::default();
    let mut models = [
        LearnerHysteresis::Tanh(sma_model::TanhHysteresis::new(cfg.tanh, 21.0)),
        LearnerHysteresis::Preisach(Preisach::new(cfg.preisach, 21.0).expect("valid")),
    ];
    for h in &mut models {
        for t in [80.0, 50.0, 65.0, 30.0] {
            h.update(t);
        }
        let bytes = postcard::to_allocvec(&*h).expect("serializes");
        let mut back: LearnerHysteresis = postcard::from_bytes(&bytes).expect("reads back");
        assert_eq!(&back, h);
        assert_eq!(back.update(70.0), h.update(70.0));
    }
    // A Preisach memory cut short is refused, not a panicking model.
    let bytes = postcard::to_allocvec(&models[1]).expect("serializes");
    assert!(postcard::from_bytes::<LearnerHysteresis>(&bytes[..bytes.len() - 3]).is_err());
}
