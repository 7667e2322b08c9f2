//! The pair's learned table and PID baseline on the same cases, as
//! `sma learn --assembly pair` and `sma test --assembly pair` run them:
//! `cargo run -p sma-rl --release --example pair [EPISODES] [CASES]`
//! (`PAIR_FAILS=1` lists the failed cases).

use sma_rl::pair::control::{Learned, PairPid, PairTable, learn};
use sma_rl::pair::eval::{cases, evaluate};
use sma_rl::pair::{PairPlant, fast_for};
use sma_rl::plant::Plant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let episodes: u64 = args.next().map_or(Ok(2000), |a| a.parse())?;
    let n: usize = args.next().map_or(Ok(200), |a| a.parse())?;
    let tol = 0.0005;
    let mut plant = PairPlant::preset(2.8, 0.5)?;
    let (lo, hi) = plant.reachable_range().expect("simulated");
    let margin = 0.1 * (hi - lo);
    let goals = (lo + margin, hi - margin);
    println!(
        "reachable {:.4}–{:.4} %, goals {:.4}–{:.4} %",
        lo * 100.0,
        hi * 100.0,
        goals.0 * 100.0,
        goals.1 * 100.0
    );
    let table = PairTable::new(PairTable::grid(goals.0, goals.1, 0.0004), (lo, hi), 2.8);
    let mut ctrl = Learned::new(table, fast_for(&plant, 0.0), 0.6 * tol);
    learn(&mut plant, &mut ctrl, episodes, 0.5, 1)?;
    println!(
        "learned {episodes} episodes, {} plant actions, table {} B",
        plant.actions(),
        ctrl.table.bytes()
    );
    let cs = cases(n, goals, tol, 2);
    let (s, outs) = evaluate(&mut plant, &mut ctrl, &cs, tol)?;
    if std::env::var_os("PAIR_FAILS").is_some() {
        for o in outs.iter().filter(|o| !o.success) {
            eprintln!("failed {:?}: ended at {:.4} %", o.case, o.end * 100.0);
        }
    }
    println!("{}", serde_json::to_string_pretty(&s)?);
    let (s, _) = evaluate(&mut plant, &mut PairPid::new(), &cs, tol)?;
    println!("{}", serde_json::to_string_pretty(&s)?);
    Ok(())
}
