//! The material parameters of Table 2 and the thermoelastic constants of
//! Table 3 they give, and the boundary curves of Eq. 13–19.

use crate::error::{ParamError, finite};
use crate::math::clamp;

/// An error naming `key`, its `value` and `why` it is refused, unless `ok`.
fn require(ok: bool, key: &'static str, value: f64, why: &'static str) -> Result<(), ParamError> {
    if ok {
        Ok(())
    } else {
        Err(ParamError::new(key, value, why))
    }
}

/// Material parameters of Table 2.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct PreisachParams {
    /// Martensite start `M_s`, °C.
    pub m_s_c: f64,
    /// Martensite finish `M_f`, °C.
    pub m_f_c: f64,
    /// Austenite start `A_s`, °C.
    pub a_s_c: f64,
    /// Austenite finish `A_f`, °C.
    pub a_f_c: f64,
    /// Strain of full martensite, fraction.
    pub strain_min: f64,
    /// Strain of full austenite, fraction.
    pub strain_max: f64,
}

impl PreisachParams {
    /// Table 2 of the thesis.
    pub const TABLE_2: PreisachParams = PreisachParams {
        m_s_c: 60.0,
        m_f_c: 35.0,
        a_s_c: 45.0,
        a_f_c: 75.0,
        strain_min: 0.0,
        strain_max: 0.033,
    };

    /// Checks the values; the error names the `preisach.*` key.
    pub fn validate(&self) -> Result<(), ParamError> {
        finite("preisach.m_s_c", self.m_s_c)?;
        finite("preisach.m_f_c", self.m_f_c)?;
        finite("preisach.a_s_c", self.a_s_c)?;
        finite("preisach.a_f_c", self.a_f_c)?;
        finite("preisach.strain_min", self.strain_min)?;
        finite("preisach.strain_max", self.strain_max)?;
        require(
            self.a_f_c > self.a_s_c,
            "preisach.a_f_c",
            self.a_f_c,
            "must be above preisach.a_s_c (A_f > A_s)",
        )?;
        require(
            self.m_s_c > self.m_f_c,
            "preisach.m_s_c",
            self.m_s_c,
            "must be above preisach.m_f_c (M_s > M_f)",
        )?;
        require(
            self.a_s_c > self.m_f_c,
            "preisach.a_s_c",
            self.a_s_c,
            "must be above preisach.m_f_c (A_s > M_f)",
        )?;
        require(
            self.a_f_c > self.m_s_c,
            "preisach.a_f_c",
            self.a_f_c,
            "must be above preisach.m_s_c (A_f > M_s)",
        )?;
        require(
            self.strain_max > self.strain_min,
            "preisach.strain_max",
            self.strain_max,
            "must be above preisach.strain_min",
        )?;
        require(
            self.strain_min >= 0.0,
            "preisach.strain_min",
            self.strain_min,
            "must not be negative",
        )?;
        require(
            self.strain_max < 0.2,
            "preisach.strain_max",
            self.strain_max,
            "is a fraction and must be below 0.2 (20 %)",
        )?;
        Ok(())
    }

    /// Eq. 14–19: the thermoelastic constants (Table 3 for Table 2).
    pub fn thermoelastic(&self) -> Thermoelastic {
        Thermoelastic {
            t0_h_c: (self.a_s_c + self.a_f_c) / 2.0,
            t0_c_c: (self.m_s_c + self.m_f_c) / 2.0,
            k_bh_per_c: 5.6 / (self.a_s_c - self.a_f_c),
            k_th_per_c: 4.3 / (self.a_s_c - self.a_f_c),
            k_bc_per_c: 3.6 / (self.m_f_c - self.m_s_c),
            k_tc_per_c: 4.5 / (self.m_f_c - self.m_s_c),
        }
    }

    /// Lowest and highest temperature of the Preisach plane, °C.
    pub fn plane_c(&self) -> (f64, f64) {
        (self.m_f_c.min(self.a_s_c), self.a_f_c.max(self.m_s_c))
    }

    /// Phase fraction on the major heating branch (Eq. 13, rescaled to
    /// `[A_s, A_f]`), exact at every temperature.
    pub fn heating_fraction(&self, temperature_c: f64) -> f64 {
        let te = self.thermoelastic();
        rescaled(
            temperature_c,
            self.a_s_c,
            self.a_f_c,
            te.t0_h_c,
            te.k_bh_per_c,
            te.k_th_per_c,
        )
    }

    /// Phase fraction on the major cooling branch (Eq. 13, rescaled to
    /// `[M_f, M_s]`), exact at every temperature.
    pub fn cooling_fraction(&self, temperature_c: f64) -> f64 {
        let te = self.thermoelastic();
        rescaled(
            temperature_c,
            self.m_f_c,
            self.m_s_c,
            te.t0_c_c,
            te.k_bc_per_c,
            te.k_tc_per_c,
        )
    }

    /// Strain of a phase fraction.
    pub fn strain(&self, fraction: f64) -> f64 {
        self.strain_min + (self.strain_max - self.strain_min) * fraction
    }
}

impl Default for PreisachParams {
    fn default() -> Self {
        Self::TABLE_2
    }
}

/// Thermoelastic constants of Eq. 14–19 (the thesis' Table 3).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Thermoelastic {
    /// `T_0H`, °C.
    pub t0_h_c: f64,
    /// `T_0C`, °C.
    pub t0_c_c: f64,
    /// `k_BH`, 1/°C.
    pub k_bh_per_c: f64,
    /// `k_TH`, 1/°C.
    pub k_th_per_c: f64,
    /// `k_BC`, 1/°C.
    pub k_bc_per_c: f64,
    /// `k_TC`, 1/°C.
    pub k_tc_per_c: f64,
}

/// Eq. 13 with `k_bottom` below `t0` and `k_top` above.
fn eq13(temperature_c: f64, t0: f64, k_bottom: f64, k_top: f64) -> f64 {
    let k = if temperature_c <= t0 { k_bottom } else { k_top };
    1.0 / (1.0 + libm::exp(k * (temperature_c - t0)))
}

/// Eq. 13 rescaled to reach exactly 0 at `start` and 1 at `finish`.
fn rescaled(temperature_c: f64, start: f64, finish: f64, t0: f64, kb: f64, kt: f64) -> f64 {
    if temperature_c <= start {
        return 0.0;
    }
    if temperature_c >= finish {
        return 1.0;
    }
    let lo = eq13(start, t0, kb, kt);
    let hi = eq13(finish, t0, kb, kt);
    clamp((eq13(temperature_c, t0, kb, kt) - lo) / (hi - lo), 0.0, 1.0)
}
