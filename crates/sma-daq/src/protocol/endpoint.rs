//! Typed endpoints: one type per request, naming its reply, in the spirit
//! of postcard-rpc's `endpoint!`. A host calls an endpoint and gets its
//! reply's payload, typed (`Daq::call(&endpoint::ReadSample)` is a
//! [`Sample`]); a reply of another kind is a protocol violation, caught
//! in one place ([`Endpoint::reply`]) rather than at every call.
//!
//! The wire is unchanged: an endpoint is sent as its [`Request`] variant
//! ([`Endpoint::request`]), and the reply read as a [`Response`]. A refusal
//! (`Response::Error`) is any endpoint's possible answer and is not its
//! `Reply`.
//!
//! | endpoint | `Reply` | from |
//! |---|---|---|
//! | [`Hello`] | [`DeviceInfo`] | `Response::Hello` |
//! | [`SetVoltage`], [`Hold`], [`Move`], [`ReadSample`] | [`Sample`] | `Response::Sample` |
//! | [`StartStream`], [`StopStream`], [`SetLimits`], [`SetCalibration`], [`ClearFault`], [`Heartbeat`], [`TableBegin`], [`TableChunk`], [`Stop`] | `()` | `Response::Ack` |
//! | [`TableCommit`], [`TableVerify`] | [`TableInfo`] | `Response::Table` |
//! | [`RunToGoal`], [`RunToGoalSensed`] | [`RunReport`] | `Response::Run` |

use super::{
    Calibration, DeviceInfo, Limits, Request, Response, RunReport, Sample, SensedBy, TableInfo,
};

/// A request type that names its reply type.
pub trait Endpoint {
    /// The payload of the reply.
    type Reply;
    /// The request's name, as in `docs/protocol.md` (for messages).
    const NAME: &'static str;
    /// The request as it goes on the wire.
    fn request(&self) -> Request<'_>;
    /// The payload of `response` if it is this endpoint's reply; otherwise
    /// the response itself, to report.
    fn reply(response: Response) -> Result<Self::Reply, Response>;
}

/// Defines an endpoint struct (or uses one defined above it) and its
/// [`Endpoint`] impl: `$name => Variant(payload) => Reply`.
macro_rules! endpoint {
    ($name:ident, $reply:ty, |$this:ident| $request:expr, $pattern:pat => $value:expr) => {
        impl Endpoint for $name {
            type Reply = $reply;
            const NAME: &'static str = stringify!($name);
            fn request(&self) -> Request<'_> {
                let $this = self;
                $request
            }
            fn reply(response: Response) -> Result<$reply, Response> {
                match response {
                    $pattern => Ok($value),
                    other => Err(other),
                }
            }
        }
    };
}

/// `Hello`: the handshake; the device's [`DeviceInfo`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Hello;
endpoint!(Hello, DeviceInfo, |_s| Request::Hello, Response::Hello(i) => i);

/// `SetVoltage`: a voltage until told otherwise; the sample after it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetVoltage {
    /// Volts.
    pub voltage_v: f32,
}
endpoint!(SetVoltage, Sample, |s| Request::SetVoltage { voltage_v: s.voltage_v },
    Response::Sample(x) => x);

/// `Hold`: a voltage for a duration of device time; the sample at its end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    /// Volts.
    pub voltage_v: f32,
    /// Device seconds.
    pub duration_s: f32,
}
endpoint!(Hold, Sample, |s| Request::Hold { voltage_v: s.voltage_v, duration_s: s.duration_s },
    Response::Sample(x) => x);

/// `Move`: a forcing, then a hold, switched on the device's clock; the
/// sample at its end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Move {
    /// Forcing voltage, V.
    pub drive_v: f32,
    /// Forcing time, device seconds.
    pub drive_s: f32,
    /// The voltage held after it, V.
    pub hold_v: f32,
    /// Device seconds it is held.
    pub hold_s: f32,
}
endpoint!(Move, Sample, |s| Request::Move {
        drive_v: s.drive_v,
        drive_s: s.drive_s,
        hold_v: s.hold_v,
        hold_s: s.hold_s,
    },
    Response::Sample(x) => x);

/// `ReadSample`: the sample now.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReadSample;
endpoint!(ReadSample, Sample, |_s| Request::ReadSample, Response::Sample(x) => x);

/// `StartStream`: samples every `1 / rate_hz` device seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartStream {
    /// Samples per device second.
    pub rate_hz: f32,
}
endpoint!(StartStream, (), |s| Request::StartStream { rate_hz: s.rate_hz }, Response::Ack => ());

/// `StopStream`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StopStream;
endpoint!(StopStream, (), |_s| Request::StopStream, Response::Ack => ());

/// `SetLimits`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetLimits(pub Limits);
endpoint!(SetLimits, (), |s| Request::SetLimits(s.0), Response::Ack => ());

/// `SetCalibration`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetCalibration(pub Calibration);
endpoint!(SetCalibration, (), |s| Request::SetCalibration(s.0), Response::Ack => ());

/// `ClearFault`: clears both latched faults.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClearFault;
endpoint!(ClearFault, (), |_s| Request::ClearFault, Response::Ack => ());

/// `Heartbeat`: feeds the watchdog.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Heartbeat;
endpoint!(Heartbeat, (), |_s| Request::Heartbeat, Response::Ack => ());

/// `TableBegin`: starts a transfer into the inactive slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableBegin {
    /// Table bytes to come.
    pub length: u32,
    /// CRC-32 of the table without its own last four bytes.
    pub crc32: u32,
}
endpoint!(TableBegin, (), |s| Request::TableBegin { length: s.length, crc32: s.crc32 },
    Response::Ack => ());

/// `TableChunk`: the next bytes of a transfer (1 to
/// [`MAX_CHUNK`](super::MAX_CHUNK)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableChunk<'a> {
    /// Offset of `data` in the table.
    pub offset: u32,
    /// The bytes.
    pub data: &'a [u8],
}

impl Endpoint for TableChunk<'_> {
    type Reply = ();
    const NAME: &'static str = "TableChunk";
    fn request(&self) -> Request<'_> {
        Request::TableChunk {
            offset: self.offset,
            data: self.data,
        }
    }
    fn reply(response: Response) -> Result<(), Response> {
        match response {
            Response::Ack => Ok(()),
            other => Err(other),
        }
    }
}

/// `TableCommit`: verifies the transfer and makes it active; the new table.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TableCommit;
endpoint!(TableCommit, TableInfo, |_s| Request::TableCommit, Response::Table(t) => t);

/// `TableVerify`: the active table.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TableVerify;
endpoint!(TableVerify, TableInfo, |_s| Request::TableVerify, Response::Table(t) => t);

/// `RunToGoal`: a standalone run by the active table; its report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunToGoal {
    /// Goal strain, fraction.
    pub goal_strain: f32,
    /// Tolerance, fraction.
    pub tolerance: f32,
    /// Most actions before giving up.
    pub max_actions: u16,
}
endpoint!(RunToGoal, RunReport, |s| Request::RunToGoal {
        goal_strain: s.goal_strain,
        tolerance: s.tolerance,
        max_actions: s.max_actions,
    },
    Response::Run(r) => r);

/// `RunToGoalSensed`: a standalone run on the wire's own resistance; its
/// report (the sample's strain is the estimate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunToGoalSensed {
    /// Goal strain, fraction.
    pub goal_strain: f32,
    /// Tolerance, fraction.
    pub tolerance: f32,
    /// Most actions before giving up.
    pub max_actions: u16,
    /// What the estimate reads.
    pub sensor: SensedBy,
}
endpoint!(RunToGoalSensed, RunReport, |s| Request::RunToGoalSensed {
        goal_strain: s.goal_strain,
        tolerance: s.tolerance,
        max_actions: s.max_actions,
        sensor: s.sensor,
    },
    Response::Run(r) => r);

/// `Stop`: a hold or a run cancelled, 0 V.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stop;
endpoint!(Stop, (), |_s| Request::Stop, Response::Ack => ());
