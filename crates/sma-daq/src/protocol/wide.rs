//! A device's `f32` widened as the decimal it was written as ([`wide`]).

/// A device's `f32` as the `f64` of its shortest decimal form: 2.8, not
/// 2.799999952316284 (`f64::from(2.8f32)`), which is what the device
/// meant. Every host-side widening of a device's value (messages, reports,
/// CSV) goes through it. `no_std`: formatted into a buffer on the stack.
pub fn wide(x: f32) -> f64 {
    struct Buf {
        bytes: [u8; 64],
        len: usize,
    }
    impl core::fmt::Write for Buf {
        fn write_str(&mut self, s: &str) -> core::fmt::Result {
            let end = self.len + s.len();
            let room = self.bytes.get_mut(self.len..end).ok_or(core::fmt::Error)?;
            room.copy_from_slice(s.as_bytes());
            self.len = end;
            Ok(())
        }
    }
    let mut buf = Buf {
        bytes: [0; 64],
        len: 0,
    };
    // f32's `Display` is its shortest round-trip decimal (at most 48
    // characters: no exponent, so subnormals are long).
    if core::fmt::write(&mut buf, format_args!("{x}")).is_err() {
        return f64::from(x);
    }
    core::str::from_utf8(&buf.bytes[..buf.len])
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(f64::from(x))
}
