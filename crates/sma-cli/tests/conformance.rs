//! `sma conformance` against `sma virtual-daq`: every check passes, one
//! line each, and the JSON says the same.

mod common;
use common::virtual_daq::VirtualDaq;

#[test]
fn the_virtual_device_passes_every_check() {
    let dir = common::workdir("conformance", "virtual");
    let dev = VirtualDaq::start("1");
    let out = common::sma_ok(
        &dir,
        &format!("conformance --port {} --json c.json", dev.port),
    );
    let lines: Vec<&str> = out.lines().collect();
    let checks = &lines[..lines.len() - 1];
    assert!(checks.len() >= 9, "{out}");
    for line in checks {
        assert!(line.starts_with("pass "), "{line}");
    }
    assert!(
        lines[lines.len() - 1].ends_with(&format!("{n} of {n} checks passed", n = checks.len())),
        "{out}"
    );
    let json: serde_json::Value = common::json(&dir.join("c.json"));
    let all = json["checks"].as_array().expect("checks");
    assert_eq!(all.len(), checks.len());
    assert!(
        all.iter()
            .all(|c| c["passed"] == true && c["evidence"].is_string())
    );
}
