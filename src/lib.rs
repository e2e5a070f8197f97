//! # flexarm
//!
//! Simulate, control and certify hyper-redundant continuum arms: long, flexible,
//! cable-driven manipulators made of `N` segments, after Ivanescu, Popescu, Popescu &
//! Popescu, *Flexible Arm Manipulator Control for Industrial Tasks* (equation numbers below
//! are the paper's).
//!
//! ## The model in one page
//!
//! Each segment `i = 1..N` of length `l` has a 2-vector state, the curvature at its terminal
//! point `κ_i = (κ_θi, κ_qi)` (bending-angle and azimuth curvature, eq. 6), constant along
//! the segment (lumped model). Its dynamics are (eq. 2)
//!
//! ```text
//! I_p κ̈_i + b κ̇_i + EI* κ_i − (2/l) h_i(κ, κ̇) = c* τ_i,   EI* = EI/l − (l/2)c,  c* = lc/EI
//! ```
//!
//! with cable torques `τ_i` (eq. 7) and an uncertain nonlinear term `h` (gravity,
//! friction) bounded as in eqs. (8)–(9). The PD boundary law (eq. 15) is
//! `τ = −K1 e − K2 ė`, `e = κ − κ_d`.
//!
//! | module | paper | what |
//! |---|---|---|
//! | [`model`] | eqs. 2–9 | [`Segment`](model::Segment), [`Arm`](model::Arm), h-models and their [`UncertaintyBound`](model::UncertaintyBound) |
//! | [`control`] | eqs. 10–15 | [`Controller`](control::Controller), [`Pd`](control::Pd), [`PdFeedforward`](control::PdFeedforward), [`Pid`](control::Pid), wrappers |
//! | [`integrate`] | — | [`Integrator`](integrate::Integrator) trait, RK engine, SDIRK, adapter |
//! | [`sim`] | Section V | [`Simulation`] builder and its [`Run`] |
//! | [`trajectory`] | — | [`Trajectory`], the recorded samples |
//! | [`csv`] | — | the trajectory and backbone CSV formats of the CLI and the examples |
//! | [`observe`] | — | [`Observer`](observe::Observer) hooks |
//! | [`kinematics`] | eq. 1, Figs. 2–3 | curvatures → 3D backbone [`Backbone`](kinematics::Backbone), tip pose and frame |
//! | [`paper`] | Sections V–VI | the paper's scenarios ([`PaperScenario`](paper::PaperScenario)), step-response metrics |
//! | [`platform`] | Section VI | emulated rig as a controller ([`Rig`](platform::Rig)): sensors, rate filter, ZOH, saturation, motor lag |
//! | `plots` | Figs. 5–9 | curvature, torque, backbone and tip-path figures, SVG and PNG (feature `plots`) |
//! | [`scenario`] | Sections V–VI | [`Scenario`](scenario::Scenario) files (TOML/JSON) and the paper's runs built in |
//! | [`stability`] | eqs. 16–34 | printed, corrected and tight Lyapunov certificates, adversarial h, gain map |
//! | [`report`] | eqs. 16–34 | the three checks as one serialisable document ([`CertifyReport`](report::CertifyReport)) |
//! | [`montecarlo`] | — | seeded Monte Carlo studies of a scenario, serial or parallel (feature `parallel`) |
//! | [`study`] | — | work items, shards (`K/N`, array-job schedulers), manifests, bit-exact merge and resume |
//! | [`identify`] | eq. 2 | coefficients, a simultaneous confidence box and an uncertainty bound from a measured run; chirp and PRBS excitation |
//!
//! ## Where the crate departs from the printed paper
//!
//! In short (each point is worked out in [theory §9](crate::theory#9-departures-from-the-printed-paper)):
//!
//! - **Uncertainty classes** (eqs. 8–9) are applied to `Δh = h(κ, κ̇) − h(κ_d, 0)`, and the
//!   crate supports the literal "both bounds" class and a Lipschitz "sum" class, because
//!   the literal bounds on `h` forbid gravity (see [`model::UncertaintyClass`]).
//! - **Control** (eq. 15): the theorem states the literal PD law but its proof uses
//!   `Δτ = τ − τ_d` with `τ_d` from eq. (11). Both are provided; the literal one converges
//!   to an offset equilibrium, which [`control::Pd::offset_equilibrium`] computes.
//! - **Parameters**: the paper never prints `I_p`, `b` or `l`; the crate's default plant
//!   is `EI = 2, c = 0.8, l = 0.5, I_p = 0.05, b = 0.5` ([`model::SegmentParams`]).
//! - **Gain conditions** (16)–(18) are inconsistent with their own proof and, as printed,
//!   hold for any gains; the [`stability`] module keeps them for comparison and adds
//!   corrected conditions and a tight, directly verified certificate.
//! - **Printed values**: the unit-of-measure typo `EI ≈ 2 Nm³` is read as N·m²; Figs. 5–6
//!   print `κ_qd = −π/64` in their captions but `−π/24` in the text, and both are
//!   available ([`paper::KappaQ`], the text's by default).
//! - **Kinematics**: the paper prints no map from curvatures to the backbone; the crate
//!   uses the constant-curvature one ([`kinematics`]).
//!
//! ## Quick start
//!
//! ```
//! use flexarm::prelude::*;
//!
//! let arm = Arm::paper(2)?; // two default segments
//! let target = [Vector2::new(-PI / 14.0, -PI / 24.0); 2]; // Fig. 5
//! let mut controller = PdFeedforward::linear(&arm, 20.0, 8.0, &target)?;
//! let trajectory = Simulation::new(&arm, &NoH, &mut controller)
//!     .integrator(ExplicitRk::dopri5(1e-8, 1e-10)?)
//!     .time_span(0.0, 10.0)
//!     .output_interval(0.01)
//!     .run()?
//!     .completed()?;
//! let last = trajectory.len() - 1;
//! assert!((trajectory.kappa(last, 1) - target[1]).norm() < 1e-6);
//! # Ok::<(), flexarm::Error>(())
//! ```
#![warn(missing_docs)]

pub mod control;
pub mod csv;
pub mod error;
pub mod identify;
pub mod integrate;
pub mod kinematics;
pub mod model;
pub mod montecarlo;
pub mod observe;
pub mod paper;
pub mod platform;
#[cfg(feature = "plots")]
pub mod plots;
pub mod report;
pub mod scenario;
pub mod sim;
pub mod stability;
pub mod study;
pub mod theory;
pub mod trajectory;

pub use error::{Error, FailureKind, IntegrationError, Result};
pub use sim::{ClosedLoop, Outcome, Run, Simulation};
pub use trajectory::Trajectory;

/// The names most programs need, in one import.
pub mod prelude {
    pub use crate::control::{Controller, Pd, PdFeedforward, Pid, Sampled, Saturated};
    pub use crate::error::{Error, Result};
    pub use crate::integrate::{ExplicitRk, Integrator, OdeSolversDopri5, Sdirk4, SemiImplicitEuler, Tolerance};
    pub use crate::kinematics::{Backbone, Pose};
    pub use crate::model::{
        Arm, ArmState, Gravity, HModel, HSum, NoH, RandomAdmissible, Segment, SegmentParams, SineViscous,
        UncertaintyBound, UncertaintyClass,
    };
    pub use crate::paper::{Fig5Bench, KappaQ, PaperScenario, StepMetrics};
    pub use crate::platform::{PlatformConfig, RateEstimator, Rig};
    pub use crate::sim::{Outcome, Simulation};
    pub use crate::stability::{Adversary, Certificate, Certifier, Method, PaperParameters};
    pub use crate::trajectory::Trajectory;
    pub use nalgebra::Vector2;
    pub use std::f64::consts::PI;
}
