//! `sma export`, `sma flash` and `sma run`: the policy table on a
//! microcontroller.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::Args;
use sma_daq::driver::Daq;
use sma_daq::store::layout;
use sma_model::ModelConfig;
use sma_policy::image::{self, Image};
use sma_policy::{Policy, export};

use sma_session::device::FlashError;

use super::plant::{connect_device, device_error};
use crate::error::CliError;
use crate::observer::bar;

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
    let (rt, mut daq) = sma_session::device::connect_bare(
        &args.port,
        args.baud,
        Duration::from_millis(args.timeout_ms.max(1)),
    )
    .map_err(device_error)?;
    let message = rt
        .block_on(async {
            let report = sma_session::device::clear_fault(&mut daq).await?;
            Ok(if report.cleared.is_empty() {
                format!("{}: no fault was latched", args.port)
            } else {
                format!(
                    "{}: cleared a latched fault ({}); the device takes voltage commands again",
                    args.port,
                    sma_daq::driver::fault_text(report.bits)
                )
            })
        })
        .map_err(device_error)?;
    crate::outln!("{message}")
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
        let progress = bar(bytes.len() as u64, args.quiet, "flash");
        let limit = args.stop_after.unwrap_or(usize::MAX);
        let result = sma_session::device::flash(&mut daq, &bytes, &sent_bytes, &mut |sent| {
            if let Some(b) = &progress {
                b.set_position(sent as u64);
            }
            sent < limit && !stop.load(Ordering::Relaxed)
        })
        .await;
        if let Some(b) = &progress {
            b.finish_and_clear();
        }
        let report = match result {
            Ok(r) => r,
            Err(e) if stop.load(Ordering::Relaxed) => {
                eprintln!("{e}");
                return Err(CliError::Interrupted);
            }
            Err(FlashError::Transfer { source, hint, active }) => {
                return Err(CliError::Device {
                    source,
                    hint: format!(
                        "{hint}; active: {}",
                        active.map_or("no table".to_string(), |t| t.line())
                    ),
                });
            }
            Err(e) => return Err(CliError::Plant(e.to_string())),
        };
        let baud = args.link.options.baud;
        crate::outln!(
            "{} → {}: {}; verified, active: {} ({:.1} s, {:.0} kB/s; {} bytes sent and {} received, at least {:.1} s on a UART at {baud} baud)",
            args.policy.display(),
            args.link.port,
            describe(&img),
            report.table.line(),
            report.elapsed_s,
            bytes.len() as f64 / report.elapsed_s.max(1e-9) / 1e3,
            report.sent_bytes,
            report.received_bytes,
            report.wire_s(baud),
        )?;
        Ok(())
    })
}
