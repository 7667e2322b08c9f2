//! The link: frames out ([`Daq::send`]), frames in matched by sequence
//! number with stream samples queued on the way, requests with timeouts
//! and retries ([`Daq::request`]), and typed calls of an [`Endpoint`]
//! ([`Daq::call`]).

use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};

use super::{Daq, DaqError};
use crate::protocol::{
    Endpoint, ErrorCode, Fed, Frame, MAX_WIRE_FRAME, Request, Response, decode, encode, endpoint,
};

/// Bytes that crossed the link since [`Daq::connect`], frame delimiters and
/// COBS overhead included: what a UART's baud rate has to carry.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Traffic {
    /// Bytes the host wrote.
    pub sent: u64,
    /// Bytes the host read.
    pub received: u64,
}

impl Traffic {
    /// The least time these bytes take on a UART at `baud` with 8N1
    /// framing (10 bits a byte) when each request waits for its reply, as
    /// the driver's do: both directions in turn.
    pub fn wire_s(&self, baud: u32) -> f64 {
        (self.sent + self.received) as f64 * 10.0 / f64::from(baud.max(1))
    }

    /// The bytes since `earlier`.
    pub fn since(&self, earlier: Traffic) -> Traffic {
        Traffic {
            sent: self.sent - earlier.sent,
            received: self.received - earlier.received,
        }
    }
}

impl Daq {
    pub(super) fn io(&self, source: std::io::Error) -> DaqError {
        DaqError::Io {
            port: self.port_name.clone(),
            source,
        }
    }

    pub(super) async fn send(&mut self, seq: u16, req: &Request<'_>) -> Result<(), DaqError> {
        let mut wire = [0u8; MAX_WIRE_FRAME];
        let n = encode(
            &Frame {
                seq,
                body: req.clone(),
            },
            &mut wire,
        )
        .map_err(|e| self.io(std::io::Error::other(e.to_string())))?;
        // A leading delimiter flushes whatever partial frame the device holds.
        let mut bytes = Vec::with_capacity(n + 1);
        bytes.push(0);
        bytes.extend_from_slice(&wire[..n]);
        self.port.write_all(&bytes).await.map_err(|e| self.io(e))?;
        self.traffic.sent += bytes.len() as u64;
        self.port.flush().await.map_err(|e| self.io(e))
    }

    /// Bytes written and read so far.
    pub fn traffic(&self) -> Traffic {
        self.traffic
    }

    /// Reads frames until one with sequence number `seq` arrives or `deadline`
    /// passes; stream samples met on the way are queued. The abort flag is
    /// looked at every 50 ms: when it is set, `Stop` is sent (0 V) and this
    /// returns [`DaqError::Aborted`].
    pub(super) async fn receive(
        &mut self,
        seq: u16,
        deadline: Instant,
    ) -> Result<Option<Response>, DaqError> {
        loop {
            if self.aborting() {
                self.halt().await;
                return Err(DaqError::Aborted {
                    port: self.port_name.clone(),
                });
            }
            let slice = (Instant::now() + Duration::from_millis(50)).min(deadline);
            if let Some(r) = self.receive_raw(seq, slice).await? {
                return Ok(Some(r));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    /// Sends `Stop` (0 V, a hold or run cancelled) and waits up to the
    /// timeout for its reply, ignoring the abort flag.
    pub(super) async fn halt(&mut self) {
        let seq = self.next_seq();
        if self.send(seq, &endpoint::Stop.request()).await.is_ok() {
            let _ = self.receive_raw(seq, Instant::now() + self.timeout).await;
        }
    }

    async fn receive_raw(
        &mut self,
        seq: u16,
        deadline: Instant,
    ) -> Result<Option<Response>, DaqError> {
        loop {
            // Decode what is buffered first.
            while let Some(b) = self.input.pop_front() {
                if let Fed::Frame(bytes) = self.acc.feed(b) {
                    if let Ok(frame) = decode::<Response>(bytes) {
                        match frame.body {
                            Response::Stream(s) => self.stream.push_back(Frame {
                                seq: frame.seq,
                                body: s,
                            }),
                            body if frame.seq == seq => return Ok(Some(body)),
                            body if Some(frame.seq) == self.late_seq => {
                                self.late = Some(body);
                            }
                            // Replies to heartbeats and to timed-out requests.
                            _ => {}
                        }
                    }
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let mut buf = [0u8; 1024];
            match tokio::time::timeout(deadline - now, self.port.read(&mut buf)).await {
                Ok(Ok(0)) => {
                    return Err(self.io(std::io::Error::new(
                        std::io::ErrorKind::UnexpectedEof,
                        "device closed the port",
                    )));
                }
                Ok(Ok(n)) => {
                    self.traffic.received += n as u64;
                    self.input.extend(&buf[..n]);
                }
                Ok(Err(e)) => return Err(self.io(e)),
                Err(_) => return Ok(None),
            }
        }
    }

    pub(super) fn next_seq(&mut self) -> u16 {
        // Sequence 0 is the device's for unsolicited frames.
        self.seq = self.seq.wrapping_add(1).max(1);
        self.seq
    }

    /// Calls `endpoint` and returns its reply, typed ([`Endpoint::Reply`]);
    /// an idempotent request is retried on timeout. A refusal is an error,
    /// and so is a reply of another kind (a device breaking the protocol).
    pub async fn call<E: Endpoint>(&mut self, endpoint: &E) -> Result<E::Reply, DaqError> {
        let reply = self.request(&endpoint.request()).await?;
        self.typed::<E>(reply)
    }

    /// `response` as `E`'s reply: a refusal is [`DaqError::Refused`], a
    /// reply of another kind [`DaqError::Unexpected`] (the one place the
    /// driver checks a reply's kind).
    pub(super) fn typed<E: Endpoint>(&self, response: Response) -> Result<E::Reply, DaqError> {
        if let Response::Error(code) = response {
            return Err(self.refused(E::NAME, code));
        }
        E::reply(response).map_err(|other| DaqError::Unexpected {
            port: self.port_name.clone(),
            request: E::NAME,
            reply: format!("{other:?}"),
        })
    }

    /// Sends `req` and returns its reply, untyped (prefer
    /// [`call`](Self::call)); an idempotent request is retried on timeout.
    /// A refusal is an error.
    pub async fn request(&mut self, req: &Request<'_>) -> Result<Response, DaqError> {
        let name = req.name();
        let attempts = if req.is_idempotent() {
            self.attempts
        } else {
            1
        };
        let begin = Instant::now();
        for _ in 0..attempts {
            let seq = self.next_seq();
            self.send(seq, req).await?;
            if let Some(reply) = self.receive(seq, Instant::now() + self.timeout).await? {
                if let Response::Error(code) = reply {
                    return Err(DaqError::Refused {
                        port: self.port_name.clone(),
                        request: name,
                        code,
                    });
                }
                return Ok(reply);
            }
        }
        Err(DaqError::Timeout {
            port: self.port_name.clone(),
            request: name,
            waited_ms: begin.elapsed().as_millis() as u64,
            attempts,
        })
    }

    pub(super) fn refused(&self, request: &'static str, code: ErrorCode) -> DaqError {
        DaqError::Refused {
            port: self.port_name.clone(),
            request,
            code,
        }
    }
}
