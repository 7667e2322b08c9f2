//! Feeds arbitrary bytes to the device (the firmware's configuration: policy
//! tables in two slots) as a host would, with the device and wall clocks
//! advancing between frames by amounts the input chooses: nothing may
//! panic, the voltage never exceeds the board's ceiling, a poll sends a
//! bounded number of frames, and the limits in force never rise above the
//! ceilings.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sma_daq::device::{Board, Ceilings, Device, MAX_EVENTS_PER_POLL};
use sma_daq::protocol::{Calibration, Limits};
use sma_daq::store::{PolicyStore, RamFlash};

const SLOT: u32 = 16 * 1024;
const CEILINGS: Limits = Limits {
    max_voltage_v: 2.8,
    max_temperature_c: 150.0,
    watchdog_ms: 5000,
};

struct Fake {
    t_us: u64,
    wall_us: u64,
    counts: i32,
    max_applied_v: f32,
}

impl Board for Fake {
    fn ceilings(&self) -> Ceilings {
        Ceilings::for_sensor(CEILINGS, &Calibration::default(), 20_000.0)
    }
    fn thermocouple_raw(&mut self) -> i32 {
        self.counts
    }
    fn position_raw(&mut self) -> i32 {
        self.counts / 3
    }
    fn set_voltage(&mut self, voltage_v: f32) {
        self.max_applied_v = self.max_applied_v.max(voltage_v);
        // A wire that heats as it is driven.
        self.counts = 2100 + (voltage_v * 5000.0) as i32;
    }
    fn now_us(&mut self) -> u64 {
        self.t_us
    }
    fn wall_us(&mut self) -> u64 {
        self.wall_us
    }
}

fuzz_target!(|data: &[u8]| {
    let store =
        PolicyStore::open(RamFlash::erased(vec![0; 2 * SLOT as usize]), SLOT).expect("geometry");
    let board = Fake {
        t_us: 0,
        wall_us: 0,
        counts: 2100,
        max_applied_v: 0.0,
    };
    let mut d = Device::with_tables(board, store, "fuzz", [0, 1, 0], 0, 1.0);
    let mut clock = data.iter().rev().copied();
    for &b in data {
        d.feed(b, &mut |_| {});
        if b == 0 {
            // Between frames, time passes: from nothing to a day of device time.
            let step = u64::from(clock.next().unwrap_or(0));
            d.board.t_us = d.board.t_us.saturating_add(step * step * step * 5_000);
            d.board.wall_us += step * 20_000;
            let mut frames = 0;
            d.poll(&mut |_| frames += 1);
            assert!(
                frames <= MAX_EVENTS_PER_POLL + 3,
                "{frames} frames in one poll"
            );
        }
        assert!(d.board.max_applied_v <= CEILINGS.max_voltage_v);
        assert!(d.limits().fits_under(&CEILINGS));
    }
});
