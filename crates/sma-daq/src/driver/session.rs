//! What a host does before it drives a wire ([`Daq::start_session`]):
//! refuse a latched fault unless asked to clear it, send the limits and
//! read back what the device took (a refusal named by its field and the
//! device's ceiling), set the calibration.

use super::{Daq, DaqError, FAULT_FLAGS};
use crate::protocol::{Calibration, ErrorCode, Limits, endpoint, wide};

/// What a host sets up on a device before it drives a wire
/// ([`Daq::start_session`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Session {
    /// The limits to send with `SetLimits`.
    pub limits: Limits,
    /// The sensor calibration to send with `SetCalibration`.
    pub calibration: Option<Calibration>,
    /// Clear a latched fault (`ClearFault`) instead of refusing to go on.
    pub clear_fault: bool,
}

/// What [`Daq::start_session`] found and did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Started {
    /// The limits the device enforces now (read back with `Hello`).
    pub limits: Limits,
    /// The fault flags that were latched and cleared because the caller asked.
    pub cleared: u16,
}

impl Daq {
    /// Clears a latched fault (`ClearFault`); returns the flags that were
    /// latched before.
    pub async fn clear_fault(&mut self) -> Result<u16, DaqError> {
        let before = self.read_sample().await?.status & FAULT_FLAGS;
        self.call(&endpoint::ClearFault).await?;
        Ok(before)
    }

    /// Sends `wanted` with `SetLimits` and reads back (`Hello`) the limits
    /// the device enforces now. A refusal names the field above the
    /// device's hard ceiling (`DeviceInfo.ceilings`) and that ceiling; the
    /// device's limits are then unchanged.
    pub async fn apply_limits(&mut self, wanted: Limits) -> Result<Limits, DaqError> {
        match self.call(&endpoint::SetLimits(wanted)).await {
            Ok(()) => {}
            Err(DaqError::Refused {
                code: ErrorCode::BadValue,
                ..
            }) => return Err(self.refused_limit(wanted)),
            Err(e) => return Err(e),
        }
        self.refresh_info().await?;
        Ok(self.info().limits)
    }

    async fn refresh_info(&mut self) -> Result<(), DaqError> {
        self.info = Some(self.call(&endpoint::Hello).await?);
        Ok(())
    }

    fn refused_limit(&self, wanted: Limits) -> DaqError {
        // The device reports its hard ceilings: the first value above one is
        // the one it refused.
        let c = self.info().ceilings;
        // Widened by their decimals: the message says 2.9, not 2.9000000953674316.
        let fields = [
            (
                "max_voltage_v",
                wide(wanted.max_voltage_v),
                wide(c.max_voltage_v),
            ),
            (
                "max_temperature_c",
                wide(wanted.max_temperature_c),
                wide(c.max_temperature_c),
            ),
            (
                "watchdog_ms",
                f64::from(wanted.watchdog_ms),
                f64::from(c.watchdog_ms),
            ),
        ];
        let (field, wanted, device) = fields
            .into_iter()
            .find(|&(_, w, ceiling)| w.is_nan() || w > ceiling || w < 0.0)
            .unwrap_or(("limits", f64::NAN, f64::NAN));
        DaqError::LimitRefused {
            port: self.port_name.clone(),
            field,
            wanted,
            device,
        }
    }

    /// Prepares the device for a session (see the module docs): refuses a
    /// latched fault unless `session.clear_fault`, sends the limits and reads
    /// back what the device took, sets the calibration.
    pub async fn start_session(&mut self, session: &Session) -> Result<Started, DaqError> {
        let latched = self.read_sample().await?.status & FAULT_FLAGS;
        let mut cleared = 0;
        if latched != 0 {
            if !session.clear_fault {
                return Err(DaqError::Faulted {
                    port: self.port_name.clone(),
                    status: latched,
                });
            }
            self.call(&endpoint::ClearFault).await?;
            cleared = latched;
        }
        let limits = self.apply_limits(session.limits).await?;
        if let Some(c) = session.calibration {
            self.call(&endpoint::SetCalibration(c)).await?;
        }
        Ok(Started { limits, cleared })
    }
}
