//! Scenario files: one serde model of a closed-loop run, readable from TOML and JSON
//! (feature `scenario-files`), with the paper's scenarios built in.
//!
//! ```toml
//! segments = 2            # N
//! t_end = 10.0            # s
//! output_dt = 0.01        # s; samples at 0, dt, 2dt, ... up to and including t_end
//! [plant]                 # every segment; defaults = the documented default plant
//! inertia = 0.05          # I_p
//! damping = 0.5           # b
//! elastic = 0.8           # c
//! stiffness = 2.0         # EI
//! length = 0.5            # l
//! [target]
//! kappa = [[-0.2244, -0.1309], [-0.2244, -0.1309]]   # [theta, q] per segment
//! [initial]               # optional; default: vertical and at rest
//! kappa = [[0.0, 0.0], [0.0, 0.0]]
//! dkappa = [[0.0, 0.0], [0.0, 0.0]]
//! [controller]
//! law = "pd-feedforward"  # or "pd" (eq. 15 literally)
//! feedforward = "model"   # tau_d from eq. 11 with the plant's h; "linear" = EI* kappa_d / c*
//! k1 = 20.0
//! k2 = 8.0
//! [h]                     # the plant's nonlinear term; default model = "none"
//! model = "sine-viscous"  # h = a*sin(length*kappa) + mu*dkappa, per component
//! a = -0.3
//! mu = -0.1
//! [uncertainty]           # optional: bound for certify; default = the h-model's own report
//! class = "both"          # or "sum"
//! eta1 = 1.0
//! eta2 = 0.3
//! [integrator]
//! method = "dopri5"       # every shipped integrator, by name
//! rtol = 1e-8
//! atol = 1e-10
//! dt = 1e-3               # fixed-step methods
//! ```
//!
//! Keys beyond this contract: `controller.torque_limit` (saturation, [`Saturated`]),
//! `controller.sample_period` (zero-order hold, [`Sampled`]), `h.g` for `model = "gravity"`
//! ([`Gravity`]). Unknown keys are rejected by name.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::control::{Controller, Pd, PdFeedforward, Sampled, Saturated};
use crate::error::Error;
use crate::integrate::{ExplicitRk, Integrator, OdeSolversDopri5, Sdirk4, SemiImplicitEuler};
use crate::model::{
    Arm, ArmState, Gravity, HModel, NoH, Segment, SegmentParams, SineViscous, UncertaintyBound, UncertaintyClass,
};
use crate::paper::{KappaQ, PaperScenario};
use crate::sim::{Simulation, Trajectory};

/// Sampling period of the `platform` built-in's controller, s (500 Hz, as the emulated rig).
pub const PLATFORM_SAMPLE_PERIOD: f64 = 0.002;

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
    /// Parameters shared by every segment.
    #[serde(default)]
    pub plant: PlantSpec,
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
}

fn default_output_dt() -> f64 {
    0.01
}

/// `[plant]`: the segment parameters of eq. (2), the same for every segment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantSpec {
    /// `I_p`.
    pub inertia: f64,
    /// `b`.
    pub damping: f64,
    /// `c`.
    pub elastic: f64,
    /// `EI`.
    pub stiffness: f64,
    /// `l`.
    pub length: f64,
}

impl Default for PlantSpec {
    fn default() -> Self {
        let p = SegmentParams::default();
        PlantSpec {
            inertia: p.inertia_density,
            damping: p.damping,
            elastic: p.elastic,
            stiffness: p.stiffness,
            length: p.length,
        }
    }
}

/// `[target]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    /// `[κ_θd, κ_qd]` per segment, 1/m.
    #[serde(deserialize_with = "rows::target_kappa")]
    pub kappa: Vec<[f64; 2]>,
}

/// `[initial]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSpec {
    /// `[κ_θ, κ_q]` per segment; zero when absent.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "rows::initial_kappa")]
    pub kappa: Option<Vec<[f64; 2]>>,
    /// `[κ̇_θ, κ̇_q]` per segment; zero when absent.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "rows::initial_dkappa")]
    pub dkappa: Option<Vec<[f64; 2]>>,
}

/// Strict readers for the `[theta, q]` rows of `target.kappa`, `initial.kappa` and
/// `initial.dkappa`. A plain `[f64; 2]` lets TOML drop the entries after the second one
/// without a word, and gives JSON a message without the key; these readers count every
/// entry of a row and name the key and the row (`target.kappa[0]`) when a row is not
/// exactly two numbers.
mod rows {
    use std::fmt;

    use serde::Deserializer;
    use serde::de::{DeserializeSeed, Error, IgnoredAny, SeqAccess, Visitor};

    pub(super) fn target_kappa<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[f64; 2]>, D::Error> {
        d.deserialize_seq(Rows("target.kappa"))
    }

    pub(super) fn initial_kappa<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<[f64; 2]>>, D::Error> {
        d.deserialize_option(Optional(Rows("initial.kappa")))
    }

    pub(super) fn initial_dkappa<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<[f64; 2]>>, D::Error> {
        d.deserialize_option(Optional(Rows("initial.dkappa")))
    }

    /// `null` (JSON) or the rows.
    struct Optional(Rows);

    impl<'de> Visitor<'de> for Optional {
        type Value = Option<Vec<[f64; 2]>>;

        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            self.0.expecting(f)
        }

        fn visit_none<E: Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }

        fn visit_unit<E: Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }

        fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
            d.deserialize_seq(self.0).map(Some)
        }
    }

    /// The array of rows under `self.0`.
    struct Rows(&'static str);

    impl<'de> Visitor<'de> for Rows {
        type Value = Vec<[f64; 2]>;

        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            write!(f, "{} to be an array of [theta, q] rows", self.0)
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
            let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(4096));
            while let Some(row) = seq.next_element_seed(Row { key: self.0, index: out.len() })? {
                out.push(row);
            }
            Ok(out)
        }
    }

    /// Row `index` of `key`: exactly two numbers.
    struct Row {
        key: &'static str,
        index: usize,
    }

    impl<'de> DeserializeSeed<'de> for Row {
        type Value = [f64; 2];

        fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
            d.deserialize_seq(self)
        }
    }

    impl<'de> Visitor<'de> for Row {
        type Value = [f64; 2];

        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            write!(f, "{}[{}] to be a row of 2 numbers [theta, q]", self.key, self.index)
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
            let (key, i) = (self.key, self.index);
            let mut row = [0.0; 2];
            let mut found = 0;
            for (c, slot) in row.iter_mut().enumerate() {
                match seq.next_element::<f64>() {
                    Ok(Some(v)) => *slot = v,
                    Ok(None) => break,
                    Err(e) => return Err(A::Error::custom(format_args!("{key}[{i}][{c}]: {e}"))),
                }
                found += 1;
            }
            if found == 2 {
                // Count (without reading) whatever follows, so the message says how many.
                while seq.next_element::<IgnoredAny>()?.is_some() {
                    found += 1;
                }
            }
            if found != 2 {
                return Err(A::Error::custom(format_args!("{key}[{i}]: expected 2 numbers [theta, q], found {found}")));
            }
            Ok(row)
        }
    }
}

/// `controller.law`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Law {
    /// `τ = τ_d − K1 e − K2 ė` ([`PdFeedforward`]).
    PdFeedforward,
    /// `τ = −K1 e − K2 ė`, eq. (15) literally ([`Pd`]).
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
    /// `k1` (`K1 = k1·I`).
    pub k1: f64,
    /// `k2` (`K2 = k2·I`).
    pub k2: f64,
    /// Torque saturation per component, N·m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_limit: Option<f64>,
    /// Sampling period of a digital controller with zero-order hold, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_period: Option<f64>,
}

/// `[h]`: the plant's nonlinear term, tagged by `model`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "kebab-case", deny_unknown_fields)]
pub enum HSpec {
    /// `h = 0`.
    #[default]
    None,
    /// [`SineViscous`]: `h = a sin(l κ) + μ κ̇`.
    SineViscous {
        /// `a`.
        a: f64,
        /// `μ`.
        mu: f64,
    },
    /// [`Gravity`]: `h_θi = g sin θ_i`.
    Gravity {
        /// `g`.
        g: f64,
    },
}

/// `[uncertainty]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UncertaintySpec {
    /// `both` or `sum`.
    pub class: UncertaintyClass,
    /// `η1`.
    pub eta1: f64,
    /// `η2`.
    pub eta2: f64,
}

/// `integrator.method`: every shipped integrator, by its [`Integrator::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// [`ExplicitRk::dopri5`].
    Dopri5,
    /// [`ExplicitRk::dop853`].
    Dop853,
    /// [`ExplicitRk::rk4`].
    Rk4,
    /// [`ExplicitRk::dopri5_fixed`].
    Dopri5Fixed,
    /// [`ExplicitRk::dop853_fixed`].
    Dop853Fixed,
    /// [`SemiImplicitEuler`].
    SemiImplicitEuler,
    /// [`Sdirk4::new`].
    Sdirk4,
    /// [`Sdirk4::fixed`].
    Sdirk4Fixed,
    /// [`OdeSolversDopri5`].
    AdapterDopri5,
}

impl Method {
    /// Every method, in documentation order.
    pub const ALL: [Method; 9] = [
        Method::Dopri5,
        Method::Dop853,
        Method::Rk4,
        Method::Dopri5Fixed,
        Method::Dop853Fixed,
        Method::SemiImplicitEuler,
        Method::Sdirk4,
        Method::Sdirk4Fixed,
        Method::AdapterDopri5,
    ];

    /// `true` for methods that take `dt` rather than tolerances.
    pub fn is_fixed_step(self) -> bool {
        matches!(
            self,
            Method::Rk4 | Method::Dopri5Fixed | Method::Dop853Fixed | Method::SemiImplicitEuler | Method::Sdirk4Fixed
        )
    }
}

/// `[integrator]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IntegratorSpec {
    /// The method.
    pub method: Method,
    /// Relative tolerance (adaptive methods).
    pub rtol: f64,
    /// Absolute tolerance (adaptive methods).
    pub atol: f64,
    /// Step (fixed-step methods).
    pub dt: f64,
}

impl Default for IntegratorSpec {
    fn default() -> Self {
        IntegratorSpec { method: Method::Dopri5, rtol: 1e-8, atol: 1e-10, dt: 1e-3 }
    }
}

/// A scenario input that is out of range: `key` is the file's key path
/// (`plant.inertia`, `target.kappa[1][0]`), `message` says what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct ScenarioError {
    /// Key path in the scenario file.
    pub key: String,
    /// What is wrong, with the bad value.
    pub message: String,
}

impl ScenarioError {
    fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        ScenarioError { key: key.into(), message: message.into() }
    }

    /// Re-labels a core error with the scenario key it came from.
    fn from_core(section: &str, err: Error) -> Self {
        match err {
            Error::InvalidParameter { field, value, reason } => {
                ScenarioError::new(scenario_key(section, &field), format!("{reason} (got {value})"))
            }
            Error::DimensionMismatch { field, expected, found } => ScenarioError::new(
                scenario_key(section, &field),
                format!("has {found} entries, expected {expected} (one per segment)"),
            ),
            other => ScenarioError::new(section, other.to_string()),
        }
    }
}

/// Maps a core field name to the scenario key that holds it.
fn scenario_key(section: &str, field: &str) -> String {
    let leaf = match field {
        "inertia_density" => "inertia",
        "output_interval" => return "output_dt".into(),
        "t_end" => return "t_end".into(),
        "limit" => "torque_limit",
        "period" => "sample_period",
        other => other,
    };
    if section.is_empty() { leaf.into() } else { format!("{section}.{leaf}") }
}

/// Everything a run needs, validated and built from a [`Scenario`].
pub struct Prepared {
    /// The arm.
    pub arm: Arm,
    /// The plant's h.
    pub h: Box<dyn HModel>,
    /// The controller.
    pub controller: Box<dyn Controller>,
    /// The integrator.
    pub integrator: Box<dyn Integrator>,
    /// Initial state.
    pub initial: ArmState,
    /// Target `κ_d` per segment.
    pub target: Vec<Vector2<f64>>,
    /// The bound a stability check should assume.
    pub uncertainty: UncertaintyBound,
    /// End time.
    pub t_end: f64,
    /// Output spacing.
    pub output_dt: f64,
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prepared")
            .field("arm", &self.arm)
            .field("integrator", &self.integrator.name())
            .field("t_end", &self.t_end)
            .finish_non_exhaustive()
    }
}

fn per_segment(key: &str, n: usize, rows: &[[f64; 2]]) -> Result<Vec<Vector2<f64>>, ScenarioError> {
    if rows.len() != n {
        return Err(ScenarioError::new(key, format!("has {} entries, expected {n} (one per segment)", rows.len())));
    }
    rows.iter()
        .enumerate()
        .map(|(i, r)| {
            for (c, v) in r.iter().enumerate() {
                if !v.is_finite() {
                    return Err(ScenarioError::new(format!("{key}[{i}][{c}]"), format!("must be finite (got {v})")));
                }
            }
            Ok(Vector2::new(r[0], r[1]))
        })
        .collect()
}

impl Scenario {
    /// Validates every field and builds the run. Checks run in file order, so the first
    /// error reported is the first bad key.
    ///
    /// # Errors
    /// [`ScenarioError`] naming the key and the bad value.
    pub fn prepare(&self) -> Result<Prepared, ScenarioError> {
        let n = self.segments;
        if n == 0 || n > MAX_SEGMENTS {
            return Err(ScenarioError::new("segments", format!("must be between 1 and {MAX_SEGMENTS} (got {n})")));
        }
        if !(self.t_end.is_finite() && self.t_end > 0.0) {
            return Err(ScenarioError::new("t_end", format!("must be finite and > 0 (got {})", self.t_end)));
        }
        if !(self.output_dt.is_finite() && self.output_dt > 0.0) {
            return Err(ScenarioError::new("output_dt", format!("must be finite and > 0 (got {})", self.output_dt)));
        }
        if self.t_end / self.output_dt > crate::sim::MAX_SAMPLES {
            return Err(ScenarioError::new(
                "output_dt",
                format!(
                    "gives more than {:e} samples over t_end = {} (got {})",
                    crate::sim::MAX_SAMPLES,
                    self.t_end,
                    self.output_dt
                ),
            ));
        }
        let p = self.plant;
        let segment = Segment::new(SegmentParams {
            inertia_density: p.inertia,
            damping: p.damping,
            elastic: p.elastic,
            stiffness: p.stiffness,
            length: p.length,
        })
        .map_err(|e| ScenarioError::from_core("plant", e))?;
        if self.controller.law == Law::PdFeedforward && segment.input_gain() == 0.0 {
            // Found by the controller, but the culprit is the plant: with c* = 0 no torque
            // reaches the curvature, so no feedforward torque can hold a target.
            return Err(ScenarioError::new(
                "plant.elastic",
                format!(
                    "gives c* = 0: the segments cannot be actuated, so law = \"pd-feedforward\" has no torque \
                     to hold the target; use elastic > 0 (got {})",
                    p.elastic
                ),
            ));
        }
        let arm = Arm::uniform(n, segment).map_err(|e| ScenarioError::from_core("segments", e))?;
        let target = per_segment("target.kappa", n, &self.target.kappa)?;
        let initial = match &self.initial {
            None => ArmState::at_rest(n),
            Some(init) => {
                let zeros = vec![[0.0; 2]; n];
                let kappa = per_segment("initial.kappa", n, init.kappa.as_deref().unwrap_or(&zeros))?;
                let dkappa = per_segment("initial.dkappa", n, init.dkappa.as_deref().unwrap_or(&zeros))?;
                ArmState::new(&kappa, &dkappa).map_err(|e| ScenarioError::from_core("initial", e))?
            }
        };
        let h: Box<dyn HModel> = match self.h {
            HSpec::None => Box::new(NoH),
            HSpec::SineViscous { a, mu } => {
                Box::new(SineViscous::new(a, mu).map_err(|e| ScenarioError::from_core("h", e))?)
            }
            HSpec::Gravity { g } => Box::new(Gravity::new(g).map_err(|e| ScenarioError::from_core("h", e))?),
        };
        let controller = self.build_controller(&arm, &target, &*h)?;
        let uncertainty = match self.uncertainty {
            None => h.bound(&arm),
            Some(u) => UncertaintyBound::new(u.class, u.eta1, u.eta2)
                .map_err(|e| ScenarioError::from_core("uncertainty", e))?,
        };
        if let Some(period) = self.controller.sample_period.filter(|p| *p > 0.0) {
            if self.t_end / period > crate::sim::MAX_SAMPLES {
                return Err(ScenarioError::new(
                    "controller.sample_period",
                    format!(
                        "gives more than {:e} samples over t_end = {} (got {period})",
                        crate::sim::MAX_SAMPLES,
                        self.t_end
                    ),
                ));
            }
        }
        let integrator = self.build_integrator()?;
        Ok(Prepared {
            arm,
            h,
            controller,
            integrator,
            initial,
            target,
            uncertainty,
            t_end: self.t_end,
            output_dt: self.output_dt,
        })
    }

    fn build_controller(
        &self,
        arm: &Arm,
        target: &[Vector2<f64>],
        h: &dyn HModel,
    ) -> Result<Box<dyn Controller>, ScenarioError> {
        let c = &self.controller;
        let core = |e| ScenarioError::from_core("controller", e);
        let law: Box<dyn Controller> = match (c.law, c.feedforward) {
            (Law::Pd, Some(_)) => {
                return Err(ScenarioError::new(
                    "controller.feedforward",
                    "is not used by law = \"pd\"; remove it or use law = \"pd-feedforward\"",
                ));
            }
            (Law::Pd, None) => Box::new(Pd::new(c.k1, c.k2, target).map_err(core)?),
            (Law::PdFeedforward, None | Some(Feedforward::Model)) => {
                Box::new(PdFeedforward::new(arm, c.k1, c.k2, target, h).map_err(core)?)
            }
            (Law::PdFeedforward, Some(Feedforward::Linear)) => {
                Box::new(PdFeedforward::linear(arm, c.k1, c.k2, target).map_err(core)?)
            }
        };
        let law: Box<dyn Controller> = match c.torque_limit {
            Some(limit) => Box::new(Saturated::new(law, limit).map_err(core)?),
            None => law,
        };
        Ok(match c.sample_period {
            Some(period) => Box::new(Sampled::new(law, period).map_err(core)?),
            None => law,
        })
    }

    fn build_integrator(&self) -> Result<Box<dyn Integrator>, ScenarioError> {
        let s = self.integrator;
        let core = |e| ScenarioError::from_core("integrator", e);
        if s.method.is_fixed_step() && s.dt.is_finite() && s.dt > 0.0 && self.t_end / s.dt > MAX_FIXED_STEPS {
            return Err(ScenarioError::new(
                "integrator.dt",
                format!("gives more than {MAX_FIXED_STEPS:e} steps over t_end = {} (got {})", self.t_end, s.dt),
            ));
        }
        Ok(match s.method {
            Method::Dopri5 => Box::new(ExplicitRk::dopri5(s.rtol, s.atol).map_err(core)?),
            Method::Dop853 => Box::new(ExplicitRk::dop853(s.rtol, s.atol).map_err(core)?),
            Method::Rk4 => Box::new(ExplicitRk::rk4(s.dt).map_err(core)?),
            Method::Dopri5Fixed => Box::new(ExplicitRk::dopri5_fixed(s.dt).map_err(core)?),
            Method::Dop853Fixed => Box::new(ExplicitRk::dop853_fixed(s.dt).map_err(core)?),
            Method::SemiImplicitEuler => Box::new(SemiImplicitEuler::new(s.dt).map_err(core)?),
            Method::Sdirk4 => Box::new(Sdirk4::new(s.rtol, s.atol).map_err(core)?),
            Method::Sdirk4Fixed => Box::new(Sdirk4::fixed(s.dt).map_err(core)?),
            Method::AdapterDopri5 => Box::new(OdeSolversDopri5::new(s.rtol, s.atol).map_err(core)?),
        })
    }

    /// Validates and runs the scenario.
    ///
    /// # Errors
    /// [`RunError::Invalid`] for a bad input, [`RunError::Failed`] when the run fails
    /// part-way (it carries the samples recorded up to then).
    pub fn run(&self) -> Result<Trajectory, RunError> {
        let mut p = self.prepare().map_err(RunError::Invalid)?;
        Simulation::new(&p.arm, &*p.h, &mut *p.controller)
            .boxed_integrator(p.integrator)
            .time_span(0.0, p.t_end)
            .output_interval(p.output_dt)
            .initial_state(p.initial.clone())
            .run()
            .map_err(|e| match e {
                e @ Error::Diverged { .. } => RunError::Failed(e),
                other => RunError::Invalid(ScenarioError::from_core("", other)),
            })
    }

    /// The names of the built-in scenarios.
    pub const BUILT_IN: [&'static str; 6] = ["fig5", "fig5-caption", "fig6", "fig6-caption", "platform", "fig5-bench"];

    /// A built-in scenario by name (see [`Scenario::BUILT_IN`]).
    ///
    /// - `fig5`, `fig5-caption`: Fig. 5, both segments to `(−π/14, −π/24)` (the text) or
    ///   `(−π/14, −π/64)` (the caption), `k1 = 20`, `k2 = 8`, feedforward, `h = 0`;
    /// - `fig6`, `fig6-caption`: Fig. 6, segment 2 to `(+π/14, …)`;
    /// - `platform`: Section VI, segment 3 of a 3-segment arm to `(−1.2, 1.8)` 1/m over 4 s,
    ///   the others held straight, with the platform's digital controller period (the
    ///   sensor, filter and motor models of [`crate::platform`] are not part of a scenario);
    /// - `fig5-bench`: the benchmark problem, `h = SineViscous(−0.3, −0.1)`, linear
    ///   feedforward.
    pub fn built_in(name: &str) -> Option<Scenario> {
        // The paper's set-ups live in one place, `crate::paper`; these are their file form.
        let paper = match name {
            "fig5" | "fig5-bench" => PaperScenario::fig5(KappaQ::Text),
            "fig5-caption" => PaperScenario::fig5(KappaQ::Caption),
            "fig6" => PaperScenario::fig6(KappaQ::Text),
            "fig6-caption" => PaperScenario::fig6(KappaQ::Caption),
            "platform" => PaperScenario::platform(),
            _ => return None,
        };
        // The paper's set-ups are valid by construction (tests/figures.rs builds each).
        let mut s = Scenario::from(&paper.ok()?);
        match name {
            "platform" => s.controller.sample_period = Some(PLATFORM_SAMPLE_PERIOD),
            "fig5-bench" => {
                s.h = HSpec::SineViscous { a: -0.3, mu: -0.1 };
                s.controller.feedforward = Some(Feedforward::Linear);
            }
            _ => {}
        }
        Some(s)
    }
}

impl From<&PaperScenario> for Scenario {
    /// The file form of one of the paper's runs: PD with feedforward from the plant's
    /// model (`h = 0`), the crate's default integrator and 0.01 s output.
    fn from(p: &PaperScenario) -> Self {
        let seg = p.arm().segments()[0].params();
        let (k1, k2) = p.gains();
        let pair = |v: Vector2<f64>| [v.x, v.y];
        let initial = p.initial();
        let n = p.arm().n_segments();
        let at_rest = initial.as_slice().iter().all(|v| *v == 0.0);
        Scenario {
            segments: n,
            t_end: p.t_end(),
            output_dt: default_output_dt(),
            plant: PlantSpec {
                inertia: seg.inertia_density,
                damping: seg.damping,
                elastic: seg.elastic,
                stiffness: seg.stiffness,
                length: seg.length,
            },
            target: TargetSpec { kappa: p.target().iter().copied().map(pair).collect() },
            initial: (!at_rest).then(|| InitialSpec {
                kappa: Some((0..n).map(|i| pair(initial.kappa(i))).collect()),
                dkappa: Some((0..n).map(|i| pair(initial.dkappa(i))).collect()),
            }),
            controller: ControllerSpec {
                law: Law::PdFeedforward,
                feedforward: Some(Feedforward::Model),
                k1,
                k2,
                torque_limit: None,
                sample_period: None,
            },
            h: HSpec::None,
            uncertainty: None,
            integrator: IntegratorSpec::default(),
        }
    }
}

/// Why [`Scenario::run`] did not return a trajectory.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunError {
    /// A bad input.
    #[error(transparent)]
    Invalid(ScenarioError),
    /// The run failed part-way: an [`Error::Diverged`] with the samples up to then.
    #[error(transparent)]
    Failed(Error),
}

#[cfg(feature = "scenario-files")]
mod files {
    use super::Scenario;

    /// Where a scenario text could not be read, with a 1-based line for TOML.
    #[derive(Debug, Clone, PartialEq, thiserror::Error)]
    #[error("{}{message}", line.map(|l| format!("line {l}: ")).unwrap_or_default())]
    pub struct ParseError {
        /// Line of the error (TOML, and JSON where serde_json reports one).
        pub line: Option<usize>,
        /// What is wrong, naming the key where known.
        pub message: String,
    }

    /// The format of a scenario text.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Format {
        /// TOML.
        Toml,
        /// JSON.
        Json,
    }

    impl Format {
        /// By file extension (`.toml`, `.json`), else by content: JSON starts with `{`.
        pub fn detect(path: Option<&std::path::Path>, text: &str) -> Format {
            match path.and_then(|p| p.extension()).and_then(|e| e.to_str()) {
                Some("json") => Format::Json,
                Some("toml") => Format::Toml,
                _ if text.trim_start().starts_with('{') => Format::Json,
                _ => Format::Toml,
            }
        }
    }

    impl Scenario {
        /// Parses a scenario from TOML or JSON text. Unknown keys, wrong types and missing
        /// keys are errors; values are checked later by [`Scenario::prepare`].
        ///
        /// # Errors
        /// [`ParseError`] with the line (TOML) and the message.
        pub fn parse(text: &str, format: Format) -> Result<Scenario, ParseError> {
            if text.trim().is_empty() {
                return Err(ParseError { line: None, message: "the scenario is empty".into() });
            }
            match format {
                Format::Toml => toml::from_str(text).map_err(|e| {
                    let start = e.span().map(|s| s.start.min(text.len()));
                    let line = start.map(|s| text[..s].matches('\n').count() + 1);
                    let message = e.message().trim().to_owned();
                    let message = match line.and_then(|l| toml_key_at(text, l)) {
                        // The row readers name the key (and the row) themselves.
                        Some(key) if !message.starts_with(&key) => format!("{key}: {message}"),
                        _ => message,
                    };
                    ParseError { line, message }
                }),
                Format::Json => serde_json::from_str(text).map_err(|e| ParseError {
                    line: (e.line() > 0).then_some(e.line()),
                    message: e.to_string().split(" at line ").next().unwrap_or_default().to_owned(),
                }),
            }
        }

        /// The scenario as TOML: a template to edit, and read back bit for bit.
        pub fn to_toml(&self) -> String {
            // Serialising plain data with finite floats cannot fail.
            toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise: {e}\n"))
        }

        /// The scenario as JSON.
        pub fn to_json(&self) -> String {
            serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
        }
    }

    /// The key path (`table.key`) set on 1-based `line` of TOML `text`, if that line sets one.
    fn toml_key_at(text: &str, line: usize) -> Option<String> {
        let mut table = String::new();
        for (i, raw) in text.lines().enumerate() {
            let l = raw.trim();
            if let Some(name) = l.strip_prefix('[').and_then(|l| l.split(']').next()) {
                table = name.trim().to_owned();
            } else if i + 1 == line {
                let (k, _) = l.split_once('=')?;
                let k = k.trim().trim_matches('"');
                return Some(if table.is_empty() { k.to_owned() } else { format!("{table}.{k}") });
            }
            if i + 1 >= line {
                break;
            }
        }
        None
    }

    /// The 1-based line in TOML `text` where `key` (a path such as `plant.inertia` or
    /// `target.kappa[1][0]`) is set, if it can be found.
    pub fn toml_line_of(text: &str, key: &str) -> Option<usize> {
        let path = key.split('[').next().unwrap_or(key);
        let (table, leaf) = match path.rsplit_once('.') {
            Some((t, l)) => (t, l),
            None => ("", path),
        };
        let mut current = String::new();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if let Some(name) = line.strip_prefix('[').and_then(|l| l.split(']').next()) {
                current = name.trim().to_owned();
                continue;
            }
            let Some((k, _)) = line.split_once('=') else { continue };
            let k = k.trim().trim_matches('"');
            let full = if current.is_empty() { k.to_owned() } else { format!("{current}.{k}") };
            if (current == table && k == leaf) || full == path {
                return Some(i + 1);
            }
        }
        None
    }
}

#[cfg(feature = "scenario-files")]
pub use files::{Format, ParseError, toml_line_of};
