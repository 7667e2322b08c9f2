//! The session layer: options checked once with errors that name the
//! parameter as each front-end calls it, the plant of each source, and a
//! learning session that runs end to end and saves what it learned.

use sma_model::{ModelConfig, RigPreset};
use sma_rl::learn::Silent;
use sma_rl::plant::Plant;
use sma_session::learning::{self, evaluation_cases};
use sma_session::learning::{PlantKind, Resume, RunParams};
use sma_session::plant::{self, AnyPlant, PlantSource, StopFlags};
use sma_session::{LearnOptions, Learning, Param, SetupError};

fn options() -> LearnOptions {
    LearnOptions {
        episodes: 3_000,
        ..LearnOptions::defaults(false)
    }
}

/// A change that makes options invalid.
type Spoil = fn(&mut LearnOptions);

#[test]
fn every_bad_option_is_refused_naming_it_both_ways() {
    let cfg = ModelConfig::default();
    let cases: [(Spoil, Param, &str); 7] = [
        (|o| o.episodes = 0, Param::Episodes, "0"),
        (|o| o.max_actions = 0, Param::MaxActions, "0"),
        (|o| o.tolerance_pct = 5.0, Param::Tolerance, "5"),
        (|o| o.eta = 1.5, Param::Eta, "1.5"),
        (|o| o.gamma = 1.0, Param::Gamma, "1"),
        (|o| o.knn = 0, Param::Knn, "0"),
        (|o| o.hold_s = f64::NAN, Param::Hold, "NaN"),
    ];
    for (spoil, param, value) in cases {
        let mut o = options();
        spoil(&mut o);
        let e = Learning::new(&cfg, o, None).expect_err("refused");
        match &e {
            SetupError::Range { param: p, .. } => assert_eq!(*p, param),
            other => panic!("{other:?}"),
        }
        let flag = e.to_string();
        assert!(
            flag.starts_with(&format!("{} {value}", param.flag())),
            "{flag}"
        );
        let keyword = e.message(Param::keyword);
        assert!(
            keyword.starts_with(&format!("{} {value}", param.keyword())),
            "{keyword}"
        );
    }
}

#[test]
fn goals_outside_the_range_are_named_by_position() {
    let mut o = options();
    o.goals_pct = Some(vec![1.0, 7.0]);
    let e = Learning::new(&ModelConfig::default(), o, None).expect_err("7 % is no goal");
    assert!(
        e.message(Param::keyword)
            .starts_with("goals_pct value 2 (7 %)"),
        "{e}"
    );
    assert!(e.to_string().starts_with("--goals value 2 (7 %)"), "{e}");
}

#[test]
fn an_unreachable_goal_names_the_list() {
    // A weak supply: the wire no longer reaches the top of the goal range.
    let mut cfg = ModelConfig::default();
    cfg.supply.max_voltage_v = 2.2;
    let reach = plant::reachable(&cfg, &PlantSource::MODEL, 15.0, 1).expect("opens");
    let (_, hi) = reach.expect("a simulated wire says what it reaches");
    assert!(hi < 0.031, "{hi}");
    let mut o = options();
    o.goals_pct = Some(vec![1.0, 3.1]);
    let e = Learning::new(&cfg, o, reach).expect_err("above what the wire reaches");
    assert!(matches!(e, SetupError::Goals(_)), "{e:?}");
    assert!(
        e.message(Param::keyword).starts_with("goals_pct: value 2"),
        "{e}"
    );
    assert!(e.to_string().starts_with("--goals: value 2"), "{e}");
}

#[test]
fn each_source_opens_its_plant_and_a_device_says_nothing_of_its_range() {
    let cfg = ModelConfig::default();
    let stop = StopFlags::default();
    let model = AnyPlant::open(&cfg, &PlantSource::MODEL, 15.0, 1, &stop).expect("model");
    assert!(!model.is_device() && model.reachable_range().is_some());
    let rig = AnyPlant::open(&cfg, &PlantSource::Rig(RigPreset::Flexinol), 15.0, 1, &stop)
        .expect("preset");
    assert_ne!(
        rig.reachable_range(),
        model.reachable_range(),
        "another wire"
    );
    let link = plant::Link::new("/nonexistent/sma-port", &cfg);
    assert_eq!(
        plant::reachable(&cfg, &PlantSource::Device(link.clone()), 15.0, 1).expect("not opened"),
        None
    );
    let e = AnyPlant::open(&cfg, &PlantSource::Device(link), 15.0, 1, &stop)
        .err()
        .expect("no such port");
    assert!(
        matches!(e, sma_session::OpenError::Device(_))
            && e.to_string().contains("/nonexistent/sma-port"),
        "{e}"
    );
    let e = AnyPlant::open(&cfg, &PlantSource::MODEL, -1.0, 1, &stop)
        .err()
        .expect("negative hold");
    assert!(
        matches!(e, sma_session::OpenError::Hold(h) if h == -1.0),
        "{e}"
    );
}

#[test]
fn a_session_learns_saves_resumes_and_evaluates() {
    let cfg = ModelConfig::default();
    let dir = tempfile::tempdir().expect("tmp");
    let reach = plant::reachable(&cfg, &PlantSource::MODEL, 15.0, 1).expect("opens");
    let mut session = Learning::new(&cfg, options(), reach).expect("valid");
    let mut wire =
        AnyPlant::open(&cfg, &PlantSource::MODEL, 15.0, 1, &StopFlags::default()).expect("wire");
    let (outcome, error) = session.run(&mut wire, &mut Silent);
    assert!(error.is_none());
    assert_eq!(outcome.episodes, 3_000);
    let metadata = session.metadata(&cfg, &outcome);
    assert_eq!((metadata.episodes, metadata.seed), (3_000, 1));
    let policy = session.policy(metadata.clone());
    policy
        .check(std::path::Path::new("learned"))
        .expect("a valid policy");

    // A checkpoint of half the run resumes to the whole run, every
    // parameter taken from the checkpoint: none chosen is a default.
    let ck = dir.path().join("run.ckpt");
    let record = RunParams::new(session.options.clone()).record();
    let bytes =
        sma_rl::policy::encode_checkpoint(&session.table, &metadata, &record).expect("encodes");
    std::fs::write(&ck, bytes).expect("saved");
    let defaults = RunParams::new(LearnOptions::defaults(false));
    let resume = Resume::read(&ck).expect("reads");
    assert_eq!(
        resume
            .params(&defaults, &[])
            .expect("takes the checkpoint's"),
        RunParams::new(session.options.clone())
    );
    let more_episodes = RunParams::new(LearnOptions {
        episodes: 5_000,
        seed: 7,
        ..defaults.options.clone()
    });
    // Episodes chosen extend the run; a seed not chosen is the checkpoint's.
    let params = resume
        .params(&more_episodes, &[Param::Episodes])
        .expect("extends");
    assert_eq!((params.options.episodes, params.options.seed), (5_000, 1));
    let mut more = Learning::new(&cfg, params.options, reach).expect("valid");
    more.resume(&cfg, resume).expect("resumes");
    assert_eq!((more.run.done, more.run.episodes), (3_000, 2_000));
    // A seed chosen that differs is refused by name, in each front-end's words.
    let e = Resume::read(&ck)
        .expect("reads")
        .params(&more_episodes, &[Param::Episodes, Param::Seed])
        .expect_err("another seed");
    assert!(
        e.to_string()
            .contains("--seed 7 differs from the checkpoint's --seed 1"),
        "{e}"
    );
    assert!(
        e.message(Param::keyword)
            .contains("seed 7 differs from the checkpoint's seed 1"),
        "{e}"
    );
    // Another model chosen is refused; none chosen is the checkpoint's.
    let resume = Resume::read(&ck).expect("reads");
    assert_eq!(resume.model(None).expect("the checkpoint's"), cfg);
    let mut other_cfg = cfg;
    other_cfg.supply.max_voltage_v *= 0.9;
    let e = resume.model(Some(&other_cfg)).expect_err("another model");
    assert!(e.to_string().contains("--config"), "{e}");

    // Warm start from the policy file.
    let file = dir.path().join("policy.json");
    policy.save(&file).expect("saved");
    let mut warm = Learning::new(&cfg, options(), reach).expect("valid");
    warm.warm_start(&file).expect("warm start");
    assert_eq!(
        warm.table.policy_table(1),
        policy.table,
        "the greedy policy carries over"
    );

    // Held-out cases lie in the learned range; evaluation cases in the policy's.
    let held = session.held_out_cases(&wire, 50).expect("cases");
    let (lo, hi) = session.goal_range.range;
    assert_eq!(held.len(), 50);
    assert!(held.iter().all(|c| c.goal >= lo && c.goal <= hi));
    let (range, cases) = evaluation_cases(
        policy.metadata.learned_goal_range(),
        reach,
        20,
        &[sma_rl::plant::Branch::Heating],
        2,
        None,
        None,
    )
    .expect("cases");
    assert_eq!(cases.len(), 20);
    assert_eq!(range.range, session.goal_range.range);
    assert!(learning::cases(learning::MAX_CASES + 1, true).is_err());
}

#[test]
fn a_device_plant_observes_the_measured_voltage_current_and_resistance() {
    use sma_daq::virtual_device::Running;
    use sma_session::daq_plant::DaqPlant;
    // The Dynalloy rig's wire: 17 % more resistive actuated, and more so hot.
    let cfg = RigPreset::Dynalloy.config();
    let device = Running::start(&cfg, 1000.0).expect("virtual device");
    let mut plant = DaqPlant::connect(
        &device.path,
        115_200,
        15.0,
        &cfg,
        std::time::Duration::from_millis(500),
    )
    .expect("connects");
    let cold = plant.apply(0.5).expect("hold");
    let hot = plant.apply(2.8).expect("hold");
    // The device's f32 values as it means them (issue 22: `sim --port`
    // printed 2.799999952316284 for 2.8).
    assert_eq!((cold.voltage_v, hot.voltage_v), (0.5, 2.8));
    assert_eq!(hot.measured_voltage_v, Some(2.8));
    for o in [cold, hot] {
        let i = o
            .current_a
            .expect("the virtual device measures the current");
        assert_eq!(o.measured_voltage_v, Some(o.voltage_v), "{o:?}");
        assert_eq!(o.power_w(), Some(o.voltage_v * i));
        let r = o.resistance_ohm().expect("current flows");
        assert!((r - o.voltage_v / i).abs() < 1e-12, "{o:?}");
    }
    let (r_cold, r_hot) = (
        cold.resistance_ohm().expect("cold"),
        hot.resistance_ohm().expect("hot"),
    );
    assert!(
        (r_cold / cfg.wire.resistance_ohm - 1.0).abs() < 0.02,
        "cold: {r_cold} Ω, martensitic {} Ω",
        cfg.wire.resistance_ohm
    );
    assert!(
        r_hot > 1.15 * r_cold,
        "actuated: {r_hot} Ω against {r_cold} Ω cold ({hot:?})"
    );
    // At rest no current flows and no resistance is given.
    let rest = plant.apply(0.0).expect("hold");
    assert_eq!(rest.current_a, Some(0.0));
    assert_eq!(rest.resistance_ohm(), None);
}

/// A session that closes its loop on the strain refuses a device without a
/// position sensor before it drives the wire, and a transducer lost
/// mid-session ends it with the wire at 0 V (a stale or NaN strain must
/// not be taken for a measurement).
#[test]
fn a_device_plant_that_needs_the_position_refuses_a_device_without_it() {
    use sma_daq::driver::DaqError;
    use sma_daq::virtual_device::Running;
    use sma_session::daq_plant::DaqPlant;
    use std::sync::atomic::Ordering;
    let cfg = ModelConfig::default();
    let device = Running::start(&cfg, 1000.0).expect("virtual device");
    let connect = || {
        DaqPlant::connect(
            &device.path,
            115_200,
            15.0,
            &cfg,
            std::time::Duration::from_millis(500),
        )
        .expect("connects")
    };
    device.position.store(false, Ordering::Relaxed);
    let mut plant = connect();
    // A plant that is not told it needs the position reads on.
    assert!(plant.observe().expect("sample").strain.is_nan());
    match plant.require_position() {
        Err(DaqError::NoPosition { port, .. }) => assert_eq!(port, device.path),
        other => panic!("{other:?}"),
    }
    drop(plant);
    device.position.store(true, Ordering::Relaxed);
    let mut plant = connect();
    plant.require_position().expect("the transducer is back");
    let hot = plant.apply(2.8).expect("hold");
    assert!(hot.strain > 0.01, "{hot:?}");
    device.position.store(false, Ordering::Relaxed);
    let err = plant.apply(2.8).expect_err("the position is gone");
    assert!(err.to_string().contains("reports no position"), "{err}");
    // It left the wire at 0 V (read with the transducer back).
    device.position.store(true, Ordering::Relaxed);
    let rest = plant.observe().expect("sample");
    assert_eq!(rest.voltage_v, 0.0, "{rest:?}");
}

/// A checkpoint's record holds every parameter of a run: each one that
/// differs from the defaults reads back as it was (a parameter left out of
/// the record would read back as its default).
#[test]
fn a_run_record_reads_back_every_parameter() {
    let path = std::path::Path::new("run.ckpt");
    let defaults = RunParams::new(LearnOptions::defaults(false));
    let changed = RunParams {
        options: LearnOptions {
            episodes: 1234,
            max_actions: 17,
            tolerance_pct: 0.07,
            goals_pct: Some(vec![0.5, 1.25, 3.0]),
            space: sma_rl::space::Space::TemperatureStrain,
            algorithm: sma_rl::learn::Algorithm::QLearning,
            seed: 42,
            eta: 0.3,
            gamma: 0.8,
            schedule: sma_rl::learn::Schedule::parse("1:0.5,10:0.1").expect("spec"),
            start: sma_rl::learn::Start::Continue,
            knn: 3,
            hold_s: 15.0,
            fast: true,
            dwell_s: Some(0.4),
        },
        noise_strain_pct: 0.01,
        noise_temperature_c: 0.5,
        plant: PlantKind::Rig(RigPreset::Flexinol),
    };
    let back = RunParams::from_record(&changed.record(), path).expect("reads back");
    assert_eq!(back, changed);
    // `--port` and a plain `--hold` (which has no dwell) are below.
    for (key, value) in changed
        .record()
        .into_iter()
        .filter(|(k, _)| k != "--port" && k != "--hold")
    {
        assert_ne!(
            defaults.record()[&key],
            value,
            "{key} is the default: the round trip does not show it is recorded"
        );
    }
    let plain = RunParams {
        options: LearnOptions {
            fast: false,
            hold_s: 2.5,
            ..defaults.options.clone()
        },
        plant: PlantKind::Device,
        ..defaults.clone()
    };
    assert_eq!(
        RunParams::from_record(&plain.record(), path).expect("reads back"),
        plain
    );
    // A record of an older `sma learn`, without `--rig`: the simulated wire.
    let mut old = defaults.record();
    old.remove("--rig");
    assert_eq!(
        RunParams::from_record(&old, path).expect("reads").plant,
        PlantKind::Model
    );
    // A device run needs its device again: a checkpoint does not name it.
    let device_ck = std::env::temp_dir().join(format!("sma-device-{}.ckpt", std::process::id()));
    let cfg = ModelConfig::default();
    let mut short = Learning::new(
        &cfg,
        LearnOptions {
            episodes: 10,
            ..options()
        },
        None,
    )
    .expect("valid");
    let mut wire =
        AnyPlant::open(&cfg, &PlantSource::MODEL, 15.0, 1, &StopFlags::default()).expect("wire");
    let (outcome, _) = short.run(&mut wire, &mut Silent);
    let (table, meta) = (&short.table, short.metadata(&cfg, &outcome));
    let bytes = sma_rl::policy::encode_checkpoint(table, &meta, &plain.record()).expect("encodes");
    std::fs::write(&device_ck, bytes).expect("saved");
    let resume = Resume::read(&device_ck).expect("reads");
    std::fs::remove_file(&device_ck).expect("removed");
    let e = resume.params(&defaults, &[]).expect_err("no device");
    assert!(
        e.to_string().contains("learned on a device") && e.to_string().contains("--port"),
        "{e}"
    );
    let on_device = RunParams {
        plant: PlantKind::Device,
        ..defaults.clone()
    };
    assert_eq!(
        resume
            .params(&on_device, &[Param::Port])
            .expect("the device again"),
        plain
    );
    old.remove("--seed");
    let e = RunParams::from_record(&old, path).expect_err("no seed");
    assert!(e.to_string().contains("does not record --seed"), "{e}");
}
