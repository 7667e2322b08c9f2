//! The MAX31855 thermocouple-to-digital converter: its 32-bit frame
//! decoded into the counts the protocol expects.
//!
//! The frame (MSB first): D31..D18 the thermocouple temperature, 14-bit
//! two's complement, 0.25 °C per LSB; D16 a fault; D15..D4 the cold
//! junction, 12-bit, 0.0625 °C per LSB; D2 short to VCC, D1 short to GND,
//! D0 open circuit. D17 and D3 are reserved and always read 0: a frame with
//! either set is not from a working converter (a MISO that floats, a
//! corrupted transfer) and counts as a fault.
//!
//! The protocol's counts are whatever the board reports, turned into °C by
//! the host's `[sensors]` calibration (`thermocouple_c_per_count`,
//! `thermocouple_offset_c`, default 0.01 °C per count and 0 °C): this board
//! reports hundredths of a degree (the 0.25 °C LSB × 25), so the default
//! calibration reads true and the device's own ceiling
//! ([`sma_daq::device::Ceilings::max_thermocouple_raw`]) needs none.

/// Counts per °C of [`decode`]: hundredths of a degree.
pub const COUNTS_PER_C: i32 = 100;

/// Why a frame is no temperature.
#[derive(Debug, Clone, Copy, PartialEq, Eq, defmt::Format)]
pub enum Fault {
    /// The thermocouple is open (D0).
    Open,
    /// The thermocouple is shorted to GND (D1).
    ShortToGnd,
    /// The thermocouple is shorted to VCC (D2).
    ShortToVcc,
    /// No converter answered: all ones (MISO pulled up, nothing there) or
    /// all zeros (MISO stuck low), or the fault bit without a cause, or a
    /// reserved bit (D17, D3) set.
    NoDevice,
}

/// D17 and D3: reserved, always 0 in a real frame (datasheet, Table 1).
const RESERVED: u32 = 1 << 17 | 1 << 3;

/// The thermocouple temperature of `frame` in hundredths of a °C, or why
/// there is none.
pub const fn decode(frame: u32) -> Result<i32, Fault> {
    if frame == 0 || frame == u32::MAX || frame & RESERVED != 0 {
        return Err(Fault::NoDevice);
    }
    if frame & (1 << 16) != 0 {
        return Err(if frame & 1 != 0 {
            Fault::Open
        } else if frame & 2 != 0 {
            Fault::ShortToGnd
        } else if frame & 4 != 0 {
            Fault::ShortToVcc
        } else {
            Fault::NoDevice
        });
    }
    // Arithmetic shift: the 14-bit two's complement field, sign-extended.
    let quarter_degrees = (frame as i32) >> 18;
    Ok(quarter_degrees * 25)
}

/// The datasheet's examples (MAX31855 Table 2), checked when this builds:
/// the firmware has no host tests, its target has no test harness.
const _: () = {
    const fn temp(frame: u32) -> i32 {
        match decode(frame) {
            Ok(t) => t,
            Err(_) => i32::MIN,
        }
    }
    const fn fault(frame: u32) -> Option<Fault> {
        match decode(frame) {
            Ok(_) => None,
            Err(f) => Some(f),
        }
    }
    // Table 2's temperatures in quarter degrees, as the 14-bit field holds
    // them (two's complement), with a cold junction of +25 °C (0x190 << 4).
    const fn frame(quarter_degrees: u32) -> u32 {
        (quarter_degrees & 0x3FFF) << 18 | 0x190 << 4
    }
    assert!(temp(frame(6400)) == 160_000); // +1600.00 °C: 01 1001 0000 0000
    assert!(temp(frame(403)) == 10_075); // +100.75 °C: 00 0001 1001 0011
    assert!(temp(frame(1)) == 25); // +0.25 °C
    assert!(temp(frame(0)) == 0); // 0 °C
    assert!(temp(frame(0x3FFF)) == -25); // -0.25 °C: 11 1111 1111 1111
    assert!(temp(frame(0x3FFF - 999)) == -25_000); // -250.00 °C: 11 1100 0001 1000
    assert!(matches!(fault(1 << 16 | 1), Some(Fault::Open)));
    assert!(matches!(
        fault(1 << 16 | 2 | 0x190 << 4),
        Some(Fault::ShortToGnd)
    ));
    assert!(matches!(fault(1 << 16 | 4), Some(Fault::ShortToVcc)));
    assert!(matches!(fault(0), Some(Fault::NoDevice)));
    assert!(matches!(fault(u32::MAX), Some(Fault::NoDevice)));
    // A reserved bit set: not a converter's frame, whatever the rest says.
    assert!(matches!(fault(frame(403) | 1 << 17), Some(Fault::NoDevice)));
    assert!(matches!(fault(frame(403) | 1 << 3), Some(Fault::NoDevice)));
};
