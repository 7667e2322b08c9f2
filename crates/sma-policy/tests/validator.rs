//! One validator: a policy file and its binary image are checked by the
//! same rules, so a damaged policy is refused by both or by neither, and
//! `encode` refuses what a device would refuse instead of writing it wrong.

use std::path::Path;

use proptest::prelude::*;
use sma_policy::image::{self, EncodeError, Image, ImageError};
use sma_policy::layout::{Grid, Invalid};
use sma_policy::{Policy, PolicyError};

fn tiny() -> Policy {
    let text = include_str!("data/tiny-policy.json");
    Policy::parse(text, Path::new("tiny-policy.json")).expect("the test policy is valid")
}

/// One change to a policy's table or grids, as a damaged file would have.
#[derive(Debug, Clone)]
enum Damage {
    /// A node of a grid (0 strain, 1 second, 2 goal, 3 action voltage) set to a value.
    Node(usize, prop::sample::Index, f64),
    /// A table entry set to a value.
    Entry(prop::sample::Index, u16),
    /// The table cut short by some entries.
    Cut(usize),
    /// The tolerance, the hold or the supply limit set to a value.
    Header(usize, f64),
}

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        -1.0..4.0f64,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(0.0),
        Just(1e300),
    ]
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        (0..4usize, any::<prop::sample::Index>(), value())
            .prop_map(|(g, i, v)| Damage::Node(g, i, v)),
        (any::<prop::sample::Index>(), 0..40u16).prop_map(|(i, a)| Damage::Entry(i, a)),
        (1..5usize).prop_map(Damage::Cut),
        (0..3usize, value()).prop_map(|(f, v)| Damage::Header(f, v)),
    ]
}

fn apply(p: &mut Policy, d: &Damage) {
    match d {
        Damage::Node(g, i, v) => {
            let grid = match g {
                0 => &mut p.strain_nodes,
                1 => &mut p.second_nodes,
                2 => &mut p.goal_nodes,
                _ => &mut p.action_voltages_v,
            };
            let k = i.index(grid.len());
            grid[k] = *v;
        }
        Damage::Entry(i, a) => {
            let k = i.index(p.table.len());
            p.table[k] = *a;
        }
        Damage::Cut(n) => {
            let len = p.table.len();
            p.table.truncate(len - n);
        }
        Damage::Header(f, v) => match f {
            0 => p.metadata.tolerance_pct = *v,
            1 => p.metadata.hold_s = *v,
            _ => p.metadata.model.supply.max_voltage_v = *v,
        },
    }
}

/// The policy with every value as an image holds it (`f32`).
fn rounded(p: &Policy) -> Policy {
    let f = |x: f64| f64::from(x as f32);
    let mut r = p.clone();
    for grid in [
        &mut r.strain_nodes,
        &mut r.second_nodes,
        &mut r.goal_nodes,
        &mut r.action_voltages_v,
    ] {
        grid.iter_mut().for_each(|x| *x = f(*x));
    }
    r.metadata.tolerance_pct = f(r.metadata.tolerance_pct / 100.0) * 100.0;
    r.metadata.hold_s = f(r.metadata.hold_s);
    r.metadata.model.supply.max_voltage_v = f(r.metadata.model.supply.max_voltage_v);
    r
}

proptest! {
    /// A policy file and its image accept and refuse the same damage.
    #[test]
    fn a_policy_and_its_image_agree(d in damage()) {
        let mut p = tiny();
        apply(&mut p, &d);
        let file = p.check(Path::new("damaged.json"));
        let encoded = image::encode(&p);
        match (&file, &encoded) {
            (Ok(()), Ok(bytes)) => {
                prop_assert!(Image::parse(bytes).is_ok());
            }
            (Err(PolicyError::Corrupt { .. }), Err(_)) => {}
            // f32 rounding may break a table that holds in f64 (1e300 is
            // infinite in f32): then the policy rounded to f32 is refused too.
            (Ok(()), Err(EncodeError::Layout(_))) => {
                prop_assert!(rounded(&p).check(Path::new("f32.json")).is_err(), "{:?}", d);
            }
            _ => prop_assert!(false, "file {:?}, image {:?} for {:?}", file, encoded.map(|b| b.len()), d),
        }
    }
}

#[test]
fn encode_refuses_a_grid_too_long_for_the_header() {
    let mut p = tiny();
    p.goal_nodes = (0..70_000).map(|i| 0.001 + f64::from(i) * 1e-7).collect();
    assert_eq!(
        image::encode(&p),
        Err(EncodeError::Count {
            grid: Grid::Goal,
            count: 70_000
        })
    );
}

#[test]
fn encode_refuses_nodes_that_f32_cannot_tell_apart() {
    let mut p = tiny();
    // Distinct and ascending in f64, equal in f32.
    p.strain_nodes[1] = p.strain_nodes[2] - 1e-12;
    assert!(p.check(Path::new("close.json")).is_ok());
    assert_eq!(
        image::encode(&p),
        Err(EncodeError::Layout(Invalid::Grid {
            grid: Grid::Strain,
            index: 2
        }))
    );
}

#[test]
fn errors_name_the_field_and_the_value() {
    let mut p = tiny();
    let last = p.action_voltages_v.len() - 1;
    p.action_voltages_v[last] = 9.5;
    let e = p
        .check(Path::new("hot.json"))
        .expect_err("above the supply");
    let text = e.to_string();
    let named = format!("action voltage {last} is 9.5 V");
    assert!(text.contains("hot.json") && text.contains(&named), "{text}");
    let mut p = tiny();
    p.metadata.hold_s = -1.0;
    let text = p
        .check(Path::new("h.json"))
        .expect_err("negative hold")
        .to_string();
    assert!(text.contains("metadata.hold_s is -1"), "{text}");
}

#[test]
fn a_hostile_header_with_huge_counts_is_refused_not_overflowed() {
    let mut bytes = image::encode(&tiny()).expect("encodes");
    for o in [16, 18, 20] {
        bytes[o..o + 2].copy_from_slice(&u16::MAX.to_le_bytes());
    }
    assert!(matches!(
        Image::parse(&bytes),
        Err(ImageError::Length { .. })
    ));
}
