//! The test vectors of `docs/standalone.md`, read from the file itself and
//! checked against the project's device (issue 23, item 2): each vector is
//! a table image (hex), the commands a host sends (`run`, `wait`, `flash`)
//! and the samples the board reports, one per decision of a run; the
//! device (`sma_daq::device::Device` over a scripted [`Board`]) must apply
//! exactly the voltages, at exactly the device times (µs), and end each run
//! exactly as the document says. Voltages are compared as the shortest
//! decimal that reads back as the same `f32` (so to the bit), times to the
//! µs. The document's `lookup` blocks are checked the same way against the
//! image's `PolicyRef` (state cell, 1-NN and interpolated answers).
//!
//! The images are also checked against the encoder: the document's hex is
//! what `sma_policy::image::encode` makes of the small policies below.
//!
//! # Regenerating the vectors
//!
//! The vectors record what the device does now. When the standalone
//! algorithm changes on purpose (the twin of issue 23, a new image format),
//! regenerate them with
//!
//! ```text
//! SMA_BLESS=1 cargo test -p sma-daq --test standalone
//! ```
//!
//! which rewrites, in `docs/standalone.md`, the image blocks and every
//! line's outputs (the times, the voltages, how each run ended, the
//! lookups' answers) from the current device and encoder, keeping the
//! inputs (the commands, each sample's strain and temperature, each
//! lookup's input). Review the diff: it is the change of
//! behaviour a third-party device must follow. Without `SMA_BLESS` any
//! difference fails the test.

use std::fmt::Write as _;

use sma_daq::device::Device;
use sma_daq::protocol::{
    ErrorCode, Frame, Limits, Request, Response, RunReport, SensedBy, status, table_crc,
};
use sma_daq::store::{PolicyStore, RamFlash};
use sma_policy::lookup::PolicyInput;
use sma_policy::{Fast, Policy};

#[path = "standalone/doc.rs"]
mod doc;
use doc::{Block, blocks, field, image_block, parse_image};

const DOC: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/standalone.md");
const SLOT: u32 = 8 * 1024;

#[path = "standalone/board.rs"]
mod board;
use board::{Event, Reading, STRAIN_COUNTS, Scripted, TEMPERATURE_COUNTS, calibration};

type Dev = Device<Scripted, PolicyStore<RamFlash<Vec<u8>>>>;

/// The tiny policy the vectors' tables are made from.
fn tiny() -> Policy {
    let text = include_str!("../../sma-policy/tests/data/tiny-policy.json");
    serde_json::from_str(text).expect("policy")
}

/// A small directional voltage–strain table (5 strain × 4 voltage nodes ×
/// 4 histories × 4 goals, 8 actions), each entry the tiny policy's answer
/// there rounded to the nearest of its 8 voltages; `fast` with τ 0.9 s and
/// a 0.5 s dwell.
fn small_policy(fast: bool) -> Policy {
    let tiny = tiny();
    let mut p = tiny.clone();
    p.strain_nodes = vec![0.0, 0.008, 0.016, 0.024, 0.033];
    p.second_nodes = vec![0.0, 1.4, 2.0, 2.8];
    p.goal_nodes = vec![0.004, 0.012, 0.02, 0.028];
    p.action_voltages_v = vec![0.0, 1.0, 1.4, 1.7, 2.0, 2.2, 2.5, 2.8];
    p.table.clear();
    for &strain in &p.strain_nodes {
        for &second in &p.second_nodes {
            for d in 0..4 {
                for &goal in &p.goal_nodes {
                    let input = PolicyInput {
                        strain,
                        second,
                        heating: d & 1 == 1,
                        major: d & 2 == 2,
                        goal,
                    };
                    let v = tiny.as_ref().lookup(&input);
                    let a = sma_policy::nearest(&p.action_voltages_v, v);
                    p.table.push(a as u16);
                }
            }
        }
    }
    p.metadata.fast = fast.then_some(Fast {
        tau_s: 0.9,
        dwell_s: 0.5,
    });
    p
}

/// The vectors' images by name: `plain` and `fast` in format 3 (with the
/// tiny policy's model: the twin runs beside the wire), `plain-v2` and
/// `fast-v2` the same tables in format 2 (no model: the table's approach
/// alone).
fn images() -> Vec<(&'static str, Vec<u8>)> {
    let mut out: Vec<(&'static str, Vec<u8>)> = [("plain", false), ("fast", true)]
        .into_iter()
        .flat_map(|(name, fast)| {
            let img = sma_policy::image::encode(&small_policy(fast)).expect("encodes");
            let v2 = sma_policy::image::as_version_2(&img).expect("a valid image");
            let v2_name = if fast { "fast-v2" } else { "plain-v2" };
            [(name, img), (v2_name, v2)]
        })
        .collect();
    // `fast-latent`: the fast table whose model has Flexinol's latent heat
    // (24,200 J/kg): its fast moves force longer through a transformation.
    let mut latent = small_policy(true);
    latent.metadata.model.physics.latent_heat_j_per_kg = 24_200.0;
    out.push((
        "fast-latent",
        sma_policy::image::encode(&latent).expect("encodes"),
    ));
    // `fast-fitted`: the fast table with a model as `sma adapt` fits one
    // (a phase- and temperature-dependent resistance, latent heat, a
    // reversible slope and an offset in the tanh branches).
    let mut fitted = small_policy(true);
    let m = &mut fitted.metadata.model;
    m.tanh.h = 0.034;
    m.tanh.ct_l_c = 47.4;
    m.tanh.ct_r_c = 64.5;
    m.tanh.a_h_per_c = 0.151;
    m.tanh.s_h_per_c = -5.7e-6;
    m.tanh.c_s = -6.6e-6;
    m.physics.austenite_resistance_ratio = 0.84;
    m.physics.resistance_tc_per_c = 1.1e-5;
    m.physics.latent_heat_j_per_kg = 23_500.0;
    m.wire.resistance_ohm = 2.72;
    m.wire.convection_w_per_m2_k = 388.0;
    out.push((
        "fast-fitted",
        sma_policy::image::encode(&fitted).expect("encodes"),
    ));
    out.push((
        "plain-sensed",
        sma_policy::image::encode(&sensed_policy()).expect("encodes"),
    ));
    out.push((
        "plain-knots",
        sma_policy::image::encode(&knots_policy()).expect("encodes"),
    ));
    out
}

/// `plain-knots`: `plain-sensed` whose map also has a part in the
/// temperature (a knots block): 4 knots 10 °C apart from 40 °C, offsets 0,
/// 0, 0.0005, 0.0005 and slopes 0, 0, −0.02, −0.02 (above 50 °C the map
/// reads as an R-phase's would make it).
fn knots_policy() -> Policy {
    use sma_model::sensing::{MAX_KNOTS, TemperatureKnots};
    let mut p = sensed_policy();
    let mut k = TemperatureKnots {
        first_c: 40.0,
        step_c: 10.0,
        count: 4,
        offset: [0.0; MAX_KNOTS],
        slope: [0.0; MAX_KNOTS],
    };
    k.offset[2] = 0.0005;
    k.offset[3] = 0.0005;
    k.slope[2] = -0.02;
    k.slope[3] = -0.02;
    if let Some(m) = p.metadata.sensing.as_mut() {
        m.estimator.knots = Some(k);
    }
    p
}

/// `plain-sensed`: the plain table with a resistance-to-strain map read
/// from the thermocouple (reference 2.5 Ω, 5e-4 /°C; ε = −0.25 x after a
/// rise of the voltage, 0.001 − 0.25 x after a fall; a guard of 0.03 %).
fn sensed_policy() -> Policy {
    use sma_model::sensing::{EstimatorInput, StrainEstimator};
    let mut p = small_policy(false);
    p.metadata.sensing = Some(sma_policy::policy::SensingMap {
        sensor: sma_model::Sensor::ResistanceTemperature,
        calibration: sma_policy::policy::Calibration::Position,
        estimator: StrainEstimator {
            input: EstimatorInput::Thermocouple,
            reference_ohm: 2.5,
            tc_per_c: 5e-4,
            ambient_c: 20.0,
            conductance_w_per_k: 0.05,
            heating: [0.0, -0.25, 0.0, 0.0, 0.0, 0.0],
            cooling: [0.001, -0.25, 0.0, 0.0, 0.0, 0.0],
            rest_strain: None,
            knots: None,
        },
        rms_pct: Some(0.01),
        error_pct: None,
        points: 100,
    });
    p
}

/// A device just reset at device time 0, with `img` in slot A (as a probe
/// leaves it) and the vectors' calibration.
fn device(img: &[u8], readings: Vec<Reading>) -> Dev {
    let mut mem = vec![0xffu8; 2 * SLOT as usize];
    mem[..img.len()].copy_from_slice(img);
    let board = Scripted {
        readings,
        next: 0,
        t_us: 0,
        at_us: 0,
        events: Vec::new(),
        set_v: 0.0,
    };
    let store = PolicyStore::open(RamFlash::new(mem), SLOT).expect("geometry");
    let mut d = Device::with_tables(board, store, "spec", [0, 1, 0], 0, 1.0);
    d.set_calibration(calibration()).expect("valid");
    // The reset's own 0 V is not part of any vector.
    d.board.events.clear();
    d
}

fn ask(d: &mut Dev, seq: u16, body: Request<'_>) -> Option<Response> {
    d.handle(&Frame { seq, body }).map(|f| f.body)
}

/// A `TableBegin`, the chunks and a `TableCommit` of `img`, at the
/// board's time.
fn flash(d: &mut Dev, img: &[u8]) {
    let begin = Request::TableBegin {
        length: img.len() as u32,
        crc32: table_crc(img),
    };
    assert_eq!(ask(d, 1, begin), Some(Response::Ack));
    for (i, chunk) in img.chunks(128).enumerate() {
        let offset = (i * 128) as u32;
        let reply = ask(
            d,
            1,
            Request::TableChunk {
                offset,
                data: chunk,
            },
        );
        assert_eq!(reply, Some(Response::Ack));
    }
    assert!(matches!(
        ask(d, 1, Request::TableCommit),
        Some(Response::Table(_))
    ));
}

/// How a run ended.
#[derive(Debug, Clone, Copy)]
enum End {
    Report(RunReport),
    Error(ErrorCode),
}

/// A `RunToGoal` (a `RunToGoalSensed` on `sensor`) at the board's time,
/// driven to its end: the board's clock jumps from event to event.
fn run(d: &mut Dev, goal: f32, tolerance: f32, max_actions: u16, sensor: Option<SensedBy>) -> End {
    let body = match sensor {
        None => Request::RunToGoal {
            goal_strain: goal,
            tolerance,
            max_actions,
        },
        Some(sensor) => Request::RunToGoalSensed {
            goal_strain: goal,
            tolerance,
            max_actions,
            sensor,
        },
    };
    if let Some(Response::Error(code)) = ask(d, 7, body) {
        return End::Error(code);
    }
    loop {
        let t = d.next_event_us().expect("a run has a next step");
        d.board.t_us = t;
        let mut out = Vec::new();
        d.poll(&mut |f| out.push(f.body));
        for body in out {
            match body {
                Response::Run(report) => return End::Report(report),
                Response::Error(code) => return End::Error(code),
                _ => {}
            }
        }
    }
}

/// The inputs of a sample line: its strain (or, a sensed run's, its
/// voltage and current) and temperature, as `f32`, which the scripted
/// board must report exactly.
fn reading(line: &str) -> Reading {
    let sensed = line.contains(" current ");
    let r = Reading {
        strain: if sensed { 0.0 } else { field(line, "strain") },
        temperature_c: field(line, "temperature"),
        electrical: sensed.then(|| (field(line, "voltage"), field(line, "current"))),
    };
    let exact = |x: f32, k: f32| (x * k).fract() == 0.0 && (x * k).abs() < 1e7;
    assert!(
        exact(r.strain, STRAIN_COUNTS) && exact(r.temperature_c, TEMPERATURE_COUNTS),
        "{line:?}: a vector's strain is a multiple of 2^-20, its temperature of 1/64 °C"
    );
    r
}

/// The lines of one command's outputs: what the device set, from `events`.
fn sets(events: &[Event]) -> String {
    let mut out = Vec::new();
    for e in events {
        if let Event::Set(t, v) = e {
            out.push(format!("{v} V at {t} us"));
        }
    }
    if out.is_empty() {
        return "nothing set".to_string();
    }
    out.join(", ")
}

/// Runs a vector block on a fresh device; returns the block as the device
/// makes it: the same commands and inputs, the device's outputs.
fn regenerate(block: &Block<'_>, images: &[(String, Vec<u8>)]) -> Vec<String> {
    let image = |name: &str| -> &[u8] {
        &images
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no image {name}"))
            .1
    };
    let mut out: Vec<String> = vec![block.lines[0].to_string()];
    let table = block.lines.get(1).and_then(|l| l.strip_prefix("table "));
    let table = table.expect("a vector's second line is `table NAME`");
    out.push(format!("table {table}"));
    let mut d = device(image(table), Vec::new());
    let mut i = 2;
    while i < block.lines.len() {
        let line = block.lines[i];
        // The command without its outputs (`at …`, `-> …`).
        let command = line.split(" at ").next().unwrap_or(line).trim_end();
        let mark = d.board.events.len();
        i += 1;
        match line.split_whitespace().next() {
            Some("wait") => {
                d.board.t_us += field::<u64>(line, "wait");
                out.push(command.to_string());
            }
            Some("flash") => {
                flash(&mut d, image(field::<String>(line, "flash").as_str()));
                let t = d.board.t_us;
                out.push(format!(
                    "{command} at {t} us -> {}",
                    sets(&d.board.events[mark..])
                ));
            }
            Some(verb @ ("run" | "run-sensed")) => {
                let sensor = (verb == "run-sensed").then(|| {
                    match field::<String>(line, "sensor").as_str() {
                        "resistance" => SensedBy::Resistance,
                        "resistance+temperature" => SensedBy::ResistanceTemperature,
                        other => panic!("{line:?}: sensor {other}"),
                    }
                });
                let mut readings = Vec::new();
                while let Some(l) = block.lines.get(i).filter(|l| l.starts_with("sample ")) {
                    readings.push(reading(l));
                    i += 1;
                }
                let t = d.board.t_us;
                let at = out.len();
                out.push(format!("{command} at {t} us"));
                d.board.readings = readings;
                d.board.next = 0;
                let end = run(
                    &mut d,
                    field(line, "goal"),
                    field(line, "tolerance"),
                    field(line, "max_actions"),
                    sensor,
                );
                let lines = run_lines(&d.board, mark, end);
                if let (true, End::Error(code)) = (lines.is_empty(), end) {
                    // Refused at once: no sample was taken.
                    out[at] += &format!(" -> error {code:?}");
                }
                out.extend(lines);
            }
            Some("set") => {
                let voltage_v = field(line, "set");
                assert!(matches!(
                    ask(&mut d, 1, Request::SetVoltage { voltage_v }),
                    Some(Response::Sample(_))
                ));
                let t = d.board.t_us;
                out.push(format!(
                    "{command} at {t} us -> {}",
                    sets(&d.board.events[mark..])
                ));
            }
            Some("limit") => {
                let limits = Limits {
                    max_voltage_v: field(line, "limit"),
                    ..d.limits()
                };
                assert_eq!(
                    ask(&mut d, 1, Request::SetLimits(limits)),
                    Some(Response::Ack)
                );
                let t = d.board.t_us;
                out.push(format!(
                    "{command} at {t} us -> {}",
                    sets(&d.board.events[mark..])
                ));
            }
            _ => panic!("{line:?}: a vector's lines are wait, flash, set, limit, run and sample"),
        }
    }
    out
}

/// Regenerates a `lookup NAME` block: each line's input and the image's
/// state cell, nearest-node and interpolated answers for it.
fn regenerate_lookups(block: &Block<'_>, images: &[(String, Vec<u8>)]) -> Vec<String> {
    let name = block.lines[0].strip_prefix("lookup ").expect("lookup NAME");
    let bytes = &images
        .iter()
        .find(|(n, _)| n == name)
        .expect("a known image")
        .1;
    let image = sma_policy::Image::parse(bytes).expect("a valid image");
    let policy = image.policy();
    let mut out = vec![block.lines[0].to_string()];
    for line in &block.lines[1..] {
        let command = line.split(" ->").next().unwrap_or(line);
        let flag = |key: &str| field::<bool>(command, key);
        let input = PolicyInput {
            strain: f64::from(field::<f32>(command, "strain")),
            second: f64::from(field::<f32>(command, "second")),
            heating: flag("heating"),
            major: flag("major"),
            goal: f64::from(field::<f32>(command, "goal")),
        };
        out.push(format!(
            "{command} -> cell {}, nearest {} V, interpolated {} V",
            policy.state_cell(&input),
            policy.lookup(&input),
            policy.lookup_interpolated(&input)
        ));
    }
    out
}

/// A run's sample lines, from the events since `mark`.
fn run_lines(board: &Scripted, mark: usize, end: End) -> Vec<String> {
    let events = &board.events[mark..];
    let starts: Vec<usize> = (0..events.len())
        .filter(|&k| matches!(events[k], Event::Sample(..)))
        .collect();
    let mut out = Vec::new();
    for (n, &k) in starts.iter().enumerate() {
        let Event::Sample(t, r) = events[k] else {
            unreachable!()
        };
        let next = starts.get(n + 1).copied().unwrap_or(events.len());
        let what = if n + 1 == starts.len() {
            // A sensed run's report gives the device's estimate.
            let estimate = |r: &RunReport| {
                if r.sample.status & status::SENSED != 0 {
                    format!(", estimate {}", r.sample.strain)
                } else {
                    String::new()
                }
            };
            match end {
                End::Report(r) if r.reached => {
                    format!("reached after {} actions{}", r.actions, estimate(&r))
                }
                End::Report(r) => {
                    format!("not reached after {} actions{}", r.actions, estimate(&r))
                }
                End::Error(code) => format!("error {code:?}"),
            }
        } else {
            sets(&events[k + 1..next])
        };
        let inputs = match r.electrical {
            Some((v, i)) => format!("voltage {v} current {i}"),
            None => format!("strain {}", r.strain),
        };
        out.push(format!(
            "sample {inputs} temperature {} at {t} us -> {what}",
            r.temperature_c
        ));
    }
    out
}

/// The document's vectors, run on the device, give the document's outputs
/// (with `SMA_BLESS=1`: the document is rewritten with the device's).
#[test]
fn the_documented_vectors_are_what_the_device_does() {
    let doc = std::fs::read_to_string(DOC).expect("docs/standalone.md");
    let bless = std::env::var_os("SMA_BLESS").is_some();
    let built: Vec<(String, Vec<u8>)> = images()
        .into_iter()
        .map(|(n, b)| (n.to_string(), b))
        .collect();
    let mut replace: Vec<(usize, usize, Vec<String>)> = Vec::new();
    let mut failures = String::new();
    let documented_images: Vec<(String, Vec<u8>)> = blocks(&doc, "image ")
        .iter()
        .map(|b| {
            let (name, bytes) = parse_image(b);
            let (_, want) = built
                .iter()
                .find(|(n, _)| *n == name)
                .expect("a known image");
            let lines = image_block(&name, want);
            if bytes != *want {
                let _ = writeln!(
                    failures,
                    "image {name}: the document's bytes are not the encoder's"
                );
            }
            replace.push((b.start, b.lines.len(), lines));
            (name, bytes)
        })
        .collect();
    assert_eq!(
        documented_images.len(),
        built.len(),
        "every image is in the document"
    );
    // The device runs the bytes a third party reads (the encoder's, when
    // blessing).
    let used = if bless { &built } else { &documented_images };
    let vectors = blocks(&doc, "vector ");
    let lookups = blocks(&doc, "lookup ");
    let all = vectors.iter().map(|b| (b, false));
    for (b, lookup) in all.chain(lookups.iter().map(|b| (b, true))) {
        let lines = if lookup {
            regenerate_lookups(b, used)
        } else {
            regenerate(b, used)
        };
        for (k, (want, got)) in lines.iter().zip(&b.lines).enumerate() {
            if want != got {
                let _ = writeln!(
                    failures,
                    "{}, line {}:\n  document: {got}\n  device:   {want}",
                    b.lines[0],
                    b.start + k + 1
                );
                break;
            }
        }
        if lines.len() != b.lines.len() {
            let _ = writeln!(
                failures,
                "{}: {} lines, the device makes {}",
                b.lines[0],
                b.lines.len(),
                lines.len()
            );
        }
        replace.push((b.start, b.lines.len(), lines));
    }
    if bless {
        let mut lines: Vec<String> = doc.lines().map(str::to_string).collect();
        replace.sort_by_key(|r| std::cmp::Reverse(r.0));
        for (start, len, new) in replace {
            lines.splice(start..start + len, new);
        }
        std::fs::write(DOC, lines.join("\n") + "\n").expect("rewrite docs/standalone.md");
        eprintln!(
            "SMA_BLESS: rewrote {} vectors and {} images in {DOC}",
            vectors.len(),
            built.len()
        );
        return;
    }
    assert!(
        failures.is_empty(),
        "docs/standalone.md disagrees with the device (SMA_BLESS=1 rewrites it):\n{failures}"
    );
    assert!(!lookups.is_empty(), "no lookup vectors in the document");
    assert!(
        vectors.len() >= 5,
        "only {} vectors in the document",
        vectors.len()
    );
}
