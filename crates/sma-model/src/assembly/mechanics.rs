//! The strain of one wire under stress: transformation, elastic, thermal.

use crate::error::{ParamError, finite, positive};

/// The mechanical constants of one wire in an assembly (config section
/// `[mechanics]`). The defaults are NiTi actuator wire's (sources in
/// `docs/assemblies.md`).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct MechanicsParams {
    /// Young's modulus of the austenite, GPa (NiTi: 75–83).
    pub austenite_modulus_gpa: f64,
    /// Young's modulus of the martensite, GPa (NiTi: 28–41).
    pub martensite_modulus_gpa: f64,
    /// Linear thermal expansion of the austenite, 1/°C (NiTi: 11.0e-6).
    pub austenite_expansion_per_c: f64,
    /// Linear thermal expansion of the martensite, 1/°C (NiTi: 6.6e-6).
    pub martensite_expansion_per_c: f64,
    /// Temperature at which the wire's length `L` is its martensitic,
    /// unstressed length (no thermal strain), °C.
    pub reference_temperature_c: f64,
    /// Highest stress the wire may carry, MPa; above it the assembly
    /// reports an overload (Dynalloy's recommended maximum for long life:
    /// 172 MPa, 25 ksi).
    pub max_stress_mpa: f64,
}

impl MechanicsParams {
    /// NiTi actuator wire: 75 / 28 GPa, 11.0e-6 / 6.6e-6 per °C, measured at
    /// the thesis' 21 °C coolant, 172 MPa limit.
    pub const NITI: MechanicsParams = MechanicsParams {
        austenite_modulus_gpa: 75.0,
        martensite_modulus_gpa: 28.0,
        austenite_expansion_per_c: 11.0e-6,
        martensite_expansion_per_c: 6.6e-6,
        reference_temperature_c: 21.0,
        max_stress_mpa: 172.0,
    };

    /// Checks every constant; the error names the `mechanics.*` key.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive(
            "mechanics.austenite_modulus_gpa",
            self.austenite_modulus_gpa,
        )?;
        positive(
            "mechanics.martensite_modulus_gpa",
            self.martensite_modulus_gpa,
        )?;
        finite(
            "mechanics.austenite_expansion_per_c",
            self.austenite_expansion_per_c,
        )?;
        finite(
            "mechanics.martensite_expansion_per_c",
            self.martensite_expansion_per_c,
        )?;
        finite(
            "mechanics.reference_temperature_c",
            self.reference_temperature_c,
        )?;
        positive("mechanics.max_stress_mpa", self.max_stress_mpa)?;
        Ok(())
    }

    /// Elastic compliance at austenite fraction `xi`, 1/MPa, by the Reuss
    /// (iso-stress) rule: `1/E(ξ) = ξ/E_A + (1 − ξ)/E_M`.
    pub fn compliance_per_mpa(&self, xi: f64) -> f64 {
        let xi = xi.clamp(0.0, 1.0);
        (xi / self.austenite_modulus_gpa + (1.0 - xi) / self.martensite_modulus_gpa) * 1e-3
    }

    /// Young's modulus at austenite fraction `xi`, GPa (Reuss).
    pub fn modulus_gpa(&self, xi: f64) -> f64 {
        1e-3 / self.compliance_per_mpa(xi)
    }

    /// Thermal expansion at austenite fraction `xi`, 1/°C (linear in `ξ`).
    pub fn expansion_per_c(&self, xi: f64) -> f64 {
        let xi = xi.clamp(0.0, 1.0);
        xi * self.austenite_expansion_per_c + (1.0 - xi) * self.martensite_expansion_per_c
    }

    /// The strain of a wire whose hysteresis gives the contraction
    /// `transformation` at austenite fraction `xi`, at `temperature_c` and
    /// `stress_mpa`.
    pub fn strain(
        &self,
        transformation: f64,
        xi: f64,
        temperature_c: f64,
        stress_mpa: f64,
    ) -> Strain {
        let elastic = stress_mpa * self.compliance_per_mpa(xi);
        let thermal = self.expansion_per_c(xi) * (temperature_c - self.reference_temperature_c);
        Strain {
            transformation,
            elastic,
            thermal,
            total: transformation - elastic - thermal,
        }
    }
}

impl Default for MechanicsParams {
    fn default() -> Self {
        Self::NITI
    }
}

/// The parts of a wire's strain. `transformation` and `total` are
/// contractions (positive: shorter than `L`, as a [`Wire`](crate::Wire)'s
/// strain); `elastic` and `thermal` are extensions.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Strain {
    /// Contraction of the transformation, the hysteresis' strain.
    pub transformation: f64,
    /// Elastic extension `σ / E(ξ)`.
    pub elastic: f64,
    /// Thermal extension `α(ξ) (T − T_ref)`.
    pub thermal: f64,
    /// Net contraction `transformation − elastic − thermal`: the wire's
    /// length is `L (1 − total)`.
    pub total: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_moduli_mix_by_compliance_and_the_strain_adds_its_parts() {
        let m = MechanicsParams::NITI;
        assert!((m.modulus_gpa(0.0) - 28.0).abs() < 1e-12);
        assert!((m.modulus_gpa(1.0) - 75.0).abs() < 1e-12);
        // Reuss at half: 1 / (0.5 / 75 + 0.5 / 28) = 40.78 GPa (Voigt: 51.5).
        assert!((m.modulus_gpa(0.5) - 40.776_699).abs() < 1e-6);
        assert!((m.expansion_per_c(0.5) - 8.8e-6).abs() < 1e-18);
        // 120 MPa on martensite at 21 °C: 120 / 28,000 of extension, no
        // thermal strain; on austenite at 100 °C: 120 / 75,000 and
        // 11e-6 × 79.
        let cold = m.strain(0.0, 0.0, 21.0, 120.0);
        assert!((cold.elastic - 120.0 / 28_000.0).abs() < 1e-15);
        assert_eq!(cold.thermal, 0.0);
        assert_eq!(cold.total, -cold.elastic);
        let hot = m.strain(0.033, 1.0, 100.0, 120.0);
        assert!((hot.elastic - 0.0016).abs() < 1e-15);
        assert!((hot.thermal - 11e-6 * 79.0).abs() < 1e-15);
        assert!((hot.total - (0.033 - 0.0016 - 11e-6 * 79.0)).abs() < 1e-15);
        // Out-of-range fractions are clamped, bad constants refused by key.
        assert_eq!(m.modulus_gpa(-1.0), m.modulus_gpa(0.0));
        let bad = MechanicsParams {
            martensite_modulus_gpa: 0.0,
            ..m
        };
        assert_eq!(
            bad.validate().expect_err("refused").key,
            "mechanics.martensite_modulus_gpa"
        );
    }
}
