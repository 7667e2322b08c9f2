//! Learns the platform's wire table and tests it and the PID on the same
//! cases: `cargo run -p sma-rl --release --example platform [episodes] [cases]`.

use sma_model::assembly::AssemblyPreset;
use sma_policy::pulse::Fast;
use sma_rl::platform::PlatformPlant;
use sma_rl::platform::control::{PlatformLearned, PlatformPid, learn, new_table};
use sma_rl::platform::eval::{cases, evaluate};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<u64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let episodes = args.first().copied().unwrap_or(1000);
    let n = args.get(1).copied().unwrap_or(100) as usize;
    let t = std::time::Instant::now();
    let mut p = PlatformPlant::with_config(&AssemblyPreset::Platform.config(), 2.8)?;
    println!(
        "window {:?} max tilt {:.3}°",
        p.window(),
        p.window().max_tilt_rad(p.load(), p.length_m()).to_degrees()
    );
    let fast = Fast {
        tau_s: p.thermal(0).time_constant_s(),
        dwell_s: 0.0,
    };
    let mut c = PlatformLearned::new(new_table(&p), fast, 0.6 * 0.05f64.to_radians());
    learn(&mut p, &mut c, episodes, 0.5, 1)?;
    println!(
        "learned {episodes} in {:.1} s, {} B",
        t.elapsed().as_secs_f64(),
        c.table.bytes()
    );
    let cs = cases(&p, n, 2);
    let (s, outs) = evaluate(&mut p, &mut c, &cs, 0.05)?;
    println!("{s:?}");
    for o in outs.iter().filter(|o| !o.success).take(5) {
        println!("fail {o:?}");
    }
    let (s, _) = evaluate(&mut p, &mut PlatformPid::new(), &cs, 0.05)?;
    println!("{s:?}");
    Ok(())
}
