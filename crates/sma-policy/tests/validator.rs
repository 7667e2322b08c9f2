//! One validator: a policy file and its binary image are checked by the
//! same rules, so a damaged policy is refused by both or by neither, and
//! `encode` refuses what a device would refuse instead of writing it wrong.

use std::path::Path;

use proptest::prelude::*;
use sma_policy::image::{self, EncodeError, Image, ImageError};
use sma_policy::layout::{Grid, Invalid};
use sma_policy::{Fast, Policy, PolicyError};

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
    /// Fast moves with this time constant and dwell.
    Fast(f64, f64),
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
        (value(), value()).prop_map(|(t, d)| Damage::Fast(t, d)),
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
        Damage::Fast(tau_s, dwell_s) => {
            p.metadata.fast = Some(Fast {
                tau_s: *tau_s,
                dwell_s: *dwell_s,
            })
        }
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
    if let Some(fast) = &mut r.metadata.fast {
        fast.tau_s = f(fast.tau_s);
        fast.dwell_s = f(fast.dwell_s);
    }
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
                let img = Image::parse(bytes);
                prop_assert!(img.is_ok());
                // The fast parameters survive, as the image's f32.
                let fast = img.ok().and_then(|i| i.fast());
                prop_assert_eq!(fast, rounded(&p).metadata.fast);
            }
            (Err(PolicyError::Corrupt { .. }), Err(_)) => {}
            // f32 rounding may break a table that holds in f64 (1e300 is
            // infinite in f32): then the policy rounded to f32 is refused too.
            (Ok(()), Err(EncodeError::Layout(_) | EncodeError::Fast(_))) => {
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

/// The tiny policy with `actions` action voltages and a table drawn from
/// `entries` (cycled), so that rows repeat or not.
fn with_actions(actions: usize, entries: &[u16]) -> Policy {
    let mut p = tiny();
    let v_max = p.metadata.model.supply.max_voltage_v;
    p.action_voltages_v = (0..actions)
        .map(|i| v_max * i as f64 / actions.max(2) as f64)
        .collect();
    let n = p.table.len();
    p.table = (0..n)
        .map(|i| entries[i % entries.len()] % actions as u16)
        .collect();
    p
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Packing is lossless: every entry of the image is the policy's, for
    /// any number of actions (1 to 16 bits per entry) and any repetition
    /// of rows.
    #[test]
    fn an_image_holds_every_entry(
        actions in prop_oneof![1..=4usize, 5..=300usize, 60_000..=65_535usize],
        entries in prop::collection::vec(any::<u16>(), 1..400),
    ) {
        let p = with_actions(actions, &entries);
        let bytes = image::encode(&p).expect("encodes");
        let img = Image::parse(&bytes).expect("parses");
        prop_assert_eq!(usize::from(img.shape().bits), usize::from(image::bits_for(actions)));
        prop_assert!(1 << img.shape().bits >= actions);
        let table = img.policy().table;
        use sma_policy::lookup::Actions;
        prop_assert_eq!(table.count(), p.table.len());
        for (i, &a) in p.table.iter().enumerate() {
            prop_assert_eq!(table.action(i), a, "entry {}", i);
        }
        let distinct: std::collections::HashSet<&[u16]> =
            p.table.chunks(p.goal_nodes.len()).collect();
        prop_assert_eq!(img.shape().rows, distinct.len());
    }
}

#[test]
fn bits_per_entry() {
    assert_eq!(image::bits_for(1), 1);
    assert_eq!(image::bits_for(2), 1);
    assert_eq!(image::bits_for(3), 2);
    assert_eq!(image::bits_for(256), 8);
    assert_eq!(image::bits_for(257), 9);
    assert_eq!(image::bits_for(384), 9);
    assert_eq!(image::bits_for(65_535), 16);
}

/// Re-stamps the CRC of damaged image bytes, so that the damage itself is
/// what the parser must find.
fn restamp(b: &mut [u8]) {
    let n = b.len();
    let crc = image::crc32(&b[..n - 4]);
    b[n - 4..].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn a_format_1_image_is_refused_by_name() {
    let mut b = image::encode(&tiny()).expect("encodes");
    b[8] = 1;
    restamp(&mut b);
    let e = Image::parse(&b).unwrap_err();
    assert_eq!(e, ImageError::Version(1));
    let text = e.to_string();
    assert!(
        text.contains("version 1") && text.contains("sma export"),
        "{text}"
    );
}

#[test]
fn a_row_index_past_the_rows_is_refused() {
    let bytes = image::encode(&tiny()).expect("encodes");
    let img = Image::parse(&bytes).expect("valid");
    let rows = img.shape().rows;
    let at = img.row_index_offset() + 2 * 7;
    let mut b = bytes.clone();
    b[at..at + 2].copy_from_slice(&(rows as u16).to_le_bytes());
    restamp(&mut b);
    assert_eq!(
        Image::parse(&b).unwrap_err(),
        ImageError::Layout(Invalid::Row {
            cell: 7,
            row: rows,
            rows
        })
    );
    // Another existing row is a valid (different) table.
    let mut b = bytes;
    b[at..at + 2].copy_from_slice(&((rows - 1) as u16).to_le_bytes());
    restamp(&mut b);
    Image::parse(&b).expect("still a table");
}

#[test]
fn bits_outside_1_to_16_are_refused() {
    let bytes = image::encode(&tiny()).expect("encodes");
    for bits in [0u8, 17, 255] {
        let mut b = bytes.clone();
        b[50] = bits;
        restamp(&mut b);
        assert_eq!(Image::parse(&b).unwrap_err(), ImageError::Bits(bits));
    }
}

#[test]
fn lengths_that_overflow_are_none() {
    let shape = image::Shape {
        counts: [usize::MAX / 2, 3, 2, 1],
        directional: true,
        rows: 1,
        bits: 1,
        model: false,
        sensing: false,
        knots: false,
    };
    assert_eq!(shape.image_len(), None);
    let shape = image::Shape {
        counts: [2, 2, usize::MAX / 4, 1],
        directional: false,
        rows: 8,
        bits: 16,
        model: false,
        sensing: false,
        knots: false,
    };
    assert_eq!(shape.image_len(), None);
    // A header whose counts a 64-bit host can hold but whose length does
    // not match is refused, not read.
    let mut b = image::encode(&tiny()).expect("encodes");
    b[48..50].copy_from_slice(&u16::MAX.to_le_bytes());
    restamp(&mut b);
    assert!(matches!(
        Image::parse(&b).unwrap_err(),
        ImageError::Length { .. }
    ));
}

fn fast_tiny() -> Policy {
    let mut p = tiny();
    p.metadata.fast = Some(Fast::for_tau(0.914));
    p
}

/// A fast policy's image carries τ and the dwell (flag bit 2, bytes 52–59),
/// a plain policy's image has neither, and the rest of the image is the same.
#[test]
fn a_fast_policy_round_trips_through_its_image() {
    let plain = image::encode(&tiny()).expect("encodes");
    let fast = image::encode(&fast_tiny()).expect("encodes");
    let img = Image::parse(&fast).expect("parses");
    let f = img.fast().expect("fast");
    assert_eq!(f.tau_s, f64::from(0.914f32));
    assert_eq!(f.dwell_s, f64::from((0.55 * 0.914) as f32));
    assert_eq!(Image::parse(&plain).expect("parses").fast(), None);
    assert_eq!(fast[10] & 4, 4);
    assert_eq!(&plain[52..64], &[0; 12]);
    assert_eq!(&fast[52..56], &0.914f32.to_le_bytes());
    // Same length, same table: only the flags, bytes 52–59 and the CRC differ.
    assert_eq!(plain.len(), fast.len());
    let differ: Vec<usize> = (0..plain.len())
        .filter(|&i| plain[i] != fast[i])
        .filter(|&i| i < plain.len() - 4)
        .collect();
    assert!(
        differ.iter().all(|&i| i == 10 || (52..60).contains(&i)),
        "{differ:?}"
    );
}

/// A fast flag needs a finite, positive τ and dwell; the fields without
/// the flag are a contradiction. Each is refused by name, CRC or not.
#[test]
fn fast_fields_that_contradict_are_refused() {
    let fast = image::encode(&fast_tiny()).expect("encodes");
    for (offset, field) in [(52usize, "time constant"), (56, "dwell")] {
        // 3e38 s is finite, but 60,000 periods of it wrapped a device's
        // µs clock (issue 22): longer than `MAX_PERIOD_S` is refused.
        for bad in [0.0f32, -1.0, f32::NAN, f32::INFINITY, 3e38, 3601.0] {
            let mut b = fast.clone();
            b[offset..offset + 4].copy_from_slice(&bad.to_le_bytes());
            restamp(&mut b);
            let e = Image::parse(&b).unwrap_err();
            assert!(
                matches!(e, ImageError::Fast { field: f, .. } if f == field),
                "{bad} at {offset}: {e:?}"
            );
            let text = e.to_string();
            assert!(
                text.contains(field) && text.contains(&format!("byte {offset}")),
                "{text}"
            );
        }
    }
    // The fields without the flag.
    let mut b = fast.clone();
    b[10] &= !4;
    restamp(&mut b);
    let e = Image::parse(&b).unwrap_err();
    assert!(matches!(e, ImageError::Unflagged { .. }), "{e:?}");
    assert!(e.to_string().contains("without the fast flag"), "{e}");
    // The flag without the fields.
    let mut b = image::encode(&tiny()).expect("encodes");
    b[10] |= 4;
    restamp(&mut b);
    assert!(matches!(
        Image::parse(&b).unwrap_err(),
        ImageError::Fast { field: "time constant", value } if value == 0.0
    ));
}

/// A policy file with an invalid `metadata.fast` is refused, naming it, and
/// one whose τ rounds to 0 in `f32` is not written as an image.
#[test]
fn a_policy_with_bad_fast_parameters_is_refused() {
    let mut p = tiny();
    p.metadata.fast = Some(Fast {
        tau_s: 0.9,
        dwell_s: -0.5,
    });
    let text = p.check(Path::new("f.json")).unwrap_err().to_string();
    assert!(
        text.contains("metadata.fast") && text.contains("-0.5"),
        "{text}"
    );
    assert!(image::encode(&p).is_err());
    p.metadata.fast = Some(Fast {
        tau_s: 1e-60,
        dwell_s: 0.5,
    });
    assert!(p.check(Path::new("f.json")).is_ok());
    assert!(matches!(image::encode(&p), Err(EncodeError::Fast(_))));
}

/// An action period that is finite but absurd (3e38 s: a device's µs clock
/// wrapped after 60,000 of them) is refused by name, in a policy file and
/// in an image, above `MAX_PERIOD_S`; the bound itself is taken.
#[test]
fn an_absurd_action_period_is_refused_by_name() {
    use sma_policy::layout::MAX_PERIOD_S;
    let mut p = tiny();
    p.metadata.hold_s = 3e38;
    let text = p.check(Path::new("slow.json")).unwrap_err().to_string();
    assert!(
        text.contains("slow.json")
            && text.contains("metadata.hold_s is 3e38 s")
            && text.contains("at most 3600 s"),
        "{text}"
    );
    assert!(image::encode(&p).is_err());
    p.metadata.hold_s = MAX_PERIOD_S;
    p.check(Path::new("day.json"))
        .expect("the bound itself is a period");
    let mut b = image::encode(&tiny()).expect("encodes");
    b[28..32].copy_from_slice(&3e38f32.to_le_bytes());
    restamp(&mut b);
    let e = Image::parse(&b).unwrap_err();
    assert!(
        matches!(e, ImageError::Layout(Invalid::Period { value }) if value == f64::from(3e38f32)),
        "{e:?}"
    );
}

/// `sma test --policy` panicked (`capacity overflow`) on a policy whose
/// fast-move τ is 1e300 (issue 22): the validator refuses it, naming
/// `metadata.fast` and the value.
#[test]
fn a_fast_time_constant_of_1e300_is_refused_by_name() {
    let mut p = tiny();
    p.metadata.fast = Some(Fast::for_tau(1e300));
    let text = p.check(Path::new("f.json")).unwrap_err().to_string();
    assert!(
        text.contains("metadata.fast") && text.contains("tau_s 1e300 s"),
        "{text}"
    );
    let mut p = tiny();
    p.metadata.fast = Some(Fast::for_tau(3e38));
    assert!(p.check(Path::new("f.json")).is_err());
    assert!(image::encode(&p).is_err(), "finite in f32, still refused");
}
