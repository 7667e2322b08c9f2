//! Device chores every front-end runs: flashing a policy table (verified,
//! A/B slots) and clearing a latched fault, once for `sma flash` /
//! `sma clear-fault` and `Daq.flash` / `Daq.clear_fault`.

use std::time::{Duration, Instant};

use sma_daq::driver::{Daq, DaqError, FAULT_FLAGS, Traffic};
use sma_daq::protocol::{ErrorCode, TableInfo};

use crate::standalone::TableSummary;

/// A bare connection to `port`, with the runtime it runs on: the
/// handshake only (no limits, calibration or fault check; see
/// [`crate::plant::connect`] for a session's), for chores that must leave
/// the device's setup as it is, such as clearing a fault.
pub fn connect_bare(
    port: &str,
    baud: u32,
    timeout: Duration,
) -> Result<(tokio::runtime::Runtime, Daq), DaqError> {
    let runtime = sma_daq::driver::runtime(port)?;
    let daq = runtime.block_on(Daq::connect(port, baud, timeout))?;
    Ok((runtime, daq))
}

/// A verified transfer.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FlashReport {
    /// The table now active (read back after the transfer).
    pub table: TableSummary,
    /// The table active before, if there was one.
    pub before: Option<TableSummary>,
    /// Wall time of the transfer, s.
    pub elapsed_s: f64,
    /// Bytes the host wrote.
    pub sent_bytes: u64,
    /// Bytes the host read.
    pub received_bytes: u64,
}

impl FlashReport {
    /// The least time the transfer's bytes take on a UART at `baud`, s.
    pub fn wire_s(&self, baud: u32) -> f64 {
        Traffic {
            sent: self.sent_bytes,
            received: self.received_bytes,
        }
        .wire_s(baud)
    }
}

/// Why a transfer failed; what is active on the device is said with it
/// (the point of A/B slots: a failed transfer keeps the old table).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FlashError {
    /// The transfer failed or was refused.
    #[error("{source}{hint}; active: {}", active_text(.active))]
    Transfer {
        /// The driver's error.
        #[source]
        source: DaqError,
        /// What it likely means, if something can be said (starts with "; ").
        hint: String,
        /// The table active after the failure.
        active: Option<TableSummary>,
    },
    /// The device reports another table than the one sent.
    #[error(
        "{port}: the device reports {} after the transfer, expected {expected_length} bytes with CRC-32 {expected_crc32:#010x}",
        active_text(.active)
    )]
    Mismatch {
        /// The port.
        port: String,
        /// What it reports.
        active: Option<TableSummary>,
        /// The image's length.
        expected_length: usize,
        /// The image's CRC-32.
        expected_crc32: u32,
    },
}

fn active_text(t: &Option<TableSummary>) -> String {
    t.map_or("no table".to_string(), |t| t.line())
}

impl FlashError {
    /// The driver's error behind it, if one.
    pub fn daq(&self) -> Option<&DaqError> {
        match self {
            FlashError::Transfer { source, .. } => Some(source),
            FlashError::Mismatch { .. } => None,
        }
    }
}

/// Transfers the table `image` to the device's inactive slot, announced
/// with the CRC of `image` but sending `sent` (the same bytes, unless a
/// test damages them on the way), and checks that the device reports it
/// active. `progress` gets the bytes sent so far and may stop the transfer
/// by returning `false`.
pub async fn flash(
    daq: &mut Daq,
    image: &[u8],
    sent: &[u8],
    progress: &mut dyn FnMut(usize) -> bool,
) -> Result<FlashReport, FlashError> {
    let transfer =
        |source: DaqError, hint: String, active: Option<TableInfo>| FlashError::Transfer {
            source,
            hint,
            active: active.as_ref().map(TableSummary::from),
        };
    let crc = daq.announced_crc(image);
    let before = daq
        .table_info()
        .await
        .map_err(|e| transfer(e, String::new(), None))?;
    let started = Instant::now();
    let traffic = daq.traffic();
    let info = match daq.flash_table(sent, crc, progress).await {
        Ok(info) => info,
        Err(e) => {
            let hint = match &e {
                DaqError::Refused {
                    request: "TableBegin",
                    code: ErrorCode::BadValue,
                    ..
                } => format!(
                    " (a {}-byte table does not fit the device's slots; learn for fewer goals or a coarser --tolerance)",
                    sent.len()
                ),
                _ => String::new(),
            };
            // Say what is active now.
            let now = daq.table_info().await.ok().flatten().or(before);
            return Err(transfer(e, hint, now));
        }
    };
    let elapsed_s = started.elapsed().as_secs_f64();
    let wire = daq.traffic().since(traffic);
    let check = daq
        .table_info()
        .await
        .map_err(|e| transfer(e, String::new(), Some(info)))?;
    // The image's own CRC-32 (its last four bytes, as the device reports it).
    let expected_crc32 = sma_policy::image::Image::parse(image).map_or(crc, |i| i.crc32());
    if check != Some(info) || info.length as usize != image.len() || info.crc32 != expected_crc32 {
        return Err(FlashError::Mismatch {
            port: daq.port_name().to_string(),
            active: check.as_ref().map(TableSummary::from),
            expected_length: image.len(),
            expected_crc32,
        });
    }
    Ok(FlashReport {
        table: TableSummary::from(&info),
        before: before.as_ref().map(TableSummary::from),
        elapsed_s,
        sent_bytes: wire.sent,
        received_bytes: wire.received,
    })
}

/// What clearing a fault found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ClearReport {
    /// The faults that were latched, by name (`watchdog`,
    /// `over_temperature`); empty if none was.
    pub cleared: Vec<&'static str>,
    /// Their status bits.
    #[serde(skip)]
    pub bits: u16,
}

/// The names of the fault flags in `status`.
pub fn fault_names(status: u16) -> Vec<&'static str> {
    use sma_daq::protocol::status;
    [
        (status::WATCHDOG, "watchdog"),
        (status::OVER_TEMPERATURE, "over_temperature"),
    ]
    .into_iter()
    .filter(|&(bit, _)| status & bit != 0)
    .map(|(_, name)| name)
    .collect()
}

/// Clears a latched fault and reads a sample back to check that it is
/// gone (a fault that latches again at once, the rig still too hot, is an
/// error naming it).
pub async fn clear_fault(daq: &mut Daq) -> Result<ClearReport, DaqError> {
    let before = daq.clear_fault().await?;
    let after = daq.read_sample().await?.status & FAULT_FLAGS;
    if after != 0 {
        return Err(DaqError::Faulted {
            port: daq.port_name().to_string(),
            status: after,
        });
    }
    Ok(ClearReport {
        cleared: fault_names(before & FAULT_FLAGS),
        bits: before & FAULT_FLAGS,
    })
}
