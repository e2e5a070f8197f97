//! The file format: one serde type per table. Field names are the file's keys, so a key
//! named in an error is the key in the file.

use serde::ser::SerializeStruct;
use serde::{Deserialize, Serialize, Serializer};

use super::rows;
use crate::identify::Excitation;
use crate::integrate::Tolerance;
use crate::model::{SegmentParams, UncertaintyClass};

/// Most segments a scenario may ask for; a larger `segments` is refused before anything
/// is allocated.
pub const MAX_SEGMENTS: usize = 1_000_000;

/// Most fixed steps a scenario may ask for (`t_end / dt`).
pub const MAX_FIXED_STEPS: f64 = 1e9;

/// A closed-loop run described as data. Field names are the file format's keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Number of segments `N`.
    pub segments: usize,
    /// End time in s (the run starts at 0).
    pub t_end: f64,
    /// Output spacing in s.
    #[serde(default = "default_output_dt")]
    pub output_dt: f64,
    /// `[plant]`: the parameters of every segment that `[[segment]]` does not override.
    /// Keys `inertia` (`I_p`), `damping` (`b`), `elastic` (`c`), `stiffness` (`EI`),
    /// `length` (`l`); each defaults to the documented default plant.
    #[serde(default)]
    pub plant: SegmentParams,
    /// `[[segment]]`: per-segment overrides of `[plant]`, in order from the base (the
    /// first table is segment 0). Fewer tables than `segments` leave the rest at `[plant]`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub segment: Vec<SegmentSpec>,
    /// Target curvatures.
    pub target: TargetSpec,
    /// Initial state; vertical and at rest when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial: Option<InitialSpec>,
    /// The control law.
    pub controller: ControllerSpec,
    /// The plant's nonlinear term.
    #[serde(default)]
    pub h: HSpec,
    /// The uncertainty bound a stability check assumes; the h-model's own when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<UncertaintySpec>,
    /// The integrator.
    #[serde(default)]
    pub integrator: IntegratorSpec,
    /// `[excitation]`: a chirp or PRBS test torque added to the controller's output, for
    /// identification experiments; none when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub excitation: Option<ExcitationSpec>,
}

pub(super) fn default_output_dt() -> f64 {
    0.01
}

/// One `[[segment]]` table: any of the five `[plant]` keys, each overriding `[plant]` for
/// this segment only.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentSpec {
    /// `I_p`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia: Option<f64>,
    /// `b`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping: Option<f64>,
    /// `c`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elastic: Option<f64>,
    /// `EI`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stiffness: Option<f64>,
    /// `l`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<f64>,
}

impl SegmentSpec {
    /// `plant` with the keys this table sets replaced.
    pub fn apply(&self, plant: SegmentParams) -> SegmentParams {
        SegmentParams {
            inertia_density: self.inertia.unwrap_or(plant.inertia_density),
            damping: self.damping.unwrap_or(plant.damping),
            elastic: self.elastic.unwrap_or(plant.elastic),
            stiffness: self.stiffness.unwrap_or(plant.stiffness),
            length: self.length.unwrap_or(plant.length),
        }
    }

    /// The table that turns `plant` into `segment`: the keys whose values differ.
    pub fn between(plant: SegmentParams, segment: SegmentParams) -> SegmentSpec {
        let differs = |a: f64, b: f64| (a.to_bits() != b.to_bits()).then_some(b);
        SegmentSpec {
            inertia: differs(plant.inertia_density, segment.inertia_density),
            damping: differs(plant.damping, segment.damping),
            elastic: differs(plant.elastic, segment.elastic),
            stiffness: differs(plant.stiffness, segment.stiffness),
            length: differs(plant.length, segment.length),
        }
    }
}

/// `[target]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    /// `[κ_θd, κ_qd]` per segment, 1/m.
    #[serde(deserialize_with = "rows::rows")]
    pub kappa: Vec<[f64; 2]>,
}

/// `[initial]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSpec {
    /// `[κ_θ, κ_q]` per segment; zero when absent.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "rows::optional_rows")]
    pub kappa: Option<Vec<[f64; 2]>>,
    /// `[κ̇_θ, κ̇_q]` per segment; zero when absent.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "rows::optional_rows")]
    pub dkappa: Option<Vec<[f64; 2]>>,
}

/// `controller.law`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Law {
    /// `τ = τ_d − K1 e − K2 ė` ([`PdFeedforward`](crate::control::PdFeedforward)).
    PdFeedforward,
    /// `τ = −K1 e − K2 ė`, eq. (15) literally ([`Pd`](crate::control::Pd)).
    Pd,
}

/// `controller.feedforward`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Feedforward {
    /// `τ_d` from eq. (11) with the plant's own h-model.
    Model,
    /// `τ_d = EI* κ_d / c*` (h ignored).
    Linear,
}

/// `[controller]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// The law.
    pub law: Law,
    /// How `τ_d` is computed (`pd-feedforward` only; default `model`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feedforward: Option<Feedforward>,
    /// `k1`: one number (`K1 = k1·I`) or one `[θ, q]` row per segment
    /// (`K1 = diag(k_1θ^i, k_1q^i)`).
    #[serde(deserialize_with = "rows::gain")]
    pub k1: GainSpec,
    /// `k2`, as `k1`.
    #[serde(deserialize_with = "rows::gain")]
    pub k2: GainSpec,
    /// Torque saturation per component, N·m ([`Saturated`](crate::control::Saturated)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_limit: Option<f64>,
    /// Sampling period of a digital controller with zero-order hold, s
    /// ([`Sampled`](crate::control::Sampled)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_period: Option<f64>,
}

/// `controller.k1` or `controller.k2`: `k1 = 20.0`, or `k1 = [[20.0, 20.0], [15.0, 18.0]]`
/// (one `[θ, q]` row per segment, checked against `segments` when the scenario is prepared).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum GainSpec {
    /// The same gain on every component of every segment.
    Uniform(f64),
    /// One `[θ, q]` row per segment.
    Rows(Vec<[f64; 2]>),
}

impl GainSpec {
    /// The gain when it is one number.
    pub fn uniform(&self) -> Option<f64> {
        match self {
            GainSpec::Uniform(v) => Some(*v),
            GainSpec::Rows(_) => None,
        }
    }

    /// The gain as one `[θ, q]` row per segment of an `n`-segment arm (a number repeated;
    /// rows as written, whatever their count).
    pub fn rows(&self, n: usize) -> Vec<[f64; 2]> {
        match self {
            GainSpec::Uniform(v) => vec![[*v; 2]; n],
            GainSpec::Rows(r) => r.clone(),
        }
    }

    /// `rows` as a spec: one number when every entry is the same, rows otherwise.
    pub fn from_rows(rows: &[[f64; 2]]) -> Self {
        match rows.first() {
            Some(&[v, _]) if rows.iter().all(|r| r[0] == v && r[1] == v) => GainSpec::Uniform(v),
            _ => GainSpec::Rows(rows.to_vec()),
        }
    }
}

impl From<f64> for GainSpec {
    fn from(v: f64) -> Self {
        GainSpec::Uniform(v)
    }
}

/// `[h]`: the plant's nonlinear term, tagged by `model`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "kebab-case", deny_unknown_fields)]
pub enum HSpec {
    /// `h = 0`.
    #[default]
    None,
    /// [`SineViscous`](crate::model::SineViscous): `h = a sin(l κ) + μ κ̇`.
    SineViscous {
        /// `a`.
        a: f64,
        /// `μ`.
        mu: f64,
    },
    /// [`Gravity`](crate::model::Gravity): `h_θi = g sin θ_i`.
    Gravity {
        /// `g`.
        g: f64,
    },
}

/// `[excitation]`: the test torque of an identification experiment
/// ([`Excitation`]), added to the control law's output before
/// the torque limit and the hold. Every torque component gets its own phase (chirp) or bit
/// sequence (PRBS) drawn from `seed`. A loop with an excitation is an experiment: `certify`
/// does not certify it (see [`LoopCertifier`](crate::stability::LoopCertifier)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExcitationSpec {
    /// `chirp` or `prbs`.
    pub signal: Signal,
    /// Amplitude, N·m, > 0.
    pub amplitude: f64,
    /// `[f0, f1]`, Hz, `0 ≤ f0 < f1`: the chirp's sweep; the PRBS's bit rate `2·f1`.
    pub band: [f64; 2],
    /// Seed of the per-component phases or bit sequences (default 0).
    #[serde(default)]
    pub seed: u64,
    /// The chirp's sweep duration, s (default `t_end`: one sweep over the run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<f64>,
}

/// `excitation.signal`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Signal {
    /// A linear frequency sweep from `band[0]` to `band[1]` Hz, repeated every `sweep` s.
    Chirp,
    /// A pseudo-random binary sequence `±amplitude`, one bit every `1/(2·band[1])` s.
    Prbs,
}

impl ExcitationSpec {
    /// The test signal for a run ending at `t_end` (the chirp's default sweep), unchecked
    /// ([`Excitation::validate`] checks it).
    pub fn excitation(&self, t_end: f64) -> Excitation {
        let ExcitationSpec { amplitude, band, seed, sweep, .. } = *self;
        match self.signal {
            Signal::Chirp => Excitation::Chirp { amplitude, band, sweep: sweep.unwrap_or(t_end), seed },
            Signal::Prbs => Excitation::Prbs { amplitude, band, seed },
        }
    }
}

/// `[uncertainty]`: the bound the certificates assume (see
/// [`LoopUncertainty`](crate::stability::LoopUncertainty)). `class`, `eta1` and `eta2` go
/// together; without them the h-model's own bound is used. `eta0` bounds
/// `‖h(κ_d, 0) − h_model(κ_d, 0)‖` (default 0); `scale` multiplies the effective `η0, η1, η2`
/// (default 1). `inertia`, `damping`, `elastic`, `stiffness` and `length` are intervals
/// `[lo, hi]` on the plant parameters of every segment, each segment varying independently
/// within them ([`ParameterBox`](crate::model::ParameterBox)); `[plant]` and `[[segment]]`
/// keep the nominal values, which must lie inside.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UncertaintySpec {
    /// `both` or `sum`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class: Option<UncertaintyClass>,
    /// `η1`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta1: Option<f64>,
    /// `η2`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta2: Option<f64>,
    /// `η0`, the bound on the value of h at the target relative to the model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta0: Option<f64>,
    /// The factor on the effective `η0, η1, η2`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    /// `[lo, hi]` on `I_p` of every segment ([`ParameterBox`](crate::model::ParameterBox)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia: Option<[f64; 2]>,
    /// `[lo, hi]` on `b`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping: Option<[f64; 2]>,
    /// `[lo, hi]` on `c`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub elastic: Option<[f64; 2]>,
    /// `[lo, hi]` on `EI`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stiffness: Option<[f64; 2]>,
    /// `[lo, hi]` on `l`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<[f64; 2]>,
}

/// `integrator.method`: every shipped integrator, by its
/// [`Integrator::name`](crate::integrate::Integrator::name).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IntegratorKind {
    /// [`ExplicitRk::dopri5`](crate::integrate::ExplicitRk::dopri5).
    Dopri5,
    /// [`ExplicitRk::dop853`](crate::integrate::ExplicitRk::dop853).
    Dop853,
    /// [`ExplicitRk::rk4`](crate::integrate::ExplicitRk::rk4).
    Rk4,
    /// [`ExplicitRk::dopri5_fixed`](crate::integrate::ExplicitRk::dopri5_fixed).
    Dopri5Fixed,
    /// [`ExplicitRk::dop853_fixed`](crate::integrate::ExplicitRk::dop853_fixed).
    Dop853Fixed,
    /// [`SemiImplicitEuler`](crate::integrate::SemiImplicitEuler).
    SemiImplicitEuler,
    /// [`Sdirk4::new`](crate::integrate::Sdirk4::new).
    Sdirk4,
    /// [`Sdirk4::fixed`](crate::integrate::Sdirk4::fixed).
    Sdirk4Fixed,
    /// [`OdeSolversDopri5`](crate::integrate::OdeSolversDopri5).
    AdapterDopri5,
    /// [`Exponential::new`](crate::integrate::Exponential::new).
    Exponential,
}

impl IntegratorKind {
    /// Every method, in documentation order.
    pub const ALL: [IntegratorKind; 10] = [
        IntegratorKind::Dopri5,
        IntegratorKind::Dop853,
        IntegratorKind::Rk4,
        IntegratorKind::Dopri5Fixed,
        IntegratorKind::Dop853Fixed,
        IntegratorKind::SemiImplicitEuler,
        IntegratorKind::Sdirk4,
        IntegratorKind::Sdirk4Fixed,
        IntegratorKind::AdapterDopri5,
        IntegratorKind::Exponential,
    ];

    /// `true` for methods that take `dt` rather than tolerances.
    pub fn is_fixed_step(self) -> bool {
        matches!(
            self,
            IntegratorKind::Rk4
                | IntegratorKind::Dopri5Fixed
                | IntegratorKind::Dop853Fixed
                | IntegratorKind::SemiImplicitEuler
                | IntegratorKind::Sdirk4Fixed
        )
    }
}

/// `[integrator]`. Written out with only the keys its method uses (`rtol`, `atol` for an
/// adaptive method, `dt` for a fixed-step one); read with every key optional.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IntegratorSpec {
    /// The method.
    pub method: IntegratorKind,
    /// Relative tolerance (adaptive methods).
    pub rtol: f64,
    /// Absolute tolerance (adaptive methods).
    pub atol: f64,
    /// Step (fixed-step methods).
    pub dt: f64,
}

impl Default for IntegratorSpec {
    fn default() -> Self {
        let tolerance = Tolerance::DEFAULT;
        IntegratorSpec { method: IntegratorKind::Dopri5, rtol: tolerance.rtol(), atol: tolerance.atol(), dt: 1e-3 }
    }
}

impl Serialize for IntegratorSpec {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let fixed = self.method.is_fixed_step();
        let mut table = serializer.serialize_struct("IntegratorSpec", if fixed { 2 } else { 3 })?;
        table.serialize_field("method", &self.method)?;
        if fixed {
            table.serialize_field("dt", &self.dt)?;
        } else {
            table.serialize_field("rtol", &self.rtol)?;
            table.serialize_field("atol", &self.atol)?;
        }
        table.end()
    }
}
