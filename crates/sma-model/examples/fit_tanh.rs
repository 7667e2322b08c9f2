//! Fits the tanh constants (Eq. 11–12) to the major loop of the default
//! modified Preisach model by least squares (Nelder–Mead on the sum of
//! squared strain errors over a 21–100–21 °C sweep), and prints them in the
//! form of `TanhParams::THESIS_FIT`.
//!
//! `cargo run -p sma-model --release --example fit_tanh [-- --all]`

use sma_model::{Hysteresis, Preisach, PreisachParams, TanhParams};
use std::time::Instant;

fn sweep() -> Vec<(f64, f64, bool)> {
    // (temperature, Preisach strain, heating?)
    let mut model = Preisach::<64>::new(PreisachParams::TABLE_2, 21.0).expect("Table 2 is valid");
    let mut out = Vec::new();
    let n = 400;
    for k in 0..=n {
        let t = 21.0 + 79.0 * k as f64 / n as f64;
        out.push((t, model.update(t), true));
    }
    for k in 0..=n {
        let t = 100.0 - 79.0 * k as f64 / n as f64;
        out.push((t, model.update(t), false));
    }
    out
}

/// The fitted constants: `ct_l`, `ct_r` and `a_h`. `H` is held at Table 2's
/// strain range and `s_h = c_s = 0`, so that the tanh wire spans exactly
/// 0–3.3 % like the rig (a free fit of all six trades that for a slightly
/// smaller error; `--all` shows it).
fn params(v: &[f64]) -> TanhParams {
    let free = v.len() == 6;
    TanhParams {
        h: if free { v[3] } else { 0.033 },
        ct_l_c: v[0],
        ct_r_c: v[1],
        a_h_per_c: v[2],
        s_h_per_c: if free { v[4] } else { 0.0 },
        c_s: if free { v[5] } else { 0.0 },
    }
}

fn cost(data: &[(f64, f64, bool)], v: &[f64]) -> f64 {
    let p = params(v);
    if p.validate().is_err() {
        return f64::INFINITY;
    }
    data.iter()
        .map(|&(t, s, up)| {
            let m = if up {
                p.major_heating_strain(t)
            } else {
                p.major_cooling_strain(t)
            };
            (m - s) * (m - s)
        })
        .sum()
}

fn nelder_mead(f: impl Fn(&[f64]) -> f64, x0: &[f64], scale: &[f64], iters: usize) -> Vec<f64> {
    let n = x0.len();
    let mut simplex: Vec<Vec<f64>> = vec![x0.to_vec()];
    for i in 0..n {
        let mut x = x0.to_vec();
        x[i] += scale[i];
        simplex.push(x);
    }
    let mut values: Vec<f64> = simplex.iter().map(|x| f(x)).collect();
    for _ in 0..iters {
        let mut order: Vec<usize> = (0..=n).collect();
        order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
        simplex = order.iter().map(|&i| simplex[i].clone()).collect();
        values = order.iter().map(|&i| values[i]).collect();
        let centroid: Vec<f64> = (0..n)
            .map(|j| simplex[..n].iter().map(|x| x[j]).sum::<f64>() / n as f64)
            .collect();
        let at = |t: f64| -> Vec<f64> {
            (0..n)
                .map(|j| centroid[j] + t * (simplex[n][j] - centroid[j]))
                .collect()
        };
        let xr = at(-1.0);
        let fr = f(&xr);
        if fr < values[0] {
            let xe = at(-2.0);
            let fe = f(&xe);
            if fe < fr {
                simplex[n] = xe;
                values[n] = fe;
            } else {
                simplex[n] = xr;
                values[n] = fr;
            }
        } else if fr < values[n - 1] {
            simplex[n] = xr;
            values[n] = fr;
        } else {
            let xc = if fr < values[n] { at(-0.5) } else { at(0.5) };
            let fc = f(&xc);
            if fc < values[n].min(fr) {
                simplex[n] = xc;
                values[n] = fc;
            } else {
                for i in 1..=n {
                    simplex[i] = (0..n)
                        .map(|j| simplex[0][j] + 0.5 * (simplex[i][j] - simplex[0][j]))
                        .collect();
                    values[i] = f(&simplex[i]);
                }
            }
        }
    }
    let best = (0..=n)
        .min_by(|&a, &b| values[a].total_cmp(&values[b]))
        .unwrap_or(0);
    simplex[best].clone()
}

fn main() {
    let t0 = Instant::now();
    let plane = sma_model::PreisachPlane::new(&PreisachParams::TABLE_2).expect("valid");
    eprintln!(
        "Preisach plane: {} Sinkhorn iterations, marginal error {:.1e}, built in {:.1} ms",
        plane.sinkhorn_iterations(),
        plane.marginal_error(),
        t0.elapsed().as_secs_f64() * 1e3
    );
    let data = sweep();
    let all = std::env::args().any(|a| a == "--all");
    let (mut x, scale) = if all {
        (
            vec![47.5, 60.0, 0.1, 0.033, 0.0, 0.0],
            vec![2.0, 2.0, 0.02, 0.002, 1e-5, 5e-4],
        )
    } else {
        (vec![47.5, 60.0, 0.1], vec![2.0, 2.0, 0.02])
    };
    for _ in 0..6 {
        x = nelder_mead(|v| cost(&data, v), &x, &scale, 4000);
    }
    let p = params(&x);
    let range = 0.033;
    let max_err = data
        .iter()
        .map(|&(t, s, up)| {
            let m = if up {
                p.major_heating_strain(t)
            } else {
                p.major_cooling_strain(t)
            };
            (m - s).abs() / range
        })
        .fold(0.0, f64::max);
    let rms = (cost(&data, &x) / data.len() as f64).sqrt() / range;
    println!("pub const THESIS_FIT: TanhParams = TanhParams {{");
    println!("    h: {},", p.h);
    println!("    ct_l_c: {:.3},", p.ct_l_c);
    println!("    ct_r_c: {:.3},", p.ct_r_c);
    println!("    a_h_per_c: {:.5},", p.a_h_per_c);
    println!("    s_h_per_c: {:?},", p.s_h_per_c);
    println!("    c_s: {:?},", p.c_s);
    println!("}};");
    println!("// major loop: max normalized error {max_err:.4}, RMS {rms:.4}");
}
