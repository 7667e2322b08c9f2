//! Test support: a NOR flash of any geometry that can lose power
//! ([`flash::TestFlash`]), and random policy images.

pub mod flash;
pub mod transfer;

use std::sync::OnceLock;

use sma_policy::Policy;

fn tiny() -> &'static Policy {
    static TINY: OnceLock<Policy> = OnceLock::new();
    TINY.get_or_init(|| {
        let text = include_str!("../../../sma-policy/tests/data/tiny-policy.json");
        serde_json::from_str(text).expect("policy")
    })
}

/// The image of a random small policy: grids cut from the tiny policy's
/// (so still ascending and within the supply), a random table, `seed` as
/// its learning seed (two seeds, two different images). At most 3188 bytes.
pub fn random_image(seed: u64) -> Vec<u8> {
    let mut p = tiny().clone();
    let mut rng = sma_model::Rng::new(seed);
    let mut cut = |v: &mut Vec<f64>| {
        let n = 1 + rng.below(v.len());
        v.truncate(n);
    };
    cut(&mut p.strain_nodes);
    cut(&mut p.second_nodes);
    cut(&mut p.goal_nodes);
    cut(&mut p.action_voltages_v);
    p.directional = rng.below(2) == 1;
    p.metadata.seed = seed;
    let need = p.as_ref().state_cells() * p.goal_nodes.len();
    let actions = p.action_voltages_v.len();
    p.table = (0..need).map(|_| rng.below(actions) as u16).collect();
    sma_policy::image::encode(&p).expect("encodes")
}

/// Largest [`random_image`], bytes.
pub const MAX_IMAGE: usize = 3188;
