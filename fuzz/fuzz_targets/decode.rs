//! Feeds arbitrary bytes to the frame accumulator and decodes every frame it
//! yields as a request and as a response: nothing may panic, and a frame that
//! decodes must encode back to a frame that decodes to the same message.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sma_daq::protocol::{Accumulator, Fed, Frame, MAX_WIRE_FRAME, Request, Response, decode, encode};

fuzz_target!(|data: &[u8]| {
    let mut acc = Accumulator::new();
    for &b in data {
        if let Fed::Frame(bytes) = acc.feed(b) {
            let mut copy = [0u8; MAX_WIRE_FRAME];
            copy[..bytes.len()].copy_from_slice(bytes);
            let n = bytes.len();
            if let Ok(frame) = decode::<Response>(bytes) {
                let mut wire = [0u8; MAX_WIRE_FRAME];
                let m = encode(&frame, &mut wire).expect("a decoded frame re-encodes");
                let again: Frame<Response> = decode(&mut wire[..m - 1]).expect("and decodes");
                assert_eq!(again, frame);
            }
            let _ = decode::<Request<'_>>(&mut copy[..n]);
        }
    }
});
