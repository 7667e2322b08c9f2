//! The image's own tests: it agrees with its policy, its header is the
//! documented one, every damage is refused.

use super::*;
use crate::lookup::PolicyInput;

fn tiny() -> crate::policy::Policy {
    let text = include_str!("../../tests/data/tiny-policy.json");
    serde_json::from_str(text).expect("test policy parses")
}

#[test]
fn an_image_gives_the_same_actions_as_its_policy() {
    let p = tiny();
    let bytes = encode(&p).expect("encodes");
    let image = Image::parse(&bytes).expect("valid image");
    assert_eq!(image.len(), bytes.len());
    let (a, b) = (p.as_ref(), image.policy());
    let mut rng = sma_model::Rng::new(5);
    for _ in 0..2000 {
        let input = PolicyInput {
            strain: rng.range(-0.005, 0.045),
            second: rng.range(-0.5, 3.5),
            heating: rng.below(2) == 1,
            major: rng.below(2) == 1,
            goal: rng.range(0.0, 0.04),
        };
        assert_eq!(a.action(&input), b.action(&input), "{input:?}");
    }
}

/// `docs/policy-format.md`, as the tests read it.
const FORMAT_DOC: &str = include_str!("../../../../docs/policy-format.md");

/// The example of `docs/policy-format.md`, byte for byte: every dump line
/// of its "Example" section (`OFFSET: hex words   comment`) is the
/// encoder's bytes there, and its CRC line the image's last four bytes.
#[test]
fn the_documented_example() {
    let bytes = encode(&tiny()).expect("encodes");
    let example = FORMAT_DOC
        .split("## Example")
        .nth(1)
        .and_then(|s| s.split("\n## ").next())
        .expect("an Example section");
    let mut lines = 0;
    for line in example.lines() {
        let Some((offset, rest)) = line.split_once(": ") else {
            continue;
        };
        let Ok(offset) = usize::from_str_radix(offset, 16) else {
            continue;
        };
        let hex = rest.split("   ").next().expect("hex words");
        let mut doc = Vec::new();
        for word in hex.split(' ') {
            doc.push(u8::from_str_radix(&word[..2], 16).expect("hex"));
            doc.push(u8::from_str_radix(&word[2..], 16).expect("hex"));
        }
        assert_eq!(&bytes[offset..offset + doc.len()], &doc[..], "line {line}");
        lines += 1;
    }
    assert_eq!(
        lines, 6,
        "the header's four lines and the model block's two"
    );
    assert_eq!(bytes.len(), 1128 + MODEL_LEN);
    let crc = format!(
        "`{:#010x}`",
        u32::from_le_bytes(bytes[bytes.len() - 4..].try_into().expect("4"))
    );
    assert!(example.contains(&crc), "the example's CRC is {crc}");
    assert!(example.contains(&format!("N = {}", bytes.len())));
}

/// The model block's table in `docs/policy-format.md` is the order the
/// encoder writes: offset 64 + 8 i holds `MODEL_KEYS[i]`.
#[test]
fn the_documented_model_block() {
    let section = FORMAT_DOC
        .split("## The model block")
        .nth(1)
        .expect("a model block section");
    let rows: Vec<(usize, &str)> = section
        .lines()
        .filter_map(|l| {
            let mut cells = l.split('|').map(str::trim).skip(1);
            let offset = cells.next()?.parse().ok()?;
            Some((offset, cells.next()?.trim_matches('`')))
        })
        .collect();
    assert_eq!(rows.len(), MODEL_KEYS.len());
    for (i, (offset, key)) in rows.iter().enumerate() {
        assert_eq!((*offset, *key), (MODEL_OFFSET + 8 * i, MODEL_KEYS[i]));
    }
}

#[test]
fn image_len_is_checked() {
    let len = |s, t, g, a, directional, rows, bits| {
        Shape {
            counts: [s, t, g, a],
            directional,
            rows,
            bits,
            model: false,
            sensing: false,
            knots: false,
        }
        .image_len()
    };
    // The tiny policy's counts, as in the documented header.
    assert_eq!(len(8, 9, 5, 38, true, 65, 6), Some(1128));
    // Header, four nodes, one row index, one byte of row, padding, CRC.
    assert_eq!(len(1, 1, 1, 1, false, 1, 1), Some(HEADER_LEN + 16 + 4 + 4));
    // A product or a sum past `usize::MAX` is `None`, never a wrapped
    // length a forged header could match.
    assert_eq!(len(usize::MAX, 2, 1, 1, false, 1, 1), None);
    assert_eq!(len(1 << 40, 1 << 40, 1, 1, false, 1, 1), None);
    assert_eq!(len(usize::MAX / 4, 1, 1, 1, false, 1, 1), None);
    assert_eq!(len(usize::MAX / 2, 1, 1, 1, true, 1, 1), None);
    assert_eq!(len(1, 1, usize::MAX / 8, 1, false, 16, 16), None);
    // The largest header counts: `Some` on 64 bits, `None` on 32;
    // either way `parse` refuses the header without reading past the
    // bytes.
    let big = len(65_535, 65_535, 65_535, 65_535, true, 65_535, 16);
    assert_eq!(big.is_some(), usize::BITS >= 64);
    let mut forged = encode(&tiny()).expect("encodes");
    for o in [16, 18, 20, 22, 48] {
        forged[o..o + 2].copy_from_slice(&u16::MAX.to_le_bytes());
    }
    forged[50] = 16;
    let header = u32::from_le_bytes([forged[12], forged[13], forged[14], forged[15]]);
    assert!(matches!(
        Image::parse(&forged),
        Err(ImageError::Length { header: h, computed: u32::MAX }) if h == header
    ));
}

#[test]
fn every_damage_is_refused() {
    let bytes = encode(&tiny()).expect("encodes");
    // A flipped bit anywhere is caught.
    for i in (0..bytes.len()).step_by(7) {
        let mut b = bytes.clone();
        b[i] ^= 0x04;
        assert!(Image::parse(&b).is_err(), "flip at byte {i}");
    }
    // Truncation, erased flash, trailing bytes.
    assert!(matches!(
        Image::parse(&bytes[..bytes.len() - 1]),
        Err(ImageError::Short { .. })
    ));
    assert_eq!(Image::parse(&[0xff; 256]).unwrap_err(), ImageError::Magic);
    let mut slot = bytes.clone();
    slot.resize(bytes.len() + 100, 0xff);
    assert_eq!(Image::parse(&slot).expect("prefix").len(), bytes.len());
    // Padding to a flash write unit, with either fill.
    slot.truncate(bytes.len());
    slot.resize(bytes.len() + 28, 0);
    assert_eq!(Image::parse(&slot).expect("prefix").len(), bytes.len());
    // An out-of-range action with a fixed-up CRC is still refused.
    let mut b = bytes.clone();
    let n = b.len();
    let first = Image::parse(&bytes).expect("valid").row_index_offset();
    b[first] = 0xff;
    b[first + 1] = 0xff;
    let crc = crc32(&b[..n - 4]);
    b[n - 4..].copy_from_slice(&crc.to_le_bytes());
    assert!(Image::parse(&b).is_err());
}

#[test]
fn the_model_block_carries_the_policys_model_exactly() {
    let mut policy = tiny();
    policy.metadata.model.wire.ambient_c = 23.456_789_012_345;
    policy.metadata.model.physics.austenite_resistance_ratio = 0.83;
    let bytes = encode(&policy).expect("encodes");
    let image = Image::parse(&bytes).expect("valid");
    assert_eq!(image.version(), 3);
    let block = image.model().expect("a model block").expect("valid");
    for key in MODEL_KEYS {
        assert_eq!(
            block.config().get(key).map(f64::to_bits),
            policy.metadata.model.get(key).map(f64::to_bits),
            "{key}"
        );
    }
    assert!(block.twin().is_some());
    // A value no configuration accepts is refused by key, even with the
    // CRC fixed up.
    let mut b = bytes.clone();
    let at = MODEL_OFFSET + 8 * 5; // wire.resistance_ohm
    b[at..at + 8].copy_from_slice(&(-1.0f64).to_le_bytes());
    let n = b.len();
    let crc = crc32(&b[..n - 4]);
    b[n - 4..].copy_from_slice(&crc.to_le_bytes());
    match Image::parse(&b).unwrap_err() {
        ImageError::Model(e) => assert_eq!(e.key, "wire.resistance_ohm"),
        e => panic!("{e}"),
    }
    // A measured-density model carries its tanh constants (the twin runs
    // tanh on host and device), not the density.
    let mut dense = tiny();
    dense.metadata.model.density.cells[0] = 1.0;
    dense.metadata.model.tanh.ct_r_c = 61.0;
    let image_bytes = encode(&dense).expect("encodes");
    let block = Image::parse(&image_bytes)
        .expect("valid")
        .model()
        .expect("block");
    let config = *block.expect("valid").config();
    assert_eq!(config.tanh.ct_r_c, 61.0);
    assert!(!config.density.is_set());
}

#[test]
fn a_version_2_image_is_still_read_and_runs_the_table_alone() {
    let v3 = encode(&tiny()).expect("encodes");
    let v2 = as_version_2(&v3).expect("a valid image");
    let (a, b) = (
        Image::parse(&v3).expect("v3"),
        Image::parse(&v2).expect("v2"),
    );
    assert!(b.model().is_none());
    assert_eq!(b.version(), 2);
    assert_eq!(a.counts(), b.counts());
    let mut rng = sma_model::Rng::new(3);
    for _ in 0..500 {
        let input = PolicyInput {
            strain: rng.range(-0.005, 0.045),
            second: rng.range(-0.5, 3.5),
            heating: rng.below(2) == 1,
            major: rng.below(2) == 1,
            goal: rng.range(0.0, 0.04),
        };
        assert_eq!(a.policy().action(&input), b.policy().action(&input));
    }
    // The model flag in a version-2 header is refused by name.
    let mut bad = v2.clone();
    bad[10] |= FLAG_MODEL as u8;
    let n = bad.len();
    let crc = crc32(&bad[..n - 4]);
    bad[n - 4..].copy_from_slice(&crc.to_le_bytes());
    assert_eq!(
        Image::parse(&bad).unwrap_err(),
        ImageError::Flags {
            flags: 0x0009,
            version: 2
        }
    );
    // Version 4 is not read.
    let mut v4 = v3.clone();
    v4[8] = 4;
    assert_eq!(Image::parse(&v4).unwrap_err(), ImageError::Version(4));
}

proptest::proptest! {
    /// The `f32` search of a flashed grid picks the node the `f64`
    /// search picks over the same `f32` nodes, up to a tie that `f32`
    /// rounding decides the other way.
    #[test]
    fn the_f32_search_is_the_f64_search(
        mut nodes in proptest::collection::vec(-1.0e3f32..1.0e3, 1..80),
        x in proptest::prop_oneof![-2.0e3f64..2.0e3, proptest::strategy::Just(f64::NAN)],
    ) {
        nodes.sort_by(f32::total_cmp);
        nodes.dedup();
        let bytes: Vec<u8> = nodes.iter().flat_map(|v| v.to_le_bytes()).collect();
        let wide: Vec<f64> = nodes.iter().map(|&v| f64::from(v)).collect();
        let fast = LeF32(&bytes).nearest(x);
        let exact = crate::lookup::nearest(&wide, f64::from(x as f32));
        if fast != exact {
            let x = f64::from(x as f32);
            let (a, b) = ((wide[fast] - x).abs(), (wide[exact] - x).abs());
            proptest::prop_assert!((a - b).abs() <= 1e-6 * x.abs().max(1.0), "{fast} vs {exact} at {x}");
        }
    }
}

/// The tiny policy with a resistance-to-strain map.
fn sensed() -> crate::policy::Policy {
    use sma_model::sensing::{EstimatorInput, StrainEstimator};
    let mut p = tiny();
    p.metadata.sensing = Some(crate::policy::SensingMap {
        sensor: sma_model::Sensor::ResistanceTemperature,
        calibration: crate::policy::Calibration::Position,
        estimator: StrainEstimator {
            input: EstimatorInput::Thermocouple,
            reference_ohm: 3.712_345,
            tc_per_c: 1.5e-4,
            ambient_c: 21.25,
            conductance_w_per_k: 0.0123,
            heating: [0.01, -0.31, 0.002, 0.05, 1.7, -0.004],
            cooling: [0.011, -0.29, 0.001, 0.04, 1.6, -0.003],
            rest_strain: None,
            knots: None,
        },
        rms_pct: Some(0.006),
        error_pct: None,
        points: 473,
    });
    p
}

/// `a` and `b` answer `n` random inputs (seed `seed`) alike.
fn same_lookups(a: &Image<'_>, b: &Image<'_>, seed: u64, n: usize) {
    let mut rng = sma_model::Rng::new(seed);
    for _ in 0..n {
        let input = PolicyInput {
            strain: rng.range(-0.005, 0.045),
            second: rng.range(-0.5, 3.5),
            heating: rng.below(2) == 1,
            major: rng.below(2) == 1,
            goal: rng.range(0.0, 0.04),
        };
        assert_eq!(a.policy().action(&input), b.policy().action(&input));
    }
}

/// Sets `b`'s CRC to its bytes (damage a device would not catch by CRC).
fn fix_crc(b: &mut [u8]) {
    let n = b.len();
    let crc = crc32(&b[..n - 4]);
    b[n - 4..].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn the_sensing_block_carries_the_policys_map_exactly() {
    let policy = sensed();
    let bytes = encode(&policy).expect("encodes");
    let image = Image::parse(&bytes).expect("valid");
    assert_eq!(u16_at(&bytes, 10) & FLAG_SENSING, FLAG_SENSING);
    assert_eq!(
        image.len(),
        encode(&tiny()).expect("plain").len() + SENSING_LEN
    );
    let map = policy.metadata.sensing.expect("a map");
    let block = image.sensing().expect("a block").expect("valid");
    assert_eq!(block.estimator, map.estimator);
    assert_eq!(block.guard, map.guard());
    // Where the documentation puts it: after the model block, each field
    // an f64 at 8 i.
    let at = MODEL_OFFSET + MODEL_LEN;
    assert_eq!(image.shape().sensing_offset(), at);
    let f64_at = |o: usize| f64::from_le_bytes(bytes[o..o + 8].try_into().expect("8"));
    assert_eq!(f64_at(at), sensing::INPUT_THERMOCOUPLE);
    assert_eq!(f64_at(at + 8), 3.712_345);
    assert_eq!(f64_at(at + 8 * 9), 1.7);
    assert!(f64_at(at + 8 * 17).is_nan(), "no rest strain: NaN");
    assert_eq!(f64_at(at + 8 * 18), 3.0 * 0.006 / 100.0);
    // The same lookups as without it.
    let plain = encode(&tiny()).expect("plain");
    let plain = Image::parse(&plain).expect("valid");
    assert!(plain.sensing().is_none());
    same_lookups(&plain, &image, 9, 300);
    // A known rest strain is stored as itself; a version-2 copy has no
    // block (a format-2 reader has no sensing).
    let mut rest = sensed();
    if let Some(m) = rest.metadata.sensing.as_mut() {
        m.estimator.rest_strain = Some(0.0012);
        m.rms_pct = None;
    }
    let b = encode(&rest).expect("encodes");
    let block = Image::parse(&b).expect("valid").sensing().expect("block");
    assert_eq!(block.expect("valid").estimator.rest_strain, Some(0.0012));
    let v2 = as_version_2(&b).expect("v2");
    let v2 = Image::parse(&v2).expect("valid v2");
    assert!(v2.sensing().is_none() && v2.model().is_none());
}

#[test]
fn a_sensing_block_out_of_range_is_refused_by_field() {
    let bytes = encode(&sensed()).expect("encodes");
    let at = MODEL_OFFSET + MODEL_LEN;
    for (i, value, field) in [
        (0, 3.0, "input"),
        (1, -1.0, "reference_ohm"),
        (2, f64::INFINITY, "tc_per_c"),
        (4, 0.0, "conductance_w_per_k"),
        (9, f64::NAN, "heating[4]"),
        (16, 1e9, "cooling[5]"),
        (17, f64::INFINITY, "rest_strain"),
        (18, 0.5, "guard"),
    ] {
        let mut b = bytes.clone();
        b[at + 8 * i..at + 8 * i + 8].copy_from_slice(&f64::to_le_bytes(value));
        fix_crc(&mut b);
        match Image::parse(&b).unwrap_err() {
            ImageError::Sensing(e) => {
                assert_eq!(e.field, field);
                let text = ImageError::Sensing(e).to_string();
                assert!(text.contains(field), "{text}");
            }
            e => panic!("{field}: {e}"),
        }
    }
    // The encoder refuses a map it could not store, naming the field.
    let mut bad = sensed();
    if let Some(m) = bad.metadata.sensing.as_mut() {
        m.estimator.reference_ohm = f64::NAN;
    }
    match encode(&bad).unwrap_err() {
        EncodeError::Sensing(e) => assert_eq!(e.field, "reference_ohm"),
        e => panic!("{e}"),
    }
    // A reader that does not know a flag refuses it by name; the sensing
    // flag in a version-2 header too.
    let mut b = bytes.clone();
    b[10] |= 1 << 6;
    fix_crc(&mut b);
    let e = Image::parse(&b).unwrap_err();
    assert!(matches!(e, ImageError::Flags { flags, .. } if flags & (1 << 6) != 0));
    assert!(e.to_string().contains("flags 0x0059"), "{e}");
    let mut v2 = as_version_2(&encode(&tiny()).expect("plain")).expect("v2");
    v2[10] |= FLAG_SENSING as u8;
    fix_crc(&mut v2);
    assert!(matches!(
        Image::parse(&v2).unwrap_err(),
        ImageError::Flags { version: 2, .. }
    ));
}

/// The tiny policy with a map that has a part in the temperature's knots.
fn sensed_with_knots() -> crate::policy::Policy {
    use sma_model::sensing::{MAX_KNOTS, TemperatureKnots};
    let mut p = sensed();
    let mut k = TemperatureKnots {
        first_c: 24.5,
        step_c: 4.25,
        count: 17,
        offset: [0.0; MAX_KNOTS],
        slope: [0.0; MAX_KNOTS],
    };
    for j in 0..k.count {
        k.offset[j] = 0.001 * j as f64 - 0.004;
        k.slope[j] = -0.27 - 0.002 * j as f64;
    }
    if let Some(m) = p.metadata.sensing.as_mut() {
        m.estimator.knots = Some(k);
    }
    p
}

#[test]
fn the_knots_block_follows_the_sensing_block_and_carries_the_knots_exactly() {
    let policy = sensed_with_knots();
    let bytes = encode(&policy).expect("encodes");
    let image = Image::parse(&bytes).expect("valid");
    assert_eq!(u16_at(&bytes, 10) & FLAG_KNOTS, FLAG_KNOTS);
    assert_eq!(
        image.len(),
        encode(&sensed()).expect("no knots").len() + KNOTS_LEN
    );
    let map = policy.metadata.sensing.expect("a map");
    let block = image.sensing().expect("a block").expect("valid");
    assert_eq!(block.estimator, map.estimator);
    // Where the documentation puts it: after the sensing block, the first
    // knot, the spacing, the count, 24 offsets, 24 slopes.
    let at = MODEL_OFFSET + MODEL_LEN + SENSING_LEN;
    assert_eq!(image.shape().knots_offset(), at);
    let f64_at = |o: usize| f64::from_le_bytes(bytes[o..o + 8].try_into().expect("8"));
    assert_eq!(f64_at(at), 24.5);
    assert_eq!(f64_at(at + 8), 4.25);
    assert_eq!(f64_at(at + 16), 17.0);
    assert_eq!(f64_at(at + 8 * 3), -0.004);
    assert_eq!(f64_at(at + 8 * (3 + 24)), -0.27);
    assert_eq!(f64_at(at + 8 * (3 + 17)), 0.0, "0 past the count");
    // The same lookups as without it, and a version-2 copy has neither.
    let plain = encode(&tiny()).expect("plain");
    same_lookups(&Image::parse(&plain).expect("valid"), &image, 3, 100);
    let v2 = as_version_2(&bytes).expect("v2");
    assert!(Image::parse(&v2).expect("valid v2").sensing().is_none());
    // Each field out of range is refused by name; the knots flag without
    // the sensing block too.
    for (i, value, field) in [
        (0, f64::NAN, "knots.first_c"),
        (1, 0.0, "knots.step_c"),
        (2, 2.5, "knots.count"),
        (2, 25.0, "knots.count"),
        (3 + 4, f64::INFINITY, "knots.offset"),
        (3 + 24 + 20, 0.5, "knots.slope"),
    ] {
        let mut b = bytes.clone();
        b[at + 8 * i..at + 8 * i + 8].copy_from_slice(&f64::to_le_bytes(value));
        fix_crc(&mut b);
        match Image::parse(&b).unwrap_err() {
            ImageError::Sensing(e) => assert_eq!(e.field, field, "{e}"),
            e => panic!("{field}: {e}"),
        }
    }
    let mut b = encode(&tiny()).expect("plain");
    b[10] |= FLAG_KNOTS as u8;
    fix_crc(&mut b);
    assert!(matches!(
        Image::parse(&b).unwrap_err(),
        ImageError::Flags { .. }
    ));
}

/// The sensing block's table in `docs/policy-format.md` is the order the
/// encoder writes: offset 8 i of the block holds `SENSING_FIELDS[i]`.
#[test]
fn the_documented_sensing_block() {
    let section = FORMAT_DOC
        .split("## The sensing block")
        .nth(1)
        .and_then(|s| s.split("\n## ").next())
        .expect("a sensing block section");
    let rows: Vec<(usize, &str)> = section
        .lines()
        .filter_map(|l| {
            let mut cells = l.split('|').map(str::trim).skip(1);
            let offset = cells.next()?.strip_prefix("S+")?.parse().ok()?;
            Some((offset, cells.next()?.trim_matches('`')))
        })
        .collect();
    assert_eq!(rows.len(), SENSING_FIELDS.len());
    for (i, (offset, field)) in rows.iter().enumerate() {
        assert_eq!((*offset, *field), (8 * i, SENSING_FIELDS[i]));
    }
    assert!(section.contains(&format!("{SENSING_LEN} bytes")));
}
