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
    /// The thermocouple reads well below the cold junction or below
    /// −20 °C: wired the wrong way round (see [`decode`]).
    Reversed,
}

/// D17 and D3: reserved, always 0 in a real frame (datasheet, Table 1).
const RESERVED: u32 = 1 << 17 | 1 << 3;

/// How far below the cold junction the thermocouple may read, hundredths
/// of a °C, before it counts as [`Fault::Reversed`]. The junction on the
/// wire is never colder than the room the converter sits in by more than
/// the breakout's own warming (a degree or two).
pub const BELOW_COLD_JUNCTION: i32 = 5 * COUNTS_PER_C;
/// The lowest thermocouple reading taken as real, hundredths of a °C: a
/// bench rig is never this cold.
pub const LOWEST: i32 = -20 * COUNTS_PER_C;

/// D31..D18, the thermocouple, in hundredths of a °C (0.25 °C × 25).
pub const fn thermocouple_field(frame: u32) -> i32 {
    // Arithmetic shift: the 14-bit two's complement field, sign-extended.
    ((frame as i32) >> 18) * 25
}

/// D15..D4, the cold junction (the converter's own temperature), in
/// hundredths of a °C (0.0625 °C × 6.25, rounded toward 0).
pub const fn cold_junction_field(frame: u32) -> i32 {
    // The 12-bit two's complement field to the top, then sign-extended.
    (((frame << 16) as i32) >> 20) * 625 / 100
}

/// The thermocouple temperature of `frame` in hundredths of a °C, or why
/// there is none.
///
/// A thermocouple wired the wrong way round reads the cold junction minus
/// the true rise, so it reads *cooler* as the wire heats and no
/// over-temperature cutoff would ever trip: a reading more than
/// [`BELOW_COLD_JUNCTION`] under the cold junction, or under [`LOWEST`],
/// is [`Fault::Reversed`].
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
    let t = thermocouple_field(frame);
    if t < cold_junction_field(frame) - BELOW_COLD_JUNCTION || t < LOWEST {
        return Err(Fault::Reversed);
    }
    Ok(t)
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
    // them (two's complement), with a cold junction of `cj` (Table 2's
    // 12-bit examples, sixteenths of a degree).
    const fn frame_cj(quarter_degrees: u32, cj: u32) -> u32 {
        (quarter_degrees & 0x3FFF) << 18 | (cj & 0xFFF) << 4
    }
    // +25 °C: 0001 1001 0000 (0x190).
    const fn frame(quarter_degrees: u32) -> u32 {
        frame_cj(quarter_degrees, 0x190)
    }
    // The fields (Table 2).
    assert!(thermocouple_field(frame(6400)) == 160_000); // +1600.00 °C: 01 1001 0000 0000
    assert!(thermocouple_field(frame(403)) == 10_075); // +100.75 °C: 00 0001 1001 0011
    assert!(thermocouple_field(frame(1)) == 25); // +0.25 °C
    assert!(thermocouple_field(frame(0)) == 0); // 0 °C
    assert!(thermocouple_field(frame(0x3FFF)) == -25); // -0.25 °C: 11 1111 1111 1111
    assert!(thermocouple_field(frame(0x3FFF - 999)) == -25_000); // -250.00 °C: 11 1100 0001 1000
    assert!(cold_junction_field(frame(0)) == 2500); // +25 °C
    assert!(cold_junction_field(frame_cj(0, 0x7F0)) == 12_700); // +127.0000 °C: 0111 1111 0000
    assert!(cold_junction_field(frame_cj(0, 0x649)) == 10_056); // +100.5625 °C: 0110 0100 1001
    assert!(cold_junction_field(frame_cj(0, 0x001)) == 6); // +0.0625 °C
    assert!(cold_junction_field(frame_cj(0, 0xFFF)) == -6); // -0.0625 °C: 1111 1111 1111
    assert!(cold_junction_field(frame_cj(0, 0xEC0)) == -2000); // -20.0000 °C: 1110 1100 0000
    assert!(cold_junction_field(frame_cj(0, 0xC90)) == -5500); // -55.0000 °C: 1100 1001 0000
    // Readings at or above the cold junction (+25 °C) less 5 °C.
    assert!(temp(frame(6400)) == 160_000);
    assert!(temp(frame(403)) == 10_075);
    assert!(temp(frame(80)) == 2000); // +20 °C: 5 °C under it, still a reading
    // A cold junction at 0 °C: +0.25 °C and -0.25 °C read (a frame of
    // all zeros is no converter).
    assert!(temp(frame_cj(1, 0)) == 25);
    assert!(temp(frame_cj(0x3FFF, 0)) == -25);
    // Reversed: more than 5 °C under the cold junction, or under -20 °C.
    assert!(matches!(fault(frame(79)), Some(Fault::Reversed))); // +19.75 °C
    assert!(matches!(fault(frame(0)), Some(Fault::Reversed))); // 0 °C at +25 °C
    assert!(matches!(fault(frame(0x3FFF - 999)), Some(Fault::Reversed))); // -250 °C
    assert!(matches!(
        fault(frame_cj(0x3FFF - 80, 0xC90)), // -20.25 °C at a -55 °C junction
        Some(Fault::Reversed)
    ));
    assert!(temp(frame_cj(0x3FFF - 79, 0xC90)) == -2000); // -20 °C there reads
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
