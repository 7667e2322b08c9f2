//! The interface shared by the tanh and Preisach hysteresis models.

/// A rate-independent temperature → strain hysteresis.
///
/// Strain is a fraction (0.033 = 3.3 %), positive for contraction: 0 is the
/// un-actuated martensitic wire, the maximum is full austenite. Because the
/// model is rate-independent, only the sequence of temperatures matters, not
/// how fast they are visited.
pub trait Hysteresis {
    /// Forgets all history: the wire was fully martensitic and has been heated
    /// to `temperature_c` (it lies on the major heating branch).
    fn reset_martensite(&mut self, temperature_c: f64);
    /// Forgets all history: the wire was fully austenitic and has been cooled
    /// to `temperature_c` (it lies on the major cooling branch).
    fn reset_austenite(&mut self, temperature_c: f64);
    /// Moves the temperature to `temperature_c` and returns the new strain.
    /// A non-finite temperature is ignored and leaves the state unchanged.
    fn update(&mut self, temperature_c: f64) -> f64;
    /// Current strain, fraction.
    fn strain(&self) -> f64;
    /// Current austenite phase fraction, 0 (martensite) to 1 (austenite).
    fn phase_fraction(&self) -> f64;
    /// Current temperature, °C.
    fn temperature_c(&self) -> f64;
    /// Strain on the major heating branch at `temperature_c`.
    fn major_heating_strain(&self, temperature_c: f64) -> f64;
    /// Strain on the major cooling branch at `temperature_c`.
    fn major_cooling_strain(&self, temperature_c: f64) -> f64;
    /// Direction of the branch the state is on (of the last move).
    fn direction(&self) -> crate::Direction;
    /// Number of reversal points forgotten because the memory was full.
    fn forgotten_reversals(&self) -> u64;
}

macro_rules! forward {
    ($($ty:ty),*) => {$(
        impl<H: Hysteresis + ?Sized> Hysteresis for $ty {
            fn reset_martensite(&mut self, temperature_c: f64) {
                (**self).reset_martensite(temperature_c)
            }
            fn reset_austenite(&mut self, temperature_c: f64) {
                (**self).reset_austenite(temperature_c)
            }
            fn update(&mut self, temperature_c: f64) -> f64 {
                (**self).update(temperature_c)
            }
            fn strain(&self) -> f64 {
                (**self).strain()
            }
            fn phase_fraction(&self) -> f64 {
                (**self).phase_fraction()
            }
            fn temperature_c(&self) -> f64 {
                (**self).temperature_c()
            }
            fn major_heating_strain(&self, temperature_c: f64) -> f64 {
                (**self).major_heating_strain(temperature_c)
            }
            fn major_cooling_strain(&self, temperature_c: f64) -> f64 {
                (**self).major_cooling_strain(temperature_c)
            }
            fn direction(&self) -> crate::Direction {
                (**self).direction()
            }
            fn forgotten_reversals(&self) -> u64 {
                (**self).forgotten_reversals()
            }
        }
    )*};
}

forward!(&mut H);
#[cfg(feature = "std")]
forward!(std::boxed::Box<H>);

/// A hysteresis model behind a pointer that can be copied: what a wire of
/// a model chosen at run time holds (`Box<dyn DynHysteresis>`), so that a
/// simulation can try a move on a copy of itself.
#[cfg(feature = "std")]
pub trait DynHysteresis: Hysteresis + Send {
    /// A boxed copy.
    fn clone_box(&self) -> std::boxed::Box<dyn DynHysteresis>;
}

#[cfg(feature = "std")]
impl<T: Hysteresis + Clone + Send + 'static> DynHysteresis for T {
    fn clone_box(&self) -> std::boxed::Box<dyn DynHysteresis> {
        std::boxed::Box::new(self.clone())
    }
}

#[cfg(feature = "std")]
impl Clone for std::boxed::Box<dyn DynHysteresis> {
    fn clone(&self) -> Self {
        (**self).clone_box()
    }
}

/// The temperature in `[lo_c, hi_c]` at which the non-decreasing
/// `strain_at` reaches `strain`, by bisection (48 halvings: well below a
/// micro-kelvin over any rig's range). An end of the interval if `strain` is
/// outside what the interval reaches.
pub fn temperature_for_strain(
    strain_at: impl Fn(f64) -> f64,
    strain: f64,
    lo_c: f64,
    hi_c: f64,
) -> f64 {
    let (mut a, mut b) = (lo_c, hi_c);
    for _ in 0..48 {
        let m = 0.5 * (a + b);
        if strain_at(m) < strain {
            a = m;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

/// The temperature on the major heating (`heating`) or cooling branch of
/// `params` at `strain`, within `[lo_c, hi_c]`.
pub fn major_branch_temperature(
    params: &crate::TanhParams,
    heating: bool,
    strain: f64,
    lo_c: f64,
    hi_c: f64,
) -> f64 {
    let branch = |t: f64| {
        if heating {
            params.major_heating_strain(t)
        } else {
            params.major_cooling_strain(t)
        }
    };
    temperature_for_strain(branch, strain, lo_c, hi_c)
}
