//! Parses arbitrary bytes as a binary policy table: nothing may panic, and
//! an image the parser accepts must be safe to use: every lookup over its
//! grids gives a voltage within its own supply limit.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sma_policy::image::Image;
use sma_policy::lookup::PolicyInput;

fuzz_target!(|data: &[u8]| {
    let Ok(image) = Image::parse(data) else {
        return;
    };
    assert!(image.len() <= data.len());
    let max = f64::from(image.max_voltage_v());
    let policy = image.policy();
    for (k, strain) in [0.0, 0.005, 0.02, 0.033, -1.0, 1e30]
        .into_iter()
        .enumerate()
    {
        let input = PolicyInput {
            strain,
            second: k as f64 * 0.5,
            heating: k % 2 == 0,
            major: k % 3 == 0,
            goal: 0.01 * k as f64,
        };
        let v = policy.lookup(&input);
        assert!(
            v.is_finite() && (0.0..=max).contains(&v),
            "voltage {v} outside 0..={max}"
        );
    }
});
