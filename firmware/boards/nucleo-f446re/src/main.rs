//! The sma firmware on a NUCLEO-F446RE: the DAQ protocol on USART2 (the
//! ST-LINK's virtual COM port, 115,200 baud), the rig of `README.md` behind
//! the board seam ([`board::NucleoBoard`]), policy tables in flash sectors
//! 6 and 7 ([`flash::TableFlash`]), and the board-independent serve loop
//! ([`sma_firmware_core::Server`]). defmt logs over RTT.

#![no_std]
#![no_main]

mod board;
mod flash;
mod max31855;
mod power;
mod sensors;

use core::panic::PanicInfo;
use core::sync::atomic::{AtomicBool, Ordering};
use core::task::Poll;

use cortex_m_rt::exception;
use defmt_rtt as _;
use embassy_executor::Spawner;
use embassy_futures::{poll_once, yield_now};
use embassy_stm32::adc::{Adc, AdcChannel};
use embassy_stm32::bind_interrupts;
use embassy_stm32::flash::Flash;
use embassy_stm32::gpio::{Level, Output, OutputType, Pull, Speed};
use embassy_stm32::peripherals;
use embassy_stm32::spi::{self, Spi};
use embassy_stm32::time::Hertz;
use embassy_stm32::timer::low_level::CountingMode;
use embassy_stm32::timer::simple_pwm::{PwmPin, SimplePwm};
use embassy_stm32::usart::{self, BufferedUart, BufferedUartRx, BufferedUartTx};
use embassy_stm32::wdg::IndependentWatchdog;
use embassy_time::{Instant, Timer};
use embedded_io_async::Write as _;
use sma_daq::device::Device;
use sma_daq::protocol::{Limits, status};
use sma_daq::store::PolicyStore;
use sma_firmware_core::{Serial, Server, memory};

use crate::board::{Analog, NucleoBoard, Thermocouple};
use crate::flash::{SLOT_SIZE, TableFlash};

/// Name in the protocol's `Hello`.
const NAME: &str = "sma-nucleo-f446";

bind_interrupts!(struct Irqs {
    USART2 => usart::BufferedInterruptHandler<peripherals::USART2>;
});

/// USART2 through embassy's interrupt-driven ring buffers, without waiting.
struct Link {
    tx: BufferedUartTx<'static>,
    rx: BufferedUartRx<'static>,
}

impl Serial for Link {
    fn try_read(&mut self) -> Option<u8> {
        // Only ever `WouldBlock`: the ring buffer is empty.
        embedded_hal_nb::serial::Read::read(&mut self.rx).ok()
    }

    fn try_write(&mut self, byte: u8) -> bool {
        // The async write queues all of its bytes or is pending (the ring
        // buffer is full); polled once, it never waits.
        matches!(poll_once(self.tx.write(&[byte])), Poll::Ready(Ok(1)))
    }
}

fn clocks() -> embassy_stm32::Config {
    use embassy_stm32::rcc::*;
    let mut config = embassy_stm32::Config::default();
    // 180 MHz: an 8 MHz source / 4 × 180 / 2. AHB 180, APB1 45 (timers
    // 90), APB2 90 (timers 180). embassy turns on the over-drive 180 MHz
    // needs and sets the flash wait states.
    #[cfg(not(feature = "hsi"))]
    {
        // The ST-LINK's 8 MHz MCO on PH0 (the board's default solder bridges).
        config.rcc.hse = Some(Hse {
            freq: Hertz(8_000_000),
            mode: HseMode::Bypass,
        });
        config.rcc.pll_src = PllSource::HSE;
        config.rcc.pll = Some(Pll {
            prediv: PllPreDiv::DIV4,
            mul: PllMul::MUL180,
            divp: Some(PllPDiv::DIV2),
            divq: None,
            divr: None,
        });
    }
    #[cfg(feature = "hsi")]
    {
        config.rcc.hsi = true;
        config.rcc.pll_src = PllSource::HSI;
        config.rcc.pll = Some(Pll {
            prediv: PllPreDiv::DIV8,
            mul: PllMul::MUL180,
            divp: Some(PllPDiv::DIV2),
            divq: None,
            divr: None,
        });
    }
    config.rcc.sys = Sysclk::PLL1_P;
    config.rcc.ahb_pre = AHBPrescaler::DIV1;
    config.rcc.apb1_pre = APBPrescaler::DIV4;
    config.rcc.apb2_pre = APBPrescaler::DIV2;
    config
}

/// A panic: the gate low at the register level *first* (before anything
/// that could itself fail or take time, such as formatting the message),
/// then the message over RTT (once: a panic while printing does not print
/// again), then a hard fault (`udf`), where a debugger sees the panic as
/// probe-rs expects, and the IWDG resets the chip.
///
/// This replaces panic-probe's handler, which faults with the PWM still
/// running: the timer would keep switching the MOSFET for the 250 ms until
/// the IWDG resets.
#[panic_handler]
fn panic(info: &PanicInfo) -> ! {
    power::gate_low();
    cortex_m::interrupt::disable();
    static PANICKED: AtomicBool = AtomicBool::new(false);
    if !PANICKED.swap(true, Ordering::Relaxed) {
        defmt::error!("panic: {}", defmt::Display2Format(info));
    }
    // UsageFault is off (its reset state; nothing here enables it), so
    // this escalates to HardFault; were it on, the DefaultHandler below
    // takes it, which also drives the gate low.
    cortex_m::asm::udf();
}

// A hard fault, which is also where a panic ends (`udf`) and where a
// stack overflow ends (memory.x: the stack runs off the bottom of SRAM and
// the store bus-faults, escalated to HardFault): the gate low at the
// register level, then wait for the IWDG to reset the chip.
//
// In assembly rather than `#[exception]`, because of the overflow: the
// core could not stack the exception frame, MSP is below the stack's
// bottom, and cortex-m-rt's handler pushes on entry, which would fault
// again in HardFault and lock the core up with the PWM still running
// (until the IWDG). So if MSP is within 256 bytes of the bottom (or past
// it), it is set back to the stack's top first: the frames there are
// never returned to. Otherwise MSP stays, and a debugger can still unwind
// the fault. cortex-m-rt's `link.x` takes this `HardFault` over its
// default (`PROVIDE(HardFault = HardFault_)`) and places `.HardFault.*`
// in `.text`.
core::arch::global_asm!(
    ".section .HardFault.user, \"ax\"",
    ".global HardFault",
    ".type HardFault,%function",
    ".thumb_func",
    "HardFault:",
    "mrs r0, msp",
    "ldr r1, =_stack_end + 256",
    "cmp r0, r1",
    "bhs 0f",
    "ldr r0, =_stack_start",
    "msr msp, r0",
    "0:",
    "b {handler}",
    ".ltorg",
    handler = sym hard_fault,
);

/// The body of the HardFault handler above, on a usable stack.
extern "C" fn hard_fault() -> ! {
    power::gate_low();
    loop {
        cortex_m::asm::nop();
    }
}

/// Every exception and interrupt without a handler of its own (an
/// interrupt enabled by mistake, MemManage, BusFault, UsageFault): the
/// gate low, then wait for the IWDG. cortex-m-rt's default would spin
/// with the PWM running.
#[exception]
unsafe fn DefaultHandler(_irqn: i16) -> ! {
    power::gate_low();
    loop {
        cortex_m::asm::nop();
    }
}

/// The status flags that latch (and that the log reports on change).
const LATCHED: u16 = status::WATCHDOG | status::OVER_TEMPERATURE;

/// What the log says about the device, on change only.
struct Monitor {
    flags: u16,
    limits: Limits,
    generation: Option<u32>,
    last_rx: Option<Instant>,
    dropped: (u32, u32),
    stack: usize,
    next_stack_check: Instant,
}

/// Silence from the host after which the next byte counts as a new
/// connection in the log.
const QUIET_MS: u64 = 2000;

impl Monitor {
    fn new(device: &FirmwareDevice) -> Self {
        Self {
            // Only the latched flags, as `observe` compares: the others
            // (streaming, holding) would log a spurious "faults cleared".
            flags: device.flags() & LATCHED,
            limits: device.limits(),
            generation: device.tables.info().map(|i| i.generation),
            last_rx: None,
            dropped: (0, 0),
            stack: 0,
            next_stack_check: Instant::now(),
        }
    }

    fn observe(&mut self, device: &FirmwareDevice, received: usize, server: &Server) {
        let now = Instant::now();
        if received > 0 {
            let quiet = self
                .last_rx
                .is_none_or(|t| now.duration_since(t).as_millis() >= QUIET_MS);
            if quiet {
                defmt::info!("link: host talking");
            }
            self.last_rx = Some(now);
        }
        let flags = device.flags() & LATCHED;
        if flags != self.flags {
            if flags & status::WATCHDOG != 0 && self.flags & status::WATCHDOG == 0 {
                defmt::warn!("fault: host watchdog tripped, wire off");
            }
            if flags & status::OVER_TEMPERATURE != 0 && self.flags & status::OVER_TEMPERATURE == 0 {
                defmt::warn!("fault: over temperature, wire off");
            }
            if flags == 0 {
                defmt::info!("faults cleared");
            }
            self.flags = flags;
        }
        let limits = device.limits();
        if limits != self.limits {
            defmt::info!(
                "limits: {=f32} V, {=f32} C, watchdog {=u32} ms",
                limits.max_voltage_v,
                limits.max_temperature_c,
                limits.watchdog_ms
            );
            self.limits = limits;
        }
        let info = device.tables.info();
        let generation = info.map(|i| i.generation);
        if generation != self.generation {
            if let Some(i) = info {
                defmt::info!(
                    "table committed: slot {=u8}, generation {=u32}, {=u32} bytes, CRC-32 {=u32:#010x}",
                    i.slot,
                    i.generation,
                    i.length,
                    i.crc32
                );
            }
            self.generation = generation;
        }
        if now >= self.next_stack_check {
            // The painted stack's high-water mark, logged when it grows
            // (a scan of the unused stack: under 1 ms, every 10 s).
            self.next_stack_check = now + embassy_time::Duration::from_secs(10);
            let stack = memory::stack_high_water();
            if stack >= self.stack + 256 {
                defmt::info!("stack high-water {=usize} bytes", stack);
                self.stack = stack;
            }
        }
        let out = server.outbox();
        let dropped = (out.dropped_samples(), out.dropped_replies());
        if dropped != self.dropped {
            defmt::warn!(
                "host not reading: {=u32} samples, {=u32} replies dropped so far",
                dropped.0,
                dropped.1
            );
            self.dropped = dropped;
        }
    }
}

type FirmwareDevice = Device<NucleoBoard, PolicyStore<TableFlash>>;

#[embassy_executor::main]
async fn main(_spawner: Spawner) {
    // Before anything else: the gate low (the pull-down holds it there
    // from reset until now).
    power::gate_low();
    let p = embassy_stm32::init(clocks());
    power::freeze_in_debug();
    defmt::info!(
        "sma firmware {} on NUCLEO-F446RE",
        sma_firmware_core::VERSION
    );

    // The power stage: TIM1_CH1 on PA8 at `board::PWM_HZ` (5 kHz), 0 %
    // (driven low).
    let mut pwm = SimplePwm::new(
        p.TIM1,
        Some(PwmPin::new(p.PA8, OutputType::PushPull)),
        None,
        None,
        None,
        Hertz(board::PWM_HZ),
        CountingMode::EdgeAlignedUp,
    );
    // Should a debug halt or a break clear MOE, the timer drives the gate
    // to its idle level (low) rather than letting it float on R_PD.
    power::drive_idle_when_off();
    // At 0 % and enabled at once: the timer drives the gate low from here.
    pwm.ch1().set_duty_cycle_fully_off();
    pwm.ch1().enable();
    let mut analog = Analog {
        adc: Adc::new(p.ADC1),
        position: p.PA0.degrade_adc(),
        drain: p.PA1.degrade_adc(),
        current: p.PA4.degrade_adc(),
        supply: p.PB0.degrade_adc(),
        vdda_v: board::analog::VREF_V,
    };
    analog.measure_vdda();
    let mut spi_config = spi::Config::default();
    // The MAX31855 takes at most 5 MHz. embassy maps kernel / freq (SPI2's
    // kernel clock is APB1, 45 MHz), rounded down, to a divider that can be
    // smaller than that ratio, so the clock can come out above the ask:
    // 4 MHz gives 45 / 4 = 11 → /8 = 5.625 MHz, over the limit; 2 MHz gives
    // 45 / 2 = 22 → /16 = 2.81 MHz (a 32-bit frame in 11 µs).
    spi_config.frequency = Hertz(2_000_000);
    spi_config.mode = spi::MODE_0;
    // Nothing on MISO reads all ones: a fault, not 0 °C.
    spi_config.miso_pull = Pull::Up;
    let thermocouple = Thermocouple::new(
        Spi::new_blocking_rxonly(p.SPI2, p.PB13, p.PB14, spi_config),
        Output::new(p.PB12, Level::High, Speed::VeryHigh),
    );
    let mut iwdg = IndependentWatchdog::new(p.IWDG, power::WATCHDOG_MS * 1000);
    iwdg.unleash();
    let board = NucleoBoard::new(pwm, analog, thermocouple, iwdg);

    // The link: USART2 on PA2 (TX) / PA3 (RX), interrupt-driven ring
    // buffers; 1 KiB of receive buffer holds 89 ms of a host at full speed.
    let Some(tx_buf) = cortex_m::singleton!(: [u8; 1024] = [0; 1024]) else {
        unreachable!("runs once")
    };
    let Some(rx_buf) = cortex_m::singleton!(: [u8; 1024] = [0; 1024]) else {
        unreachable!("runs once")
    };
    let mut uart_config = usart::Config::default();
    uart_config.baudrate = 115_200;
    let uart = defmt::unwrap!(BufferedUart::new(
        p.USART2,
        p.PA3,
        p.PA2,
        tx_buf,
        rx_buf,
        Irqs,
        uart_config
    ));
    let (tx, rx) = uart.split();
    let mut link = Link { tx, rx };

    let flash = TableFlash::new(
        Flash::new_blocking(p.FLASH)
            .into_blocking_regions()
            .bank1_region3,
    );
    let store = match PolicyStore::open(flash, SLOT_SIZE) {
        Ok(store) => store,
        // The slot constants do not fit the sectors: a build mistake,
        // caught before the wire can be driven (the gate is low already).
        Err(e) => defmt::panic!("policy-table layout: {}", defmt::Display2Format(&e)),
    };
    match store.info() {
        Some(i) => defmt::info!(
            "table: slot {=u8}, generation {=u32}, {=u32} bytes",
            i.slot,
            i.generation,
            i.length
        ),
        None => defmt::info!("no table in slot A (0x08040000) or B (0x08060000)"),
    }

    let mut device: FirmwareDevice =
        Device::with_tables(board, store, NAME, sma_firmware_core::VERSION, 0, 1.0);
    let mut server: Server = Server::new();
    let mut monitor = Monitor::new(&device);
    loop {
        let pass = server.pass(&mut device, &mut link);
        monitor.observe(&device, pass.received, &server);
        if pass.received == 0 && pass.pending == 0 {
            // Nothing to do: sleep a little (the executor waits for
            // interrupts); streams and runs are due in milliseconds.
            Timer::after_micros(100).await;
        } else {
            yield_now().await;
        }
    }
}
