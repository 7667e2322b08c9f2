//! What a session does with a device that lacks a sensor it needs: `sma
//! virtual-daq --no-position` serves a wire without its position
//! transducer (every sample's strain NaN), both as real processes over a
//! real pseudo-terminal.

mod common;
use common::virtual_daq::VirtualDaq;
use common::{ok, sma, tiny_policy};

fn workdir(name: &str) -> common::Scratch {
    common::workdir("sensors", name)
}

/// Sessions that close their loop on the strain refuse the device by name
/// before they drive it (before this, `sma test --port` ran every case to
/// its action cap, reported 0 % and exited 0), and leave the wire at 0 V;
/// one that only drives and records runs, its strain unknown.
#[test]
fn a_device_without_a_position_sensor_is_refused_by_the_sessions_that_need_one() {
    let dir = workdir("no-position");
    let dev = VirtualDaq::start_with(&["--time-scale", "5000", "--no-position"]);
    let said = dev.next_said(std::time::Duration::from_secs(10));
    assert!(
        said.as_deref()
            .is_some_and(|l| l.contains("without a position sensor")),
        "{said:?}"
    );
    let policy = tiny_policy();
    let needs = [
        vec![
            "test", "--port", &dev.port, "--policy", &policy, "--goals", "2", "--json", "r.json",
        ],
        vec![
            "learn",
            "--port",
            &dev.port,
            "--episodes",
            "2",
            "--out",
            "p.json",
        ],
        vec!["adapt", "--port", &dev.port, "--out", "a.json"],
    ];
    for args in &needs {
        let o = sma(&dir, args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains(&dev.port)
                && err.contains("reports no position")
                && err.contains("needs a position sensor"),
            "{args:?}: {err}"
        );
    }
    assert!(!dir.join("r.json").exists() && !dir.join("p.json").exists());
    // Nothing was driven: the wire is at 0 V for the next session.
    assert_eq!(common::voltage_at_connect(&dev, &dir, &[]), 0.0);
    // Driving and recording needs no position: the strain column is NaN,
    // the wire heats.
    let out = ok(&sma(
        &dir,
        &[
            "sim",
            "--port",
            &dev.port,
            "--voltages",
            "2.8",
            "--hold",
            "5",
            "--sample",
            "1",
            "--csv",
            "-",
        ],
    ));
    let rows: Vec<Vec<&str>> = out
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert!(rows.len() >= 5, "{out}");
    let header: Vec<&str> = out.lines().next().expect("header").split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h.starts_with(name))
            .unwrap_or_else(|| panic!("no {name} column in {header:?}"))
    };
    let (strain, temperature) = (col("strain"), col("temperature"));
    for r in &rows {
        assert!(r[strain].parse::<f64>().is_ok_and(f64::is_nan), "{r:?}");
    }
    let t_end: f64 = rows.last().expect("rows")[temperature].parse().expect("t");
    assert!(t_end > 60.0, "{out}");
    // A standalone run closes its loop on the strain: the device refuses it.
    ok(&sma(
        &dir,
        &["flash", "--policy", &tiny_policy(), "--port", &dev.port],
    ));
    let o = sma(&dir, &["run", "--port", &dev.port, "--goal", "2"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.to_lowercase().contains("unsupported") || err.contains("not support"),
        "{err}"
    );
}
