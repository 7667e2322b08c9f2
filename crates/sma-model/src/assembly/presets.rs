//! Named assemblies of the thesis wire (sources in `docs/assemblies.md`).
//!
//! | preset | wires | load | stress at rest (`cargo run -p sma-model --release --example assemblies`) |
//! |---|---|---|---|
//! | `weight` | 1 | the thesis rig's free weight, 6.08 N | 120.0 MPa |
//! | `spring` | 1 | bias spring: 6.08 N at the nominal length, 500 N/m | 114.7 MPa (the spring gives as the wire stretches) |
//! | `pair` | 2 | antagonist across a 263.59 mm span, a 2,000 N/m link in each line | 60.0 MPa in both (3.04 N) |
//! | `platform` | 3 | 30 mm radius; 9.12 N weight and a 9.12 N, 1,500 N/m spring at the centre | 114.7 MPa in each |
//!
//! Every wire is the thesis wire (130 mm, 0.254 mm, the tanh fit of
//! Table 2) whose hysteresis constants hold at the thesis rig's 120 MPa
//! (`physics.reference_stress_mpa`), with NiTi's mechanics
//! ([`MechanicsParams::NITI`]).

use super::{Assembly, AssemblyConfig, HangingLoad, Load, PlatformLoad, pair_span_m};
use crate::config::{ModelConfig, TANH_MEMORY};
use crate::error::ParamError;
use crate::tanh::TanhHysteresis;
use crate::wire::Wire;

/// The stress at which the thesis' tanh constants hold: the rig's free
/// weight gave "approximately 120 MPa" (thesis, Ch. III), MPa.
pub const THESIS_STRESS_MPA: f64 = 120.0;

/// A named assembly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AssemblyPreset {
    /// One wire under the thesis rig's dead weight: today's [`Wire`].
    Weight,
    /// One wire against a bias spring.
    Spring,
    /// Two wires against each other (an antagonistic pair).
    Pair,
    /// Three wires at 120° holding a platform with a central load.
    Platform,
}

/// The pre-tension of the `pair` preset, N (60 MPa on the thesis wire).
pub const PAIR_PRETENSION_N: f64 = 3.04;

impl AssemblyPreset {
    /// Every preset.
    pub const ALL: [AssemblyPreset; 4] = [
        AssemblyPreset::Weight,
        AssemblyPreset::Spring,
        AssemblyPreset::Pair,
        AssemblyPreset::Platform,
    ];

    /// The name `--assembly` takes.
    pub fn name(self) -> &'static str {
        match self {
            AssemblyPreset::Weight => "weight",
            AssemblyPreset::Spring => "spring",
            AssemblyPreset::Pair => "pair",
            AssemblyPreset::Platform => "platform",
        }
    }

    /// The preset called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The number of wires.
    pub fn wires(self) -> usize {
        self.load().wires()
    }

    /// Each wire's model: the thesis wire, its hysteresis constants held at
    /// [`THESIS_STRESS_MPA`].
    pub fn model(self) -> ModelConfig {
        let mut m = ModelConfig::default();
        m.physics.reference_stress_mpa = THESIS_STRESS_MPA;
        m.physics.stress_mpa = THESIS_STRESS_MPA;
        m
    }

    /// The mechanics and loads.
    pub fn config(self) -> AssemblyConfig {
        let mut c = AssemblyConfig::default();
        match self {
            AssemblyPreset::Weight => {}
            AssemblyPreset::Spring => {
                c.spring = HangingLoad {
                    weight_n: 0.0,
                    rate_n_per_m: 500.0,
                    preload_n: 6.08,
                };
            }
            AssemblyPreset::Pair => {
                c.pair.link_compliance_m_per_n = 0.5e-3;
                c.pair.span_m = self
                    .wire()
                    .map(|w| {
                        pair_span_m(
                            &[w.clone(), w],
                            &[c.mechanics; 2],
                            PAIR_PRETENSION_N,
                            c.pair.link_compliance_m_per_n,
                        )
                    })
                    .unwrap_or(c.pair.span_m);
            }
            AssemblyPreset::Platform => {
                c.platform = PlatformLoad {
                    radius_m: 0.03,
                    weight_n: 9.12,
                    rate_n_per_m: 1500.0,
                    preload_n: 9.12,
                };
            }
        }
        c
    }

    /// The load of the preset's configuration.
    pub fn load(self) -> Load {
        load_of(self, &self.config())
    }

    /// The load of this kind of assembly in `config` (a `[spring]`,
    /// `[pair]` or `[platform]` section).
    pub fn load_from(self, config: &AssemblyConfig) -> Load {
        load_of(self, config)
    }

    /// One of the preset's wires, fully martensitic at the coolant
    /// temperature.
    pub fn wire(self) -> Result<Wire<TanhHysteresis<TANH_MEMORY>>, ParamError> {
        let m = self.model();
        let shift = m.physics.transformation_shift_c();
        let mut w = Wire::with_physics(
            m.wire,
            m.physics,
            TanhHysteresis::new(m.tanh, m.wire.ambient_c - shift),
        )?;
        w.reset_martensite(m.wire.ambient_c);
        Ok(w)
    }

    /// The preset's assembly, every wire fully martensitic at the coolant
    /// temperature. The error names `assembly.wires` when `N` is not
    /// [`wires`](Self::wires).
    pub fn build<const N: usize>(
        self,
    ) -> Result<Assembly<TanhHysteresis<TANH_MEMORY>, N>, ParamError> {
        self.build_with(&self.config())
    }

    /// [`build`](Self::build) with the mechanics and load of `config`
    /// (checked; the error names the key).
    pub fn build_with<const N: usize>(
        self,
        config: &AssemblyConfig,
    ) -> Result<Assembly<TanhHysteresis<TANH_MEMORY>, N>, ParamError> {
        config.validate()?;
        let w = self.wire()?;
        Assembly::new(
            core::array::from_fn(|_| w.clone()),
            [config.mechanics; N],
            load_of(self, config),
        )
    }
}

/// The load `preset` takes from `config`.
fn load_of(preset: AssemblyPreset, config: &AssemblyConfig) -> Load {
    match preset {
        AssemblyPreset::Weight | AssemblyPreset::Spring => Load::Hanging(config.spring),
        AssemblyPreset::Pair => Load::Pair(config.pair),
        AssemblyPreset::Platform => Load::Platform(config.platform),
    }
}
