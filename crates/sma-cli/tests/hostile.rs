//! `sma virtual-daq` as a real process against a hostile host over its
//! pseudo-terminal: every attack of the safety issue (limits above the
//! ceilings, calibrations that hide a hot wire, absurd stream rates,
//! trailing bytes, a watchdog that must latch and re-arm, a host that stops
//! reading). The firmware in QEMU faces the same attacks
//! (`tests/firmware.rs`).

mod common;

#[test]
fn the_virtual_device_keeps_its_safety_against_a_hostile_host() {
    // At 1000× the host's silences are long in device time: the wire heats
    // and cools for real between the attacks.
    let dev = common::virtual_daq::VirtualDaq::start("1000");
    common::hostile::attack(&dev.port);
}
