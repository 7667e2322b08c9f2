//! The table of `docs/assemblies.md`: each preset assembly from rest, a
//! step heating one wire, then one heating the other (a single wire: cooling
//! back), against the single wire under its dead weight.
//!
//! ```text
//! cargo run -p sma-model --release --example assemblies
//! ```
//!
//! Settle time: from the step until the output stays within the issue's
//! band of its value at the end of the hold (±0.05 % of the wire length for
//! a position, ±0.05° on each tilt of the platform), sampled every 1 ms.

use sma_model::assembly::{Assembly, AssemblyPreset, AssemblyState, Faults};
use sma_model::{ParamError, TanhHysteresis};

const SAMPLE_S: f64 = 1e-3;
const HOLD_S: f64 = 15.0;

/// What one step did.
struct Step {
    stroke_mm: f64,
    settle_s: Option<f64>,
    peak_mpa: f64,
    energy_j: f64,
    settle_energy_j: Option<f64>,
    faults: Faults,
}

/// The output as numbers compared against a band: a position (mm) or the
/// two tilts (degrees).
fn output<const N: usize>(s: &AssemblyState<N>) -> [f64; 2] {
    if N == 3 {
        [
            s.pose.tilt_x_rad.to_degrees(),
            s.pose.tilt_y_rad.to_degrees(),
        ]
    } else {
        [s.pose.position_m * 1e3, 0.0]
    }
}

fn step<const N: usize>(
    a: &mut Assembly<TanhHysteresis<16>, N>,
    volts: [f64; N],
    band: f64,
) -> Result<Step, ParamError> {
    let start = a.state();
    let energy0: f64 = start.members.iter().map(|m| m.energy_j).sum();
    let mut trace = Vec::new();
    let mut peak: f64 = 0.0;
    let end = a.hold_sampled(volts, HOLD_S, SAMPLE_S, |s| {
        let e: f64 = s.members.iter().map(|m| m.energy_j).sum();
        trace.push((s.time_s - start.time_s, output(s), e - energy0));
        for m in &s.members {
            peak = peak.max(m.stress_mpa);
        }
    })?;
    let last = output(&end);
    let outside = |o: &[f64; 2]| (o[0] - last[0]).abs() > band || (o[1] - last[1]).abs() > band;
    let settled = match trace.iter().rposition(|(_, o, _)| outside(o)) {
        None => Some((0.0, 0.0)),
        Some(i) if i + 1 < trace.len() => Some((trace[i + 1].0, trace[i + 1].2)),
        Some(_) => None,
    };
    let o0 = output(&start);
    let stroke = if N == 3 {
        ((last[0] - o0[0]).powi(2) + (last[1] - o0[1]).powi(2)).sqrt()
    } else {
        (last[0] - o0[0]).abs()
    };
    Ok(Step {
        stroke_mm: stroke,
        settle_s: settled.map(|(t, _)| t),
        settle_energy_j: settled.map(|(_, e)| e),
        peak_mpa: peak,
        energy_j: end.members.iter().map(|m| m.energy_j).sum::<f64>() - energy0,
        faults: a.faults(),
    })
}

fn row(name: &str, volts: f64, what: &str, unit: &str, s: &Step) {
    let settle = s
        .settle_s
        .map_or("not within 15 s".to_string(), |t| format!("{t:.3} s"));
    let to_settle = s
        .settle_energy_j
        .map_or("—".to_string(), |e| format!("{e:.2} J"));
    println!(
        "| {name} | {volts:.1} V | {what} | {:.3} {unit} | {settle} | {:.1} MPa | {to_settle} | {:.2} J | {} |",
        s.stroke_mm, s.peak_mpa, s.energy_j, s.faults
    );
}

fn run<const N: usize>(preset: AssemblyPreset, volts: f64) -> Result<(), ParamError> {
    run_with::<N>(preset, preset.name(), &preset.config(), volts)
}

/// The pair without its links, at the same pre-tension.
fn rigid_pair(volts: f64) -> Result<(), ParamError> {
    let mut c = AssemblyPreset::Pair.config();
    c.pair.span_m -= 2.0 * c.pair.link_compliance_m_per_n * sma_model::assembly::PAIR_PRETENSION_N;
    c.pair.link_compliance_m_per_n = 0.0;
    run_with::<2>(AssemblyPreset::Pair, "pair, no links", &c, volts)
}

fn run_with<const N: usize>(
    preset: AssemblyPreset,
    name: &str,
    config: &sma_model::assembly::AssemblyConfig,
    volts: f64,
) -> Result<(), ParamError> {
    let mut a = preset.build_with::<N>(config)?;
    let l = a.wires()[0].params().length_m;
    let (band, unit) = if N == 3 {
        (0.05, "°")
    } else {
        (0.0005 * l * 1e3, "mm")
    };
    a.hold([0.0; N], 5.0)?;
    a.clear_faults();
    let mut first = [0.0; N];
    first[0] = volts;
    let s = step(&mut a, first, band)?;
    row(name, volts, "heat wire 0", unit, &s);
    a.clear_faults();
    let mut second = [0.0; N];
    let what = if N == 1 {
        "off: cool back"
    } else {
        second[1] = volts;
        "wire 0 off, heat wire 1"
    };
    let s = step(&mut a, second, band)?;
    row(name, volts, what, unit, &s);
    Ok(())
}

/// Each preset at rest: its load and its wires' stress.
fn rest() -> Result<(), ParamError> {
    println!("| preset | load | at rest |");
    println!("|---|---|---|");
    let stress = |m: &[sma_model::assembly::MemberState]| {
        m.iter()
            .map(|m| format!("{:.1} MPa", m.stress_mpa))
            .collect::<Vec<_>>()
            .join(", ")
    };
    for p in AssemblyPreset::ALL {
        let (load, at_rest) = match p.wires() {
            1 => {
                let a = p.build::<1>()?;
                (format!("{:?}", a.load()), stress(&a.state().members))
            }
            2 => {
                let a = p.build::<2>()?;
                (format!("{:?}", a.load()), stress(&a.state().members))
            }
            _ => {
                let a = p.build::<3>()?;
                (format!("{:?}", a.load()), stress(&a.state().members))
            }
        };
        println!("| {} | {load} | {at_rest} |", p.name());
    }
    println!();
    Ok(())
}

/// How far a pair's hold cut into samples ends from the same hold taken
/// whole (the sub-steps differ): the worst of 300 random sequences of 5
/// holds (voltages 0–2.8 V, 0.01–4 s, samples 1–500 ms).
fn splitting() -> Result<(), ParamError> {
    let mut rng = sma_model::Rng::new(7);
    let (mut worst_m, mut worst_n): (f64, f64) = (0.0, 0.0);
    for _ in 0..300 {
        let mut whole = AssemblyPreset::Pair.build::<2>()?;
        let mut cut = whole.clone();
        let sample_s = rng.range(1e-3, 0.501);
        for _ in 0..5 {
            let v = [rng.range(0.0, 2.8), rng.range(0.0, 2.8)];
            let d = rng.range(0.01, 4.01);
            let w = whole.hold(v, d)?;
            let c = cut.hold_sampled(v, d, sample_s, |_| {})?;
            worst_m = worst_m.max((w.pose.position_m - c.pose.position_m).abs());
            worst_n = worst_n.max((w.force_n - c.force_n).abs());
        }
    }
    println!(
        "A pair's hold cut into samples against the whole hold: worst {:.3} µm, {:.2e} N",
        worst_m * 1e6,
        worst_n
    );
    Ok(())
}

fn main() -> Result<(), ParamError> {
    rest()?;
    println!(
        "| assembly | voltage | step | stroke | settle (±0.05 % L or ±0.05°) | peak stress | energy to settle | energy in 15 s | flags |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for volts in [2.0, 2.8] {
        run::<1>(AssemblyPreset::Weight, volts)?;
        run::<1>(AssemblyPreset::Spring, volts)?;
        run::<2>(AssemblyPreset::Pair, volts)?;
        run::<3>(AssemblyPreset::Platform, volts)?;
    }
    rigid_pair(2.8)?;
    println!();
    splitting()
}
