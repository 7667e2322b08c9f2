//! Framing and bad frames (protocol.md, "Framing"), and the handshake.

use std::time::Duration;

use super::defs::*;
use super::{Check, Outcome, RawLink, Reply, Suite, raw_of, wire_frame, wire_of};
use crate::protocol::{DeviceInfo, ErrorCode, Frame, PROTOCOL_VERSION, Request, Response};

/// How many times `Hello` is sent before the device is taken not to
/// answer it (a device just started, or QEMU's serial port, may drop the
/// first bytes: protocol.md, "What the host does").
const HELLO_TRIES: usize = 5;

/// `hello`: the device's `DeviceInfo`, if it answered.
pub(super) async fn handshake(
    link: &mut RawLink,
) -> std::io::Result<(Option<DeviceInfo>, Vec<Check>)> {
    let mut tries = Vec::new();
    let mut info = None;
    // What a last host left unread is not this one's.
    link.drain(Duration::from_millis(50)).await?;
    for i in 0..HELLO_TRIES {
        let seq = 1 + i as u16;
        link.send(seq, &Request::Hello).await?;
        let (reply, _) = link.reply_to(seq).await?;
        let got = match reply.under(seq) {
            Some(Response::Hello(i)) => Some(*i),
            _ => None,
        };
        tries.push(format!("sent Hello as seq {seq} → got {reply}"));
        if got.is_some() {
            info = got;
            break;
        }
    }
    // A late reply to an earlier try must not pass for a later one's.
    link.drain(Duration::from_millis(50)).await?;
    let check = Check {
        name: HELLO.name,
        promise: HELLO.promise,
        section: HELLO.section,
        result: if info.is_some() {
            Outcome::Pass
        } else {
            Outcome::Fail
        },
        evidence: tries.join("; "),
    };
    Ok((info, vec![check]))
}

/// The framing checks after the handshake.
pub(super) async fn run(s: &mut Suite<'_>) -> std::io::Result<()> {
    let i = s.info;
    s.record(
        &PROTOCOL,
        i.protocol_version == PROTOCOL_VERSION && i.limits.fits_under(&i.ceilings),
        format!(
            "protocol_version {} (this host speaks {PROTOCOL_VERSION}); limits {:?} under ceilings {:?}",
            i.protocol_version, i.limits, i.ceilings
        ),
    );
    bad_frames(s).await?;
    empty_and_garbage(s).await?;
    split(s).await
}

/// Each bad frame, and whether it is answered with `Error(BadFrame)`, sequence 0.
async fn bad_frames(s: &mut Suite<'_>) -> std::io::Result<()> {
    let seq = s.next_seq();
    let hello = raw_of(seq, &Request::Hello);
    let mut bad_crc = wire_of(&hello);
    let last = bad_crc.len() - 2;
    bad_crc[last] ^= 0x01;
    let mut trailing = hello.clone();
    trailing.push(0x07);
    let unknown = vec![seq as u8 & 0x7f, 99]; // variant index 99
    let oversized: Vec<u8> = std::iter::once(0)
        .chain(std::iter::repeat_n(0x55, 300))
        .chain(std::iter::once(0))
        .collect();
    let cases: [(&Def, &str, Vec<u8>); 6] = [
        (&BAD_CRC, "Hello with its CRC's last byte flipped", bad_crc),
        (
            &BAD_COBS,
            "COBS code 05 followed by only 2 bytes",
            vec![0, 0x05, 0x01, 0x02, 0x00],
        ),
        (
            &SHORT_FRAME,
            "a 2-byte frame (shorter than a CRC)",
            vec![0, 0x03, 0x01, 0x02, 0x00],
        ),
        (
            &TRAILING_BYTES,
            "Hello with a byte 07 after it (CRC over both)",
            wire_of(&trailing),
        ),
        (
            &UNKNOWN_REQUEST,
            "request variant 99 (CRC correct)",
            wire_of(&unknown),
        ),
        (&OVERSIZED, "300 bytes before a delimiter", oversized),
    ];
    for (def, what, bytes) in cases {
        s.link.write(&bytes).await?;
        let reply = s.link.reply().await?;
        // Nothing else may follow (a Hello answered after all, say).
        let after = s.link.drain(Duration::from_millis(30)).await?;
        s.record(
            def,
            reply.is_error(0, ErrorCode::BadFrame) && after == 0,
            format!(
                "sent {what} → got {reply}{}",
                if after > 0 {
                    format!(", then {after} more frame(s)")
                } else {
                    String::new()
                }
            ),
        );
    }
    Ok(())
}

/// Empty frames are ignored; garbage before a frame costs only itself.
async fn empty_and_garbage(s: &mut Suite<'_>) -> std::io::Result<()> {
    let seq = s.next_seq();
    let mut bytes = vec![0, 0, 0];
    bytes.extend(wire_frame(seq, &Request::Heartbeat));
    s.link.write(&bytes).await?;
    let reply = s.link.reply().await?;
    s.record(
        &EMPTY_FRAMES,
        reply.is_ack(seq),
        format!("sent 00 00 00, then Heartbeat as seq {seq} → got {reply}"),
    );
    let seq = s.next_seq();
    let mut bytes = vec![0x11, 0x22, 0x33, 0x44, 0x55, 0xff, 0x01];
    bytes.extend(wire_frame(seq, &Request::Heartbeat));
    s.link.write(&bytes).await?;
    let mut got = Vec::new();
    let mut passed = false;
    for _ in 0..2 {
        let reply = s.link.reply().await?;
        got.push(reply.to_string());
        if reply.is_ack(seq) {
            passed = true;
            break;
        }
        if !reply.is_error(0, ErrorCode::BadFrame) {
            break;
        }
    }
    s.record(
        &GARBAGE,
        passed,
        format!(
            "sent 7 bytes of garbage, then Heartbeat as seq {seq} (a delimiter first) → got {}",
            got.join(", then ")
        ),
    );
    Ok(())
}

/// A frame in three writes, 30 ms apart.
async fn split(s: &mut Suite<'_>) -> std::io::Result<()> {
    let seq = s.next_seq();
    let bytes = wire_frame(seq, &Request::ReadSample);
    let third = bytes.len() / 3;
    for part in [
        &bytes[..third],
        &bytes[third..2 * third],
        &bytes[2 * third..],
    ] {
        s.link.write(part).await?;
        tokio::time::sleep(Duration::from_millis(30)).await;
    }
    let reply = s.link.reply().await?;
    s.record(
        &SPLIT_FRAME,
        matches!(reply, Reply::Frame(Frame { seq: q, body: Response::Sample(_) }) if q == seq),
        format!(
            "sent ReadSample as seq {seq} in 3 writes 30 ms apart ({} bytes) → got {reply}",
            bytes.len()
        ),
    );
    Ok(())
}
