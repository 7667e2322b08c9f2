//! The board's sensors: the ADC and its channels (the position
//! transducer, the wire's drain and current, the supply) and the MAX31855
//! thermocouple converter. Wiring and calibration: `README.md`.

use embassy_stm32::adc::{Adc, AnyAdcChannel, SampleTime};
use embassy_stm32::gpio::Output;
use embassy_stm32::mode::Blocking;
use embassy_stm32::peripherals::ADC1;
use embassy_stm32::spi::Spi;
use embassy_stm32::spi::mode::Master;
use embassy_time::{Duration, Instant};

use crate::board::analog;
use crate::max31855::{self, Fault};

/// The ADC and its channels.
pub struct Analog {
    /// ADC1.
    pub adc: Adc<'static, ADC1>,
    /// PA0 (A0): the position transducer, 0–3.3 V.
    pub position: AnyAdcChannel<'static, ADC1>,
    /// PA1 (A1): the MOSFET drain (the wire's low side) through its divider
    /// and RC filter.
    pub drain: AnyAdcChannel<'static, ADC1>,
    /// PA4 (A2): the current-sense amplifier's output through an RC filter.
    pub current: AnyAdcChannel<'static, ADC1>,
    /// PB0 (A3): the supply through its divider.
    pub supply: AnyAdcChannel<'static, ADC1>,
    /// VDDA, the ADC's reference, V: [`analog::VREF_V`] until
    /// [`measure_vdda`](Self::measure_vdda).
    pub vdda_v: f32,
}

impl Analog {
    fn volts(
        adc: &mut Adc<'static, ADC1>,
        ch: &mut AnyAdcChannel<'static, ADC1>,
        vdda_v: f32,
    ) -> f32 {
        let raw = adc.blocking_read(ch, SampleTime::CYCLES144);
        f32::from(raw) * vdda_v / analog::FULL_SCALE
    }

    /// Measures VDDA against the internal reference: VDDA = 3.3 V ×
    /// VREFIN_CAL / the VREFINT reading now (16 conversions averaged, each
    /// sampled 480 cycles, 21 µs at the ADC's 22.5 MHz, over the 10 µs
    /// VREFINT needs). Kept if plausible ([`analog::VDDA_PLAUSIBLE_V`]),
    /// else [`analog::VREF_V`], and logged either way. Once, at start:
    /// VDDA is a regulated rail, and a reading takes 0.4 ms.
    pub fn measure_vdda(&mut self) {
        let mut vrefint = self.adc.enable_vrefint();
        // VREFINT's start-up, 10 µs at most: 3,600 cycles at 180 MHz.
        cortex_m::asm::delay(3_600);
        let mut sum = 0u32;
        for _ in 0..16 {
            sum += u32::from(self.adc.blocking_read(&mut vrefint, SampleTime::CYCLES480));
        }
        let reading = sum as f32 / 16.0;
        // SAFETY: the system memory's calibration area, always readable,
        // and VREFIN_CAL is 2-byte aligned.
        let cal = unsafe { core::ptr::read_volatile(analog::VREFINT_CAL_ADDR as *const u16) };
        let vdda = analog::VREFINT_CAL_VDDA_V * f32::from(cal) / reading;
        if analog::VDDA_PLAUSIBLE_V.contains(&vdda) {
            defmt::info!(
                "VDDA {=f32} V (VREFINT {=f32} counts, factory {=u16} at 3.3 V)",
                vdda,
                reading,
                cal
            );
            self.vdda_v = vdda;
        } else {
            defmt::warn!(
                "VDDA from VREFINT implausible ({=f32} V: {=f32} counts, factory {=u16}): assuming {=f32} V",
                vdda,
                reading,
                cal,
                analog::VREF_V
            );
            self.vdda_v = analog::VREF_V;
        }
    }

    /// The supply, V.
    pub fn supply_v(&mut self) -> f32 {
        Self::volts(&mut self.adc, &mut self.supply, self.vdda_v) * analog::SUPPLY_DIVIDER
    }

    /// The drain (the wire's low side), averaged over the PWM period, V.
    pub fn drain_v(&mut self) -> f32 {
        Self::volts(&mut self.adc, &mut self.drain, self.vdda_v) * analog::DRAIN_DIVIDER
    }

    /// The wire's current averaged over the PWM period, A.
    pub fn current_avg_a(&mut self) -> f32 {
        Self::volts(&mut self.adc, &mut self.current, self.vdda_v)
            / (analog::CSA_GAIN * analog::SHUNT_OHM)
    }

    /// The position: [`analog::POSITION_OVERSAMPLE`] conversions summed.
    pub fn position_counts(&mut self) -> i32 {
        let mut sum = 0u32;
        for _ in 0..analog::POSITION_OVERSAMPLE {
            sum += u32::from(
                self.adc
                    .blocking_read(&mut self.position, SampleTime::CYCLES144),
            );
        }
        sum as i32
    }
}

/// The MAX31855 on SPI2 (SCK PB13, MISO PB14), chip select PB12.
///
/// Chip select low stops the converter's conversion in progress and a
/// conversion takes up to 100 ms (datasheet, t_CONV), so the chip is read
/// at most every [`CONVERSION`]; in between the last reading stands. Until
/// the first conversion is in, it reads as a fault (hot).
pub struct Thermocouple {
    spi: Spi<'static, Blocking, Master>,
    cs: Output<'static>,
    last: Result<i32, Fault>,
    next_read: Instant,
}

/// The MAX31855's longest conversion, plus a margin.
pub const CONVERSION: Duration = Duration::from_millis(110);

impl Thermocouple {
    /// The converter on `spi` (receive only, mode 0, at most 5 MHz:
    /// `main` asks for 2 MHz, which embassy makes 2.81 MHz) with
    /// chip select `cs` (high).
    pub fn new(spi: Spi<'static, Blocking, Master>, cs: Output<'static>) -> Self {
        Self {
            spi,
            cs,
            last: Err(Fault::NoDevice),
            next_read: Instant::now() + CONVERSION,
        }
    }

    /// The latest conversion, decoded.
    pub fn read(&mut self) -> Result<i32, Fault> {
        let now = Instant::now();
        if now >= self.next_read {
            let mut frame = [0u8; 4];
            self.cs.set_low();
            let result = self.spi.blocking_read(&mut frame);
            self.cs.set_high();
            self.last = match result {
                Ok(()) => max31855::decode(u32::from_be_bytes(frame)),
                Err(_) => Err(Fault::NoDevice),
            };
            self.next_read = now + CONVERSION;
        }
        self.last
    }
}
