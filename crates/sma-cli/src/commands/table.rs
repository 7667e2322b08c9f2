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

/// Reach a goal by the device's own table lookup, with no host in the
/// loop; samples stream back.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Goal, % strain.
    #[arg(long, value_name = "PCT")]
    goal: f64,
    /// Goal tolerance, ± % strain (default: the table's).
    #[arg(long, value_name = "PCT")]
    tolerance: Option<f64>,
    /// Actions allowed.
    #[arg(long, default_value_t = 50, value_name = "N")]
    max_actions: u16,
    /// Samples streamed back per device second.
    #[arg(long, default_value_t = 10.0, value_name = "HZ")]
    rate: f64,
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

/// `sma run`.
pub fn run(cfg: &ModelConfig, args: &RunArgs) -> Result<(), CliError> {
    crate::atomic::check_flags(&[
        ("--log", args.log.as_deref()),
        ("--json", args.json.as_deref()),
    ])?;
    let range = (cfg.preisach.strain_min, cfg.preisach.strain_max);
    let goal = strains(sma_session::Param::Goal, &[args.goal], range)?[0];
    if !(args.rate.is_finite() && args.rate > 0.0 && args.rate <= 1000.0) {
        return Err(CliError::Usage(format!(
            "--rate {}: must be above 0 and at most 1000 samples per device second",
            args.rate
        )));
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
    let capabilities = daq.info().capabilities;
    let stop = crate::signals::stop_flag();
    let outcome = rt.block_on(async {
        let table = daq.table_info().await.map_err(plant_err)?.ok_or_else(|| {
            CliError::Plant(format!(
                "{}: the device has no policy table; put one there with `sma flash --policy FILE --port {}`",
                args.link.port, args.link.port
            ))
        })?;
        let tol = explicit_tolerance.unwrap_or(f64::from(table.tolerance));
        daq.start_stream(args.rate).await.map_err(plant_err)?;
        let mut first_t = None;
        let mut log_err = None;
        let mut last = None;
        let report = daq
            .run_to_goal(
                goal,
                tol,
                args.max_actions,
                f64::from(table.hold_s),
                &mut |s| {
                    let t = s.time_us as f64 * 1e-6;
                    if first_t.is_none() {
                        first_t = Some(t);
                    }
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
                    last = Some(*s);
                    !stop.load(Ordering::Relaxed)
                },
            )
            .await;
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
        match report {
            Ok(r) => Ok((r, tol, table, first_t)),
            Err(DaqError::Cancelled { .. }) => Err(CliError::Interrupted),
            Err(e) => Err(plant_err(e)),
        }
    });
    let (report, tol, table, first_t) = match outcome {
        Ok(o) => o,
        Err(e) => {
            if let Some(log) = log {
                log.finish()?;
            }
            return Err(e);
        }
    };
    let s = report.sample;
    let t_end = s.time_us as f64 * 1e-6;
    if let Some(log) = &mut log {
        log.goal(first_t.unwrap_or(t_end), goal, tol)?;
        log.sample_measured(
            t_end,
            f64::from(s.commanded_v),
            f64::from(s.temperature_c),
            f64::from(s.strain),
            length_mm * (1.0 - f64::from(s.strain)),
            Electrical::of_sample(&s, capabilities),
        )?;
    }
    if let Some(log) = log {
        log.finish()?;
    }
    let strain = f64::from(s.strain);
    let duration_s = t_end - first_t.unwrap_or(t_end);
    let electrical = Electrical::of_sample(&s, capabilities);
    if let Some(path) = &args.json {
        write_json(
            path,
            &json!({
                "goal_pct": goal * 100.0,
                "tolerance_pct": tol * 100.0,
                "reached": report.reached,
                "actions": report.actions,
                "final_pct": strain * 100.0,
                "error_pct": (strain - goal) * 100.0,
                "temperature_c": s.temperature_c,
                "voltage_v": s.commanded_v,
                "measured_voltage_v": electrical.measured_voltage_v,
                "current_a": electrical.current_a,
                "resistance_ohm": electrical.resistance_ohm(f64::from(s.commanded_v)),
                "device_time_s": duration_s,
                "table": {"slot": table.slot, "generation": table.generation,
                          "length": table.length, "crc32": table.crc32},
            }),
        )?;
    }
    let verdict = if report.reached {
        "reached"
    } else {
        "NOT reached"
    };
    crate::outln!(
        "goal {:.3} ± {:.3} % {verdict} on the device: {:.3} % after {} action{} ({:.0} s device time, table {}); 0 V applied",
        goal * 100.0,
        tol * 100.0,
        strain * 100.0,
        report.actions,
        if report.actions == 1 { "" } else { "s" },
        duration_s,
        table_line(&table)
    )?;
    if report.reached {
        Ok(())
    } else {
        Err(CliError::Plant(format!(
            "{}: the goal was not reached within {} actions",
            args.link.port, args.max_actions
        )))
    }
}
