//! Files never half-written, outputs checked before work, bounded inputs,
//! config ranges, recoverable logs and checked checkpoints (issue 12, items
//! 7–10, 12 and 15), each at the process boundary of the real `sma`.
//!
//! The records, logs and checkpoints read back are in `files_read.rs`.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};

use common::files::{bin, learn, learned, refused, scratch, sma, sma_writing_to, stderr};

#[test]
fn an_unwritable_out_fails_before_the_first_episode() {
    let d = scratch();
    for out in [
        "no-such-dir/policy.json",
        "/proc/sma-cannot-write-here.json",
    ] {
        let o = learn(
            d.path(),
            &["--episodes", "2000", "--out", out, "--log", "s.mcap"],
        );
        refused(&o, &["--out", out]);
        assert!(
            !d.path().join("s.mcap").exists(),
            "learning started (the log was written) before --out was found unwritable"
        );
    }
}

#[test]
fn outputs_that_name_one_file_are_refused() {
    let d = scratch();
    let o = learn(
        d.path(),
        &["--episodes", "100", "--out", "x", "--checkpoint", "x"],
    );
    refused(&o, &["--checkpoint", "--out", "same file"]);
    assert!(!d.path().join("x").exists());
    let o = learn(
        d.path(),
        &["--episodes", "100", "--out", "p.json", "--log", "./p.json"],
    );
    refused(&o, &["--log", "--out"]);
    let o = learn(
        d.path(),
        &["--episodes", "100", "--out", "p.json", "--json", "p.json"],
    );
    refused(&o, &["--json", "--out"]);
}

#[test]
fn a_directory_or_a_device_is_never_an_output() {
    let d = scratch();
    std::fs::create_dir(d.path().join("adir")).expect("dir");
    for out in ["adir", "/dev/null"] {
        let o = learn(d.path(), &["--episodes", "100", "--out", out]);
        refused(&o, &["--out", out]);
    }
    assert!(d.path().join("adir").is_dir());
    // Another writer: the exported table.
    learned(d.path(), "--episodes 200 --out p.json");
    let o = sma(
        d.path(),
        &["export", "--policy", "p.json", "--out", "/dev/null"],
    );
    refused(&o, &["/dev/null"]);
}

#[test]
fn a_file_named_like_our_temporary_is_not_touched() {
    // The old checkpoint code wrote `<ckpt>.partial`, clobbering the user's
    // `run.partial`.
    let d = scratch();
    std::fs::write(d.path().join("run.partial"), "mine").expect("seed");
    learned(
        d.path(),
        "--episodes 200 --out p.json --checkpoint run.ckpt",
    );
    assert_eq!(
        std::fs::read_to_string(d.path().join("run.partial")).expect("read"),
        "mine"
    );
    let names: Vec<String> = std::fs::read_dir(d.path())
        .expect("dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.iter().all(|n| !n.ends_with(".tmp")),
        "a temporary file was left: {names:?}"
    );
}

#[test]
fn a_full_stdout_is_an_error_not_a_panic() {
    let d = scratch();
    for args in [
        &["config"][..],
        &["sim", "--voltages", "1,0", "--hold", "1"][..],
        &["validate"][..],
    ] {
        let full = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .expect("/dev/full");
        let e = sma_writing_to(d.path(), args, full, 1);
        assert!(
            e.contains("standard output: No space left on device"),
            "{args:?}: {e}"
        );
    }
}

#[test]
fn a_closed_stdout_is_a_quiet_exit() {
    let d = scratch();
    for args in [&["config"][..], &["validate"][..]] {
        let (reader, writer) = std::io::pipe().expect("pipe");
        drop(reader);
        sma_writing_to(d.path(), args, writer, 0);
    }
}

#[test]
fn flags_that_size_allocations_are_bounded() {
    let d = scratch();
    let o = sma(
        d.path(),
        &["test", "--controller", "pid", "--cases", "1000000000"],
    );
    refused(&o, &["--cases 1000000000", "1 to 1000000"]);
    let o = sma(
        d.path(),
        &common::words("sim --voltages 1 --hold 15 --sample 1e-300"),
    );
    refused(&o, &["--sample", "at least"]);
    let o = sma(
        d.path(),
        &["sim", "--temperatures", "21,100", "--step", "1e-300"],
    );
    refused(&o, &["--step", "at least"]);
    let o = learn(
        d.path(),
        &["--episodes", "10", "--eval-cases", "1000000000"],
    );
    refused(&o, &["--eval-cases"]);
}

#[test]
fn an_endless_config_is_refused_at_one_mebibyte() {
    let d = scratch();
    let o = sma(d.path(), &["--config", "/dev/zero", "config"]);
    refused(&o, &["/dev/zero", "1 MiB"]);
}

#[test]
fn out_of_range_config_values_are_refused_by_key_value_and_range() {
    let d = scratch();
    let cases: &[(&str, &[&str])] = &[
        ("[tanh]\nh = 1e308\n", &["tanh.h", "1e308", "1e-4 to 0.1"]),
        (
            "[sensors]\nthermocouple_c_per_count = -0.01\n",
            &["sensors.thermocouple_c_per_count", "-0.01"],
        ),
        (
            "[wire]\nconvection_w_per_m2_k = 1e9\n",
            &["wire.convection_w_per_m2_k", "W/(m²·K)"],
        ),
    ];
    for (i, (text, needles)) in cases.iter().enumerate() {
        let path = d.path().join(format!("c{i}.toml"));
        std::fs::write(&path, text).expect("write");
        let o = sma(
            d.path(),
            &["--config", path.to_str().expect("utf-8"), "config"],
        );
        refused(&o, needles);
    }
    // `sma config` documents each range.
    let text = common::ok(&sma(d.path(), &["config"]));
    assert!(text.contains("allowed 0.0001 to 0.1"), "{text}");
}

#[test]
fn an_unreachable_strain_names_the_supply_limit_not_a_flag() {
    let d = scratch();
    let path = d.path().join("weak.toml");
    std::fs::write(&path, "[supply]\nmax_voltage_v = 1\n").expect("write");
    let o = sma(
        d.path(),
        &[
            "--config",
            path.to_str().expect("utf-8"),
            "test",
            "--controller",
            "pid",
            "--cases",
            "5",
        ],
    );
    let e = stderr(&o);
    assert!(!o.status.success(), "{e}");
    assert!(e.contains("supply.max_voltage_v"), "{e}");
    assert!(!e.contains("--initial"), "blames a flag never given: {e}");
}

#[test]
fn virtual_daq_link_never_deletes_a_file() {
    let d = scratch();
    let file = d.path().join("notes.txt");
    std::fs::write(&file, "precious").expect("seed");
    let mut child = Command::new(bin())
        .current_dir(d.path())
        .args(["virtual-daq", "--link", "notes.txt"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    // It must refuse at once; a server that starts instead is stopped (a
    // hang guard, not a timing assertion).
    let mut status = None;
    for _ in 0..600 {
        if let Some(s) = child.try_wait().expect("wait") {
            status = Some(s);
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    if status.is_none() {
        let _ = child.kill();
        let _ = child.wait();
    }
    let o = child.wait_with_output().expect("output");
    assert_eq!(
        std::fs::read_to_string(&file).expect("still a file"),
        "precious"
    );
    assert_eq!(status.and_then(|s| s.code()), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("notes.txt"), "{}", stderr(&o));
}

/// A tmpfs of `size` mounted at `path`, unmounted when dropped.
struct SmallDisk(std::path::PathBuf);

impl SmallDisk {
    fn mount(path: &Path, size: &str) -> Self {
        std::fs::create_dir_all(path).expect("mount point");
        let o = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(path)
            .output()
            .expect("mount runs");
        assert!(
            o.status.success(),
            "cannot mount a tmpfs (this test needs root): {}",
            stderr(&o)
        );
        Self(path.to_path_buf())
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// Item 7: a full disk during the save truncated a good policy.json. On a
/// real full file system (a 512 KiB tmpfs, filled up), the save fails with
/// a non-zero exit that says why, and the old policy is byte for byte as it
/// was, with no temporary file left beside it.
#[test]
#[ignore = "mounts a tmpfs, which needs root; scripts/test.sh runs it"]
fn a_full_disk_during_the_save_leaves_the_old_policy_whole() {
    let d = scratch();
    let disk = SmallDisk::mount(&d.path().join("small"), "512k");
    let out = disk.0.join("policy.json");
    let out_arg = out.to_str().expect("utf-8");
    // A small policy (two goals) fits.
    let o = learn(
        d.path(),
        &[
            "--episodes",
            "2000",
            "--goals",
            "2,0.5",
            "--tolerance",
            "0.1",
            "--out",
            out_arg,
            "--checkpoint",
            "a.ckpt",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let good = std::fs::read(&out).expect("saved");
    // Fill what is left of the disk.
    {
        use std::io::Write;
        let mut filler = std::fs::File::create(disk.0.join("filler")).expect("filler");
        let block = vec![0x55u8; 4096];
        while filler.write_all(&block).is_ok() {}
        let _ = filler.sync_all();
    }
    // The default policy (every goal) does not fit in what is left.
    let o = learn(
        d.path(),
        &[
            "--episodes",
            "2000",
            "--out",
            out_arg,
            "--checkpoint",
            "b.ckpt",
        ],
    );
    let e = stderr(&o);
    assert!(!o.status.success(), "the save cannot have fitted: {e}");
    assert!(!e.contains("panicked"), "{e}");
    assert!(e.contains("No space left on device"), "{e}");
    assert_eq!(std::fs::read(&out).expect("still there"), good);
    let mut names: Vec<String> = std::fs::read_dir(&disk.0)
        .expect("listing")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["filler", "policy.json"], "no temporary file left");
    // What was learned is not lost: the checkpoint on the other disk.
    assert!(d.path().join("b.ckpt").exists(), "{e}");
}

/// The bound on `--eval-cases` keeps 0, which skips the evaluation (the
/// firmware tests learn their tables that way).
#[test]
fn no_held_out_evaluation_is_still_allowed() {
    let d = scratch();
    let o = sma(
        d.path(),
        &["learn", "--quiet", "--episodes", "500", "--eval-cases", "0"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("no held-out evaluation"), "{out}");
    assert!(d.path().join("policy.json").exists());
}
