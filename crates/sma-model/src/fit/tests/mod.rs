use super::samples::summarize;
use super::transient::time_constant;
use super::*;
use crate::RigPreset;
use crate::hysteresis::Hysteresis;
use crate::memory::Direction;
use crate::preisach::{Preisach, PreisachParams};
use crate::tanh::{TanhHysteresis, TanhParams};
use crate::wire::{Wire, WireParams};

mod hysteresis;
mod thermal;

/// The temperatures of a sweep through `path` in steps of at most `step`.
fn sweep(path: &[f64], step: f64) -> Vec<f64> {
    let mut temps = vec![path[0]];
    for w in path.windows(2) {
        let n = ((w[1] - w[0]).abs() / step).ceil() as usize;
        temps.extend((1..=n).map(|k| w[0] + (w[1] - w[0]) * k as f64 / n as f64));
    }
    temps
}

/// Deterministic standard normal numbers.
struct Gauss(u64);

impl Gauss {
    fn next(&mut self) -> f64 {
        let mut u = || {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (core::f64::consts::TAU * b).cos()
    }
}

/// `clean` with deterministic Gaussian noise: σ 0.5 °C and 0.02 % strain.
fn noisy(clean: &[(f64, f64)], seed: u64) -> Vec<(f64, f64)> {
    let mut g = Gauss(seed);
    clean
        .iter()
        .map(|&(t, s)| (t + 0.5 * g.next(), s + 0.0002 * g.next()))
        .collect()
}

fn temps_of(data: &[(f64, f64)]) -> Vec<f64> {
    data.iter().map(|p| p.0).collect()
}
