//! `sma export`, `sma flash` and `sma run`: the policy table on a
//! microcontroller.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use clap::Args;
use serde_json::json;
use sma_daq::driver::{Daq, DaqError, fault_text};
use sma_daq::protocol::{Request, TableInfo};
use sma_daq::store::layout;
use sma_model::ModelConfig;
use sma_policy::image::{self, Image};
use sma_policy::{Policy, export};
use sma_rl::settle::Settle;

use super::learn::{strains, tolerance};
use super::plant::{connect_device, device_error};
use crate::error::CliError;
use crate::log::{Electrical, Log};
use crate::observer::bar;
use crate::output::write_json;

/// Output formats of `sma export`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// The binary table (docs/policy-format.md), for a probe or QEMU's
    /// `-device loader` at slot A.
    Bin,
    /// A C source file with the binary table as an aligned byte array.
    C,
    /// The policy file (JSON).
    Json,
    /// One row per (state cell, goal cell): the grids and the voltage.
    Csv,
}

/// Write a policy in a form for a microcontroller (or for reading).
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The policy: a policy file (JSON) or a binary table.
    #[arg(long, default_value = "policy.json", value_name = "FILE")]
    policy: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Bin)]
    format: Format,
    /// Output file.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
}

/// Transfer a policy table to a device over the protocol, verified, into
/// its inactive slot; it becomes active only once the device has checked it.
#[derive(Debug, Args)]
pub struct FlashArgs {
    /// The policy: a policy file (JSON) or a binary table.
    #[arg(long, default_value = "policy.json", value_name = "FILE")]
    policy: PathBuf,
    #[command(flatten)]
    link: crate::args::LinkArgs,
    /// Hide the progress bar.
    #[arg(long)]
    quiet: bool,
    /// Test aid: flip the bits of this byte of the image after computing its
    /// CRC, to see the device refuse the transfer.
    #[arg(long, hide = true, value_name = "OFFSET")]
    corrupt_byte: Option<usize>,
    /// Test aid: stop the transfer after this many bytes.
    #[arg(long, hide = true, value_name = "BYTES")]
    stop_after: Option<usize>,
}

/// Reach goals by the device's own table lookup, with no host in the
/// loop; samples stream back, and give each goal's settling time (from the
/// run's start until the strain entered the tolerance band for the last
/// time) and peak temperature. The start is the last streamed sample
/// before the device flagged the run: on a link that loses samples (a
/// QEMU board, whose clock jumps ahead of its pty) the settling time is an
/// upper bound.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Goals, % strain: one, or several (`--goal 2.2,0.8`) run one after
    /// the other, each from where the last left the wire.
    #[arg(long, value_name = "PCT", value_delimiter = ',', num_args = 1.., required = true)]
    goal: Vec<f64>,
    /// Goal tolerance, ± % strain (default: the table's).
    #[arg(long, value_name = "PCT")]
    tolerance: Option<f64>,
    /// Actions allowed.
    #[arg(long, default_value_t = 50, value_name = "N")]
    max_actions: u16,
    /// Samples streamed back per device second, for the settling time and
    /// the peak temperature [default: 50, or less where the device's link
    /// carries less, or more than 1,000 samples a wall second, at its time
    /// scale: 1 on a QEMU board].
    #[arg(long, value_name = "HZ")]
    rate: Option<f64>,
    #[command(flatten)]
    link: crate::args::LinkArgs,
    /// Log the run (samples, the goal) to MCAP.
    #[arg(long, value_name = "FILE.mcap")]
    log: Option<PathBuf>,
    /// Write the outcome as JSON.
    /// `--json` alone or `--json -`: to standard output, the one-line
    /// summary then on standard error.
    #[arg(long, value_name = "FILE", num_args = 0..=1, default_missing_value = "-")]
    json: Option<PathBuf>,
}

/// Clear a device's latched fault.
#[derive(Debug, Args)]
pub struct ClearFaultArgs {
    /// The device's serial port (`sma ports` lists ports).
    #[arg(long, value_name = "DEV")]
    port: String,
    /// Baud rate.
    #[arg(long, default_value_t = 115_200, value_name = "N")]
    baud: u32,
    /// How long to wait for a reply, ms.
    #[arg(long, default_value_t = 1000, value_name = "MS")]
    timeout_ms: u64,
}

/// A policy as a binary image, from a JSON policy file or a binary table.
fn load_image(path: &Path) -> Result<(Vec<u8>, Option<Policy>), CliError> {
    let bytes = crate::readlog::read_bounded(path, sma_policy::policy::MAX_POLICY_BYTES, "policy")
        .map_err(|e| CliError::Usage(format!("--policy {}: {e}", path.display())))?;
    if bytes.starts_with(&image::MAGIC) {
        Image::parse(&bytes).map_err(|e| {
            CliError::Usage(format!(
                "--policy {}: not a valid table: {e}",
                path.display()
            ))
        })?;
        return Ok((bytes, None));
    }
    let policy = Policy::load(path).map_err(|e| CliError::Usage(format!("--policy {e}")))?;
    let bytes = image::encode(&policy).map_err(|e| {
        CliError::Usage(format!(
            "--policy {}: cannot be written as a table: {e}",
            path.display()
        ))
    })?;
    Ok((bytes, Some(policy)))
}

fn describe(img: &Image<'_>) -> String {
    let [s, t, g, a] = img.counts();
    let dirs = if img.directional() {
        " × 4 histories"
    } else {
        ""
    };
    let shape = img.shape();
    format!(
        "{} bytes ({s} strain × {t} second nodes{dirs} × {g} goals, {a} actions; {} distinct rows, {} bits an entry), CRC-32 {:#010x}",
        img.len(),
        shape.rows,
        shape.bits,
        img.crc32()
    )
}

/// `sma export`.
pub fn export(args: &ExportArgs) -> Result<(), CliError> {
    crate::atomic::check_flags(&[("--out", Some(args.out.as_path()))])?;
    let (bytes, policy) = load_image(&args.policy)?;
    let img = Image::parse(&bytes).expect("checked when loaded");
    if img.len() as u32 > layout::SLOT_SIZE - sma_daq::store::MARKERS {
        eprintln!(
            "warning: {} bytes do not fit a {}-byte slot of the reference layout",
            img.len(),
            layout::SLOT_SIZE - sma_daq::store::MARKERS
        );
    }
    let out = &args.out;
    match args.format {
        Format::Bin => crate::atomic::write(out, &bytes)?,
        Format::C => {
            let comment = format!(
                "Written by sma {}.\n{}\nPlace it at {:#010x} (slot A) or parse it where it lies.",
                env!("CARGO_PKG_VERSION"),
                describe(&img),
                layout::SLOT_A_ADDR
            );
            crate::atomic::write(out, export::c_source(&img, &comment).as_bytes())?
        }
        Format::Json => {
            let policy = policy.ok_or_else(|| {
                CliError::Usage(format!(
                    "--format json needs a policy file; {} is a binary table",
                    args.policy.display()
                ))
            })?;
            let text = policy
                .to_json()
                .map_err(|e| CliError::Usage(e.to_string()))?;
            crate::atomic::write(out, text.as_bytes())?;
        }
        Format::Csv => crate::atomic::write_with(out, |w| {
            let mut w = std::io::BufWriter::new(w);
            export::write_csv(&mut w, &img)?;
            w.flush()
        })?,
    }
    let summary = format!(
        "{} → {} ({}): {}; program at {:#010x} (slot A) with a probe, or `sma flash`",
        args.policy.display(),
        out.display(),
        format!("{:?}", args.format).to_lowercase(),
        describe(&img),
        layout::SLOT_A_ADDR
    );
    if crate::atomic::is_stdout(out) {
        // The table itself is on standard output.
        eprintln!("{summary}");
    } else {
        crate::outln!("{summary}")?;
    }
    Ok(())
}

fn plant_err(e: DaqError) -> CliError {
    device_error(e)
}

/// Connects and prepares the session (see [`connect_device`]).
fn connect(
    cfg: &ModelConfig,
    link: &crate::args::LinkArgs,
) -> Result<(tokio::runtime::Runtime, Daq), CliError> {
    let c = connect_device(cfg, &link.link(cfg))?;
    Ok((c.runtime, c.daq))
}

/// `sma clear-fault`: reports the latched fault, clears it, and reads a
/// sample back to show it is gone.
pub fn clear_fault(_cfg: &ModelConfig, args: &ClearFaultArgs) -> Result<(), CliError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::io(&args.port, e))?;
    let message = rt
        .block_on(async {
            let mut daq = Daq::connect(
                &args.port,
                args.baud,
                Duration::from_millis(args.timeout_ms.max(1)),
            )
            .await?;
            let before = daq.clear_fault().await?;
            let after = daq.read_sample().await?.status & sma_daq::driver::FAULT_FLAGS;
            if after != 0 {
                return Err(DaqError::Faulted {
                    port: args.port.clone(),
                    status: after,
                });
            }
            Ok(if before == 0 {
                format!("{}: no fault was latched", args.port)
            } else {
                format!(
                    "{}: cleared a latched fault ({}); the device takes voltage commands again",
                    args.port,
                    fault_text(before)
                )
            })
        })
        .map_err(device_error)?;
    crate::outln!("{message}")
}

fn table_line(t: &TableInfo) -> String {
    format!(
        "slot {} generation {}, {} bytes, CRC-32 {:#010x}",
        ["A", "B"][usize::from(t.slot.min(1))],
        t.generation,
        t.length,
        t.crc32
    )
}

/// `sma flash`.
pub fn flash(cfg: &ModelConfig, args: &FlashArgs) -> Result<(), CliError> {
    let (bytes, _) = load_image(&args.policy)?;
    let img = Image::parse(&bytes).expect("checked when loaded");
    let mut sent_bytes = bytes.clone();
    if let Some(i) = args.corrupt_byte {
        let n = sent_bytes.len();
        let b = sent_bytes.get_mut(i).ok_or_else(|| {
            CliError::Usage(format!("--corrupt-byte {i}: the image has {n} bytes"))
        })?;
        *b ^= 0xff;
    }
    let (rt, mut daq) = connect(cfg, &args.link)?;
    let stop = crate::signals::stop_flag();
    rt.block_on(async {
        // Announced for the true image, so a transfer damaged on the way is refused.
        let crc = daq.announced_crc(&bytes);
        let before = daq.table_info().await.map_err(plant_err)?;
        let progress = bar(bytes.len() as u64, args.quiet, "flash");
        let started = Instant::now();
        let traffic = daq.traffic();
        let limit = args.stop_after.unwrap_or(usize::MAX);
        let result = daq
            .flash_table(&sent_bytes, crc, &mut |sent| {
                if let Some(b) = &progress {
                    b.set_position(sent as u64);
                }
                sent < limit && !stop.load(Ordering::Relaxed)
            })
            .await;
        if let Some(b) = &progress {
            b.finish_and_clear();
        }
        let elapsed = started.elapsed().as_secs_f64();
        let info = match result {
            Ok(info) => info,
            Err(e) => {
                // Say what is active now: the point of A/B slots.
                let now = daq.table_info().await.ok().flatten();
                let active = now
                    .or(before)
                    .map_or("no table".to_string(), |t| table_line(&t));
                if stop.load(Ordering::Relaxed) {
                    eprintln!("{e}; active: {active}");
                    return Err(CliError::Interrupted);
                }
                let why = match &e {
                    sma_daq::driver::DaqError::Refused {
                        request: "TableBegin",
                        code: sma_daq::protocol::ErrorCode::BadValue,
                        ..
                    } => format!(
                        " (a {}-byte table does not fit the device's slots; \
                         learn for fewer goals or a coarser --tolerance)",
                        sent_bytes.len()
                    ),
                    _ => String::new(),
                };
                return Err(CliError::Device {
                    source: e,
                    hint: format!("{why}; active: {active}"),
                });
            }
        };
        let check = daq.table_info().await.map_err(plant_err)?;
        if check != Some(info) || info.crc32 != img.crc32() || info.length as usize != bytes.len() {
            return Err(CliError::Plant(format!(
                "{}: the device reports {} after the transfer, expected {} bytes with CRC-32 {:#010x}",
                args.link.port,
                check.map_or("no table".into(), |t| table_line(&t)),
                bytes.len(),
                img.crc32()
            )));
        }
        let wire = daq.traffic().since(traffic);
        crate::outln!(
            "{} → {}: {}; verified, active: {} ({:.1} s, {:.0} kB/s; {} bytes sent and {} received, at least {:.1} s on a UART at {} baud)",
            args.policy.display(),
            args.link.port,
            describe(&img),
            table_line(&info),
            elapsed,
            bytes.len() as f64 / elapsed.max(1e-9) / 1e3,
            wire.sent,
            wire.received,
            wire.wire_s(args.link.options.baud),
            args.link.options.baud
        )?;
        Ok(())
    })
}

/// Default stream rate of `sma run`, samples per device second.
const RUN_RATE_HZ: f64 = 50.0;

/// `sma run`.
pub fn run(cfg: &ModelConfig, args: &RunArgs) -> Result<(), CliError> {
    crate::atomic::check_flags(&[
        ("--log", args.log.as_deref()),
        ("--json", args.json.as_deref()),
    ])?;
    let range = (cfg.preisach.strain_min, cfg.preisach.strain_max);
    let goals = strains(sma_session::Param::Goal, &args.goal, range)?;
    if let Some(rate) = args.rate {
        if !(rate.is_finite() && rate > 0.0 && rate <= 1000.0) {
            return Err(CliError::Usage(format!(
                "--rate {rate}: must be above 0 and at most 1000 samples per device second"
            )));
        }
    }
    if args.max_actions == 0 {
        return Err(CliError::Usage(
            "--max-actions 0: must be at least 1".into(),
        ));
    }
    let explicit_tolerance = args.tolerance.map(tolerance).transpose()?;
    let mut log = args
        .log
        .as_deref()
        .map(|p| Log::create(p, "run", None, cfg))
        .transpose()?;
    let length_mm = cfg.wire.length_m * 1e3;
    let (rt, mut daq) = connect(cfg, &args.link)?;
    let info = *daq.info();
    let capabilities = info.capabilities;
    // The default rate, within what the link carries at the device's time
    // scale (a QEMU board runs 1000 device seconds a wall second) and
    // what a loaded host reads (`DEFAULT_STREAM_WALL_HZ`).
    let rate = args.rate.unwrap_or_else(|| daq.stream_hz(RUN_RATE_HZ, 1.0));
    let stop = crate::signals::stop_flag();
    let outcome = rt.block_on(async {
        let table = daq.table_info().await.map_err(plant_err)?.ok_or_else(|| {
            CliError::Plant(format!(
                "{}: the device has no policy table; put one there with `sma flash --policy FILE --port {}`",
                args.link.port, args.link.port
            ))
        })?;
        let tol = explicit_tolerance.unwrap_or(f64::from(table.tolerance));
        daq.start_stream(rate).await.map_err(plant_err)?;
        let mut log_err = None;
        let mut runs = Vec::new();
        let mut result = Ok(());
        for &goal in &goals {
            // The run starts when the device takes the request, which may be
            // many device seconds after the host sent it (a QEMU board's
            // clock runs at 1000× while it waits): the device reports when
            // (`started_us`), and the samples streamed from then on are the
            // run's; the last one before it is the wire at the start.
            let mut streamed: Vec<(f64, f64, f64)> = Vec::new();
            let report = daq
                .run_to_goal(
                    goal,
                    tol,
                    args.max_actions,
                    f64::from(table.hold_s),
                    &mut |s| {
                        let t = s.time_us as f64 * 1e-6;
                        streamed.push((t, f64::from(s.strain), f64::from(s.temperature_c)));
                        if let (Some(log), None) = (&mut log, &log_err) {
                            if let Err(e) = log.sample_measured(
                                t,
                                f64::from(s.commanded_v),
                                f64::from(s.temperature_c),
                                f64::from(s.strain),
                                length_mm * (1.0 - f64::from(s.strain)),
                                Electrical::of_sample(s, capabilities),
                            ) {
                                log_err = Some(e);
                            }
                        }
                        !stop.load(Ordering::Relaxed)
                    },
                )
                .await;
            match report {
                Ok(r) => {
                    let s = r.sample;
                    let t = s.time_us as f64 * 1e-6;
                    let start = (r.started_us as f64 * 1e-6).min(t);
                    let mut settle = Settle::new(goal, tol, start);
                    // The wire at the start: the last sample before it
                    // (placed at the start), else the first of the run.
                    let at_start = streamed.iter().rev().find(|p| p.0 <= start);
                    if let Some(&(_, strain, temperature_c)) = at_start {
                        settle.sample(start, strain, temperature_c);
                    }
                    for &(ts, strain, temperature_c) in streamed.iter().filter(|p| p.0 > start && p.0 < t) {
                        settle.sample(ts, strain, temperature_c);
                    }
                    settle.sample(t, f64::from(s.strain), f64::from(s.temperature_c));
                    runs.push((goal, r, settle));
                    if !r.reached {
                        break;
                    }
                }
                Err(e) => {
                    result = Err(e);
                    break;
                }
            }
        }
        // Leave the wire at 0 V and the device idle whatever happened: the
        // stream first (its flood can hide the other requests), then 0 V. A
        // device left streaming or at a voltage trips its watchdog when we
        // go, and the next session finds that fault latched: say so.
        let stream_stopped = daq.stop_stream().await;
        let stopped = daq.request(&Request::Stop).await;
        for (what, r) in [("StopStream", stream_stopped.err()), ("Stop", stopped.err())] {
            if let Some(e) = r {
                eprintln!("warning: {what} at the end of the run failed: {e}");
            }
        }
        if let Some(e) = log_err {
            return Err(e);
        }
        match result {
            Ok(()) => Ok((runs, tol, table)),
            Err(DaqError::Cancelled { .. }) => Err(CliError::Interrupted),
            Err(e) => Err(plant_err(e)),
        }
    });
    let daq_limits = daq.info().limits;
    let (runs, tol, table) = match outcome {
        Ok(o) => o,
        Err(e) => {
            if let Some(log) = log {
                log.finish()?;
            }
            return Err(e);
        }
    };
    let mut per_goal = Vec::new();
    let mut settles = Vec::new();
    let mut all_reached = runs.len() == goals.len();
    for (goal, report, settle) in &runs {
        let (goal, report) = (*goal, *report);
        let s = report.sample;
        let t_end = s.time_us as f64 * 1e-6;
        if let Some(log) = &mut log {
            log.goal(settle.start_s(), goal, tol)?;
            log.sample_measured(
                t_end,
                f64::from(s.commanded_v),
                f64::from(s.temperature_c),
                f64::from(s.strain),
                length_mm * (1.0 - f64::from(s.strain)),
                Electrical::of_sample(&s, capabilities),
            )?;
        }
        let strain = f64::from(s.strain);
        let duration_s = t_end - settle.start_s();
        let settle_s = settle.settle_s().filter(|_| report.reached);
        if let Some(x) = settle_s {
            settles.push(x);
        }
        all_reached &= report.reached;
        let electrical = Electrical::of_sample(&s, capabilities);
        per_goal.push(json!({
            "goal_pct": goal * 100.0,
            "tolerance_pct": tol * 100.0,
            "reached": report.reached,
            "settle_s": settle_s,
            "peak_temperature_c": settle.peak_c(),
            "actions": report.actions,
            "final_pct": strain * 100.0,
            "error_pct": (strain - goal) * 100.0,
            "temperature_c": s.temperature_c,
            "voltage_v": s.commanded_v,
            "measured_voltage_v": electrical.measured_voltage_v,
            "current_a": electrical.current_a,
            "resistance_ohm": electrical.resistance_ohm(f64::from(s.commanded_v)),
            "device_time_s": duration_s,
        }));
        let verdict = if report.reached {
            "reached"
        } else {
            "NOT reached"
        };
        crate::outln!(
            "goal {:.3} ± {:.3} % {verdict} on the device: settle {}, peak {:.1} °C; {:.3} % after {} action{} ({:.1} s device time, table {}); 0 V applied",
            goal * 100.0,
            tol * 100.0,
            settle_s.map_or("—".to_string(), |x| format!("{x:.2} s")),
            settle.peak_c(),
            strain * 100.0,
            report.actions,
            if report.actions == 1 { "" } else { "s" },
            duration_s,
            table_line(&table)
        )?;
    }
    if let Some(log) = log {
        log.finish()?;
    }
    let mean_settle_s =
        (!settles.is_empty()).then(|| settles.iter().sum::<f64>() / settles.len() as f64);
    let mut sorted = settles.clone();
    sorted.sort_by(f64::total_cmp);
    let p95_settle_s = sma_rl::settle::percentile(&sorted, 0.95);
    let max_settle_s = sorted.last().copied();
    if goals.len() > 1 {
        crate::outln!(
            "settle over {} goal{}: mean {}, p95 {}, max {}; peak {:.1} °C; {}/{} reached within ±{:.3} %",
            runs.len(),
            if runs.len() == 1 { "" } else { "s" },
            fmt_s(mean_settle_s),
            fmt_s(p95_settle_s),
            fmt_s(max_settle_s),
            runs.iter().map(|r| r.2.peak_c()).fold(f64::NAN, f64::max),
            runs.iter().filter(|r| r.1.reached).count(),
            goals.len(),
            tol * 100.0
        )?;
    }
    if let Some(path) = &args.json {
        // The last goal's fields at the top level (all of them for one
        // goal), every goal's under `goals`, and the summary.
        let mut out = per_goal.last().cloned().unwrap_or_else(|| json!({}));
        out["reached"] = json!(all_reached);
        out["goals"] = json!(per_goal);
        out["mean_settle_s"] = json!(mean_settle_s);
        out["p95_settle_s"] = json!(p95_settle_s);
        out["max_settle_s"] = json!(max_settle_s);
        out["stream_rate_hz"] = json!(rate);
        out["max_temperature_c"] = json!(daq_limits.max_temperature_c);
        out["table"] = json!({"slot": table.slot, "generation": table.generation,
                              "length": table.length, "crc32": table.crc32});
        write_json(path, &out)?;
    }
    if all_reached {
        Ok(())
    } else {
        Err(CliError::Plant(format!(
            "{}: a goal was not reached within {} actions",
            args.link.port, args.max_actions
        )))
    }
}

fn fmt_s(x: Option<f64>) -> String {
    x.map_or("—".to_string(), |x| format!("{x:.2} s"))
}
