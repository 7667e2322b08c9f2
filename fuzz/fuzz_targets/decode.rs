//! Feeds arbitrary bytes to the frame accumulator and decodes every frame it
//! yields as a request and as a response: nothing may panic, and a frame that
//! decodes must encode back to the very same bytes (compared as bytes, so a
//! NaN in a float field cannot hide a difference: NaN != NaN as a value).
#![no_main]

use libfuzzer_sys::fuzz_target;
use sma_daq::protocol::{Accumulator, Fed, MAX_WIRE_FRAME, Request, Response, decode, encode};

fuzz_target!(|data: &[u8]| {
    let mut acc = Accumulator::new();
    for &b in data {
        if let Fed::Frame(bytes) = acc.feed(b) {
            let n = bytes.len();
            let mut original = [0u8; MAX_WIRE_FRAME];
            original[..n].copy_from_slice(bytes);
            let mut as_request = original;
            if let Ok(frame) = decode::<Response>(bytes) {
                let mut wire = [0u8; MAX_WIRE_FRAME];
                let m = encode(&frame, &mut wire).expect("a decoded frame re-encodes");
                assert_eq!(&wire[..m - 1], &original[..n], "re-encoded bytes differ");
            }
            if let Ok(frame) = decode::<Request<'_>>(&mut as_request[..n]) {
                let mut wire = [0u8; MAX_WIRE_FRAME];
                let m = encode(&frame, &mut wire).expect("a decoded frame re-encodes");
                assert_eq!(&wire[..m - 1], &original[..n], "re-encoded bytes differ");
            }
        }
    }
});
