//! The configuration of an assembly: every constant of its mechanics and
//! loads, with ranges and units as [`ModelConfig`](crate::ModelConfig)'s.

use super::{HangingLoad, MechanicsParams, PairLoad, PlatformLoad};
use crate::config::{KeyRange, key_ranges};
use crate::error::ParamError;

// One table is the source of every key, as in `config.rs`: its name, its
// field, its range and unit, its meaning.
macro_rules! assembly_keys {
    ($($section:ident . $name:ident : $min:literal ..= $max:literal, $unit:literal, $meaning:literal;)*) => {
        /// The physical range and meaning of every assembly key, in the
        /// order of [`AssemblyConfig::KEYS`].
        pub const ASSEMBLY_RANGES: &[KeyRange] =
            key_ranges!($($section . $name : $min ..= $max, $unit, $meaning;)*);

        impl AssemblyConfig {
            /// Every key, as `section.name`.
            pub const KEYS: &'static [&'static str] =
                &[$(concat!(stringify!($section), ".", stringify!($name))),*];

            /// The value behind a key given as `section.name` (names repeat
            /// across sections). `None` for an unknown key.
            pub fn field_mut(&mut self, key: &str) -> Option<&mut f64> {
                Some(match key.split_once('.')? {
                    $((stringify!($section), stringify!($name)) => &mut self.$section.$name,)*
                    _ => return None,
                })
            }
        }
    };
}

assembly_keys! {
    mechanics.austenite_modulus_gpa: 10.0 ..= 300.0, "GPa",
        "Young's modulus of the austenite E_A (NiTi: 75–83)";
    mechanics.martensite_modulus_gpa: 5.0 ..= 300.0, "GPa",
        "Young's modulus of the martensite E_M (NiTi: 28–41); mixed by the Reuss rule 1/E = ξ/E_A + (1 − ξ)/E_M";
    mechanics.austenite_expansion_per_c: -1e-4 ..= 1e-4, "1/°C",
        "thermal expansion of the austenite α_A (NiTi: 11.0e-6)";
    mechanics.martensite_expansion_per_c: -1e-4 ..= 1e-4, "1/°C",
        "thermal expansion of the martensite α_M (NiTi: 6.6e-6)";
    mechanics.reference_temperature_c: -100.0 ..= 200.0, "°C",
        "temperature at which L is the wire's unstressed martensitic length";
    mechanics.max_stress_mpa: 1.0 ..= 2000.0, "MPa",
        "stress above which a wire is overloaded (Dynalloy's recommended maximum: 172)";
    spring.weight_n: 0.0 ..= 1e4, "N",
        "dead weight on a hanging wire";
    spring.rate_n_per_m: 0.0 ..= 1e7, "N/m",
        "bias spring rate (0: no spring, a constant load)";
    spring.preload_n: 0.0 ..= 1e4, "N",
        "bias spring force at the wire's nominal length";
    pair.span_m: 2e-3 ..= 20.0, "m",
        "distance between the anchors of an antagonistic pair (wires and links)";
    pair.link_compliance_m_per_n: 0.0 ..= 1.0, "m/N",
        "compliance of the link in series with each wire of a pair (0: tied directly)";
    platform.radius_m: 1e-3 ..= 1.0, "m",
        "radius of the circle of a platform's three attachment points (90°, 210°, 330°)";
    platform.weight_n: 0.0 ..= 1e4, "N",
        "dead weight at the platform's centre";
    platform.rate_n_per_m: 0.0 ..= 1e7, "N/m",
        "rate of the spring under the platform's centre (0: none)";
    platform.preload_n: 0.0 ..= 1e4, "N",
        "force of that spring at the nominal height";
}

/// Every constant of an assembly's mechanics and loads (sections
/// `[mechanics]`, `[spring]`, `[pair]`, `[platform]`); the wires' own
/// constants are a [`ModelConfig`](crate::ModelConfig).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct AssemblyConfig {
    /// Each wire's mechanical constants.
    pub mechanics: MechanicsParams,
    /// A hanging wire's weight and bias spring.
    pub spring: HangingLoad,
    /// An antagonistic pair.
    pub pair: PairLoad,
    /// A platform on three wires.
    pub platform: PlatformLoad,
}

impl AssemblyConfig {
    /// The value behind a key (see [`field_mut`](Self::field_mut)).
    pub fn get(&self, key: &str) -> Option<f64> {
        let mut copy = *self;
        copy.field_mut(key).map(|v| *v)
    }

    /// Checks every section, then every key against its range
    /// ([`ASSEMBLY_RANGES`]); the error names the key, its value and the
    /// range.
    pub fn validate(&self) -> Result<(), ParamError> {
        self.mechanics.validate()?;
        self.spring.validate()?;
        self.pair.validate()?;
        self.platform.validate()?;
        for r in ASSEMBLY_RANGES {
            let v = self.get(r.key).unwrap_or(f64::NAN);
            if !(v >= r.min && v <= r.max) {
                return Err(ParamError::new(r.key, v, r.reason));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_key_has_a_range_holding_its_default_and_reaches_its_own_field() {
        let keys: std::vec::Vec<&str> = ASSEMBLY_RANGES.iter().map(|r| r.key).collect();
        assert_eq!(keys, AssemblyConfig::KEYS);
        let cfg = AssemblyConfig::default();
        cfg.validate().expect("defaults are valid");
        let mut c = cfg;
        for (i, key) in AssemblyConfig::KEYS.iter().enumerate() {
            *c.field_mut(key).expect("known key") = 1000.0 + i as f64;
        }
        for (i, key) in AssemblyConfig::KEYS.iter().enumerate() {
            assert_eq!(c.get(key), Some(1000.0 + i as f64), "{key}");
        }
        assert_eq!(
            c.get("weight_n"),
            None,
            "names repeat: the section is needed"
        );
    }

    #[test]
    fn out_of_range_values_are_refused_by_key_and_range() {
        let mut cfg = AssemblyConfig::default();
        cfg.mechanics.max_stress_mpa = 5000.0;
        let e = cfg.validate().expect_err("refused");
        assert_eq!(e.key, "mechanics.max_stress_mpa");
        assert_eq!(e.reason, "is outside its physical range 1.0 to 2000.0 MPa");
        let mut cfg = AssemblyConfig::default();
        cfg.pair.link_compliance_m_per_n = -1.0;
        let e = cfg.validate().expect_err("refused");
        assert_eq!(e.key, "pair.link_compliance_m_per_n");
        assert_eq!(e.reason, "must not be negative");
    }
}
