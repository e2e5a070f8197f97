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
//! [[segment]]             # optional, per segment from the base: overrides [plant]
//! length = 0.6            # segment 0 (any of the five [plant] keys)
//! [[segment]]
//! stiffness = 1.5         # segment 1; later segments keep [plant]
//! [target]
//! kappa = [[-0.2244, -0.1309], [-0.2244, -0.1309]]   # [theta, q] per segment
//! [initial]               # optional; default: vertical and at rest
//! kappa = [[0.0, 0.0], [0.0, 0.0]]
//! dkappa = [[0.0, 0.0], [0.0, 0.0]]
//! [controller]
//! law = "pd-feedforward"  # or "pd" (eq. 15 literally)
//! feedforward = "model"   # tau_d from eq. 11 with the plant's h; "linear" = EI* kappa_d / c*
//! k1 = 20.0              # or one [theta, q] row per segment: [[20.0, 20.0], [15.0, 18.0]]
//! k2 = 8.0                # likewise
//! [h]                     # the plant's nonlinear term; default model = "none"
//! model = "sine-viscous"  # h = a*sin(length*kappa) + mu*dkappa, per component
//! a = -0.3
//! mu = -0.1
//! [uncertainty]           # optional: bound for certify; default = the h-model's own report
//! class = "both"          # or "sum"; class, eta1, eta2 go together
//! eta1 = 1.0
//! eta2 = 0.3
//! eta0 = 0.0              # bound on |h(kappa_d, 0) - h_model(kappa_d, 0)|
//! scale = 1.0             # multiplies the effective eta0, eta1, eta2
//! inertia = [0.04, 0.07]  # optional intervals [lo, hi] on the plant parameters of every
//! elastic = [0.64, 0.96]  # segment (also damping, stiffness, length): certify adds the
//! stiffness = [1.6, 2.4]  # robust certificate over the box; [plant] keeps the nominals
//! [integrator]
//! method = "dopri5"       # every shipped integrator, by name
//! rtol = 1e-8             # adaptive methods
//! atol = 1e-10
//! dt = 1e-3               # fixed-step methods
//! [excitation]            # optional: a test torque added to the law's output (experiments)
//! signal = "chirp"        # or "prbs" (+-amplitude, one bit every 1/(2 band[1]) s)
//! amplitude = 2.0         # N m
//! band = [0.2, 5.0]       # Hz
//! seed = 1                # per-component phases / bits
//! sweep = 10.0            # chirp only: sweep duration, s; default t_end
//! ```
//!
//! Keys beyond this contract: `controller.torque_limit` (saturation,
//! [`Saturated`](crate::control::Saturated)), `controller.sample_period` (zero-order hold,
//! [`Sampled`](crate::control::Sampled)), `h.g` for `model = "gravity"`
//! ([`Gravity`](crate::model::Gravity)). Unknown keys are rejected by name.
//!
//! Every error names the key that holds the bad value as a path into the file, indices
//! 0-based: `controller.k1`, `target.kappa[1][0]`, `segment[1].length`.
//!
//! The module is split by what a contributor changes: [`schema`](Scenario) (the file
//! format), `rows` (strict `[theta, q]` rows), `build` (validation and construction),
//! `builtin` (the paper's runs), `files` (TOML and JSON texts), and the studies of a
//! scenario: `design` (gains), `gain_map` (the checks over a gain grid).

mod build;
mod builtin;
mod design;
#[cfg(feature = "scenario-files")]
mod files;
mod gain_map;
mod identified;
mod rows;
mod schema;
#[cfg(feature = "scenario-files")]
mod source;

pub use build::{Prepared, ScenarioError};
pub use builtin::PLATFORM_SAMPLE_PERIOD;
#[cfg(feature = "scenario-files")]
pub use files::{Format, ParseError};
pub use schema::{
    ControllerSpec, ExcitationSpec, Feedforward, GainSpec, HSpec, InitialSpec, IntegratorKind, IntegratorSpec, Law,
    MAX_FIXED_STEPS, MAX_SEGMENTS, Scenario, SegmentSpec, Signal, TargetSpec, UncertaintySpec,
};
#[cfg(feature = "scenario-files")]
pub use source::{Source, SourceError};
