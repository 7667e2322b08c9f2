//! The power stage's safe states, below the device logic: the MOSFET gate
//! (PA8, TIM1_CH1) low before the clocks are set up, first thing in a
//! panic (`main.rs`'s own handler), in a hard fault and in every
//! exception or interrupt without a handler (`DefaultHandler`), the PWM
//! outputs off while a debugger halts the core, and the IWDG stretched
//! around a flash erase (with the wire already at 0 V).
//!
//! The hardware guarantee is the gate's pull-down resistor: from reset
//! until the timer drives the pin, and whenever the pin floats, the MOSFET
//! is off. These functions add software on top of it, at the register
//! level, because they run where the HAL cannot be used (before `init`, in
//! an exception handler, inside the flash driver).

use embassy_stm32::pac;
use embassy_stm32::pac::gpio::vals::Moder;
use embassy_stm32::pac::iwdg::vals::{Key, Pr};

/// The gate's pin on GPIOA.
const GATE_PIN: usize = 8;

/// Drives the gate low as a plain output: GPIOA's clock on, PA8 output,
/// low. Safe at any time (an output at 0 can only switch the MOSFET off).
pub fn gate_low() {
    pac::RCC.ahb1enr().modify(|w| w.set_gpioaen(true));
    pac::GPIOA.bsrr().write(|w| w.set_br(GATE_PIN, true));
    pac::GPIOA
        .moder()
        .modify(|w| w.set_moder(GATE_PIN, Moder::OUTPUT));
    // TIM1's main output enable off too, should anything hand the pin back
    // to the timer.
    pac::TIM1.bdtr().modify(|w| w.set_moe(false));
}

/// While a debugger halts the core: TIM1 stops and its outputs are
/// disabled (as with MOE clear; with [`drive_idle_when_off`], driven to
/// their idle level, low), and the IWDG stops, so a breakpoint neither
/// leaves the wire heating nor resets the chip.
pub fn freeze_in_debug() {
    pac::DBGMCU.apb2fzr().modify(|w| w.set_tim1(true));
    pac::DBGMCU.apb1fzr().modify(|w| w.set_iwdg(true));
}

/// TIM1's outputs, when MOE is clear (a debug halt with `DBG_TIM1_STOP`,
/// a break), driven to their idle level instead of released: OSSI = 1 and
/// OIS1 = 0 (low, its reset value, written anyway). Without it the pin
/// floats and only R_PD holds the gate; with it the timer pulls the gate
/// low as well (RM0390, 12.4.18, Table 73). Call after `SimplePwm::new`
/// (embassy leaves OSSI and OIS alone) and before the channel is enabled.
pub fn drive_idle_when_off() {
    pac::TIM1.cr2().modify(|w| w.set_ois(0, false));
    pac::TIM1
        .bdtr()
        .modify(|w| w.set_ossi(pac::timer::vals::Ossi::IDLE_LEVEL));
}

/// The IWDG's timeout in normal running, ms: a main loop that stops
/// passing resets the chip (and the reset switches the gate off).
pub const WATCHDOG_MS: u32 = 250;
/// The IWDG during a flash sector erase, ms (nominal LSI, 32 kHz): an
/// erase of a 128 KiB sector takes up to 2 s (STM32F446 datasheet,
/// t_ERASE128KB at x32 parallelism) with the CPU stalled on the flash, so
/// no feeding; LSI may run up to 47 kHz, which leaves 5.6 s.
pub const ERASE_WATCHDOG_MS: u32 = 8192;

// /64 at 32 kHz: 2 ms a count, 4096 counts.
const _: () = assert!(ERASE_WATCHDOG_MS == 4096 * 64 / 32);
// /4 at 32 kHz: 8 counts a ms, and the 12-bit reload holds them.
const _: () = assert!(WATCHDOG_MS * 8 <= 4096);

/// Waits until the IWDG has taken the last prescaler and reload writes
/// (bounded: a stuck flag costs a wait, never a hang). PVU and RVU clear
/// within 5 LSI cycles, 0.3 ms at the slowest LSI (17 kHz); a pass of this
/// loop, an APB1 read at 45 MHz and a test, takes some 0.1 µs, so 50,000
/// passes wait at least 5 ms: 15× the longest update, and still far
/// inside the 250 ms the running IWDG allows (2,000,000 passes could have
/// spent most of it).
fn iwdg_settled() {
    for _ in 0..50_000 {
        let sr = pac::IWDG.sr().read();
        if !sr.pvu() && !sr.rvu() {
            return;
        }
    }
}

/// New prescaler and reload, in force before it returns: the IWDG takes
/// them over a few LSI cycles (PVU, RVU), and a reload before that would
/// count down the old timeout (250 ms, where an erase needs seconds).
fn iwdg_set(pr: Pr, reload: u16) {
    iwdg_settled();
    pac::IWDG.kr().write(|w| w.set_key(Key::ENABLE));
    pac::IWDG.pr().write(|w| w.set_pr(pr));
    pac::IWDG.rlr().write(|w| w.set_rl(reload));
    iwdg_settled();
    pac::IWDG.kr().write(|w| w.set_key(Key::RESET));
}

/// Stretches the IWDG to [`ERASE_WATCHDOG_MS`] and feeds it: /64 at
/// 32 kHz is 2 ms a count, 4096 counts.
pub fn watchdog_stretch() {
    iwdg_set(Pr::DIVIDE_BY64, 0xFFF);
}

/// Back to [`WATCHDOG_MS`] (/4 at 32 kHz: 8 counts a ms), fed.
pub fn watchdog_restore() {
    iwdg_set(Pr::DIVIDE_BY4, (WATCHDOG_MS * 8 - 1) as u16);
}
