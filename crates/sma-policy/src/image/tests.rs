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

/// The example of `docs/policy-format.md`, byte for byte.
#[test]
fn the_documented_header() {
    let bytes = encode(&tiny()).expect("encodes");
    let mut header = Vec::new();
    for line in [
        "534d 4150 4f4c 5900 0200 0100 6804 0000",
        "0800 0900 0500 2600 0ad7 233c 0000 7041",
        "3333 3340 0100 0000 0000 0000 204e 0000",
        "4100 0600 0000 0000 0000 0000 0000 0000",
    ] {
        for word in line.split(' ') {
            header.push(u8::from_str_radix(&word[..2], 16).expect("hex"));
            header.push(u8::from_str_radix(&word[2..], 16).expect("hex"));
        }
    }
    assert_eq!(&bytes[..64], &header[..]);
    assert_eq!(bytes.len(), 1128);
    assert_eq!(&bytes[bytes.len() - 4..], &[0x89, 0x82, 0x99, 0xdb]);
}

#[test]
fn image_len_is_checked() {
    let len = |s, t, g, a, directional, rows, bits| {
        Shape {
            counts: [s, t, g, a],
            directional,
            rows,
            bits,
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
    let counts = Image::parse(&bytes).expect("valid").counts();
    let first = HEADER_LEN + 4 * counts.iter().sum::<usize>();
    b[first] = 0xff;
    b[first + 1] = 0xff;
    let crc = crc32(&b[..n - 4]);
    b[n - 4..].copy_from_slice(&crc.to_le_bytes());
    assert!(Image::parse(&b).is_err());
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
