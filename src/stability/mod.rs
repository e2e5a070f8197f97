//! Lyapunov certificates for the PD loop of Theorem 1 (eqs. 16–34): the conditions as
//! printed, corrected ones re-derived from (27), and a tight quadratic certificate
//! ([theory §§4–5](crate::theory#4-the-lyapunov-argument)).
//!
//! # What is checked
//!
//! The error dynamics of every curvature component `k` of segment `i` (eq. 12 with
//! `Δτ = −K1 e − K2 ė`, the law the proof uses, i.e. [`PdFeedforward`]) are
//!
//! ```text
//! I_p ë + (b + c*K2) ė + (EI* + c*K1) e = (2/l) Δh,     Δh = h(κ, κ̇) − h(κ_d, 0),
//! ```
//!
//! with `Δh` in the class the h-model reports ([`UncertaintyBound`], stacked whole-arm
//! norms). A certificate is a quadratic `V = Σ_k x_kᵀ P_i x_k`, `x_k = (e_k, ė_k)`, and a
//! rate such that **every** admissible `Δh` gives `V(t) ≤ V(0) e^{−rate·t}` (with gains that
//! differ between a segment's components, one `P_k` per component instead).
//!
//! | check | V | status |
//! |---|---|---|
//! | [`Certifier::printed_at`], [`Certifier::printed`] | eq. (19) | conditions (16)–(18) as printed: **certify nothing** |
//! | [`Certifier::corrected_at`], [`Certifier::corrected`] | eq. (19) | re-derived from (27); sound, conservative |
//! | [`Certifier::tight`] | any `P ≻ 0` | S-procedure + KYP, verified; essentially tight |
//!
//! For the per-component classes ([`UncertaintyClass::ComponentSum`](crate::model::UncertaintyClass::ComponentSum),
//! [`UncertaintyClass::ComponentBoth`](crate::model::UncertaintyClass::ComponentBoth)) the
//! tight check uses the exact per-component worst case (the `component` module); the printed
//! and corrected checks use the stacked class they imply.
//!
//! Per-component gains (`k_θ ≠ k_q` on a segment, [`Gains::per_component`]) are covered by
//! the corrected and tight checks: each component whose gains differ is one more loop with
//! its own `P` ([`Certifier`], [theory §5.7](crate::theory#57-per-component-gains)). The
//! printed conditions are stated for `k_θ = k_q` and are not evaluated for such gains
//! ([`Failure::NotApplicable`]).
//!
//! A digital controller (zero-order hold, [`Sampled`](crate::control::Sampled)) is not the
//! continuous loop these checks assume: [`certify_sampled`] is its sampled-data certificate
//! ([`sampled`]: lifting over one period, a rigorous intersample bound, offsets as an ISS
//! term), whose rate never exceeds `−2 ln ρ(Φ_T)/T`.
//!
//! All three return one [`Certificate`]. [`Certificate::envelope`] checks a simulated
//! [`Trajectory`](crate::Trajectory) against it, and [`Adversary`] is the hardest admissible
//! `h` for it. [`GainMap`] sweeps a `(K1, K2)` grid.
//!
//! # The loop as configured, and what each check assumes
//!
//! The three checks above are **idealised**: they assume [`Assumption::IDEALISED`] — the
//! PD law, an exact feedforward (the loop rests at `κ_d`), continuous-time control, no
//! saturation, a stacked-norm bound that the plant's h satisfies. A configured loop can
//! break any of these (a `linear` feedforward on a plant with h, the literal PD law, a
//! `torque_limit`, a `sample_period`), and then their verdict is not about the run the user
//! makes. [`LoopCertifier`] certifies the loop exactly as configured (see [`loop_cert`] and
//! [theory §8](crate::theory#8-certificates-of-the-configured-loop): offsets as an
//! input-to-state bound around the loop's own rest point, a zero-order hold by the
//! sampled-data certificate, saturation by a sector argument, refusal with the reason for
//! what it cannot cover — a law it cannot see into, a loop both sampled and saturated, a
//! configured start outside a local region), and
//! [`LoopCertifier::idealised`] fills each idealised certificate's
//! `applies_to_configured_loop` and `violated`. Every certificate carries `assumes` and a
//! `margin`: the largest factor on the uncertainty that still certifies. Every certificate is
//! about the exact flow of the loop ([`Assumption::EXACT_INTEGRATION`]): a simulated run obeys
//! it up to its integrator's error.
//!
//! # Why the printed conditions certify nothing
//!
//! (16) and (17) carry `−¼(α − bγ − βEI*)` and `−(α − bγ − βEI*)` on their right-hand
//! sides: for *any* plant and gains (even `K1 = K2 = 0` on an open-loop unstable plant,
//! `EI* < 0`) a large enough `α` satisfies both, and (18) only bounds `α` from below. Worse,
//! the `EI*` and `η` terms enter with flipped signs (a larger uncertainty η1 makes (16)
//! *easier*). They are not `δ1 > 0`, `δ2 > 0` of (29)–(30), and (29)–(30) themselves are not
//! what (27) gives ([theory §4](crate::theory#4-the-lyapunov-argument)). The test module
//! `stability_printed` (in `tests/it/`) pins two counterexamples where (16)–(18) hold and
//! an admissible `h` makes the loop diverge.
//!
//! # Example
//!
//! ```
//! use flexarm::prelude::*;
//! use flexarm::stability::Adversary;
//!
//! let arm = Arm::paper(2)?;
//! let checker = Certifier::with_bound(&arm, 20.0, 8.0, UncertaintyBound::both(1.0, 0.3)?)?;
//! let [printed, corrected, tight] = checker.all()?;
//! assert!(printed.certified && !printed.sound); // (16)–(18) hold, and prove nothing
//! assert!((corrected.state_rate() - 0.107).abs() < 1e-3); // [theory §4](crate::theory#4-the-lyapunov-argument)
//! assert!((tight.state_rate() - 2.455).abs() < 0.01); // [theory §5](crate::theory#5-the-tight-certificate)
//!
//! // Drive the arm with the hardest admissible h for the tight certificate and check it.
//! let target = [Vector2::new(-PI / 14.0, -PI / 24.0); 2];
//! let adversary = Adversary::new(&tight, &arm, &target)?;
//! let mut pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target)?;
//! let start = ArmState::from_kappa(&[Vector2::new(0.0, 0.0); 2])?;
//! let run = Simulation::new(&arm, &adversary, &mut pd).time_span(0.0, 1.0).initial_state(start).run()?;
//! let run = run.completed()?;
//! assert!(tight.envelope(&run, &target)?.holds(1e-6));
//! # Ok::<(), flexarm::Error>(())
//! ```
//!
//! # Rates
//!
//! `rate` is always the exponent for `V`: `V(t) ≤ V(0) e^{−rate·t}`. The state norm then
//! decays at `rate/2` ([`Certificate::state_rate`]), up to the factor
//! `√(λmax(P)/λmin(P))`.
// `!(x > 0.0)` is deliberate throughout: a NaN must fail every acceptance test.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod adversary;
mod component;
mod corrected;
pub mod design;
pub(crate) mod gain_map;
pub mod hinf;
pub mod loop_cert;
pub mod lp;
mod lyapunov;
mod printed;
pub mod robust;
pub mod rules;
pub mod sampled;
mod tight;

pub use adversary::Adversary;
pub use gain_map::{ConfiguredCertificate, ConfiguredPoint, GainMap, GainPoint, MAX_GRID_STEPS, gain_grid};
pub use loop_cert::{LoopCertificate, LoopCertifier, LoopUncertainty};
pub use lyapunov::EnvelopeCheck;
pub use robust::{PlantPoint, RobustCell, RobustCertificate, RobustCertifier};
pub use sampled::{PlantCoefficients, SampledCertificate, SampledVerdict, certify_sampled};

use serde::{Deserialize, Serialize};

use crate::control::{Gains, PdFeedforward};
use crate::error::Result;
use crate::model::{Arm, HModel, Segment, UncertaintyBound};

/// The assumptions certificates state in [`Certificate::assumes`] and
/// [`LoopCertificate::assumes`], and list in `violated` when the configured loop breaks them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Assumption {}

impl Assumption {
    /// The law is the memoryless PD of eq. (15) (with or without a feedforward), as
    /// [`Controller::describe`](crate::control::Controller::describe) reports it.
    pub const PD_LAW: &'static str = "PD law (eq. 15)";
    /// `τ_d` balances the plant's h at the target exactly (eq. 11), so the loop rests at `κ_d`.
    pub const EXACT_FEEDFORWARD: &'static str = "exact feedforward";
    /// The law acts continuously (no zero-order hold).
    pub const CONTINUOUS: &'static str = "continuous-time control";
    /// The torque is never clamped.
    pub const NO_SATURATION: &'static str = "no saturation";
    /// `Δh` is bounded on the stacked (whole-arm) norms of the bound's class.
    pub const STACKED: &'static str = "stacked-norm bound";
    /// The plant's h satisfies the bound assumed (the h-model's own report fits inside it).
    pub const H_IN_BOUND: &'static str = "h within the stated bound";
    /// The value of h at the target is within `η0` of the model's.
    pub const OFFSET_BOUND: &'static str = "|h(kappa_d, 0) - h_model(kappa_d, 0)| <= eta0";
    /// The bound is about the exact flow of the loop (eq. 2 with the law, the hold and the
    /// saturation as configured), not about an integrator's approximation of it: a run
    /// satisfies it up to the integrator's error. The idealised checks are statements about
    /// the exact flow too.
    pub const EXACT_INTEGRATION: &'static str = "exact integration";
    /// The configured initial state lies in the certificate's region.
    pub const INITIAL_IN_REGION: &'static str = "initial state inside region";

    /// What the idealised checks (printed, corrected, tight) assume.
    pub const IDEALISED: [&'static str; 6] =
        [Self::PD_LAW, Self::EXACT_FEEDFORWARD, Self::CONTINUOUS, Self::NO_SATURATION, Self::STACKED, Self::H_IN_BOUND];
}

/// `margin` fields: a number, or the string `"unbounded"` for `+∞`.
pub(crate) mod margin_serde {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(m: &f64, s: S) -> Result<S::Ok, S::Error> {
        if *m == f64::INFINITY { s.serialize_str("unbounded") } else { s.serialize_f64(*m) }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Margin {
            Number(f64),
            Text(String),
        }
        match Margin::deserialize(d)? {
            Margin::Number(v) => Ok(v),
            Margin::Text(t) if t == "unbounded" => Ok(f64::INFINITY),
            Margin::Text(t) => {
                Err(serde::de::Error::custom(format!("margin: expected a number or \"unbounded\", got {t:?}")))
            }
        }
    }
}

/// Which of the three checks produced a [`Certificate`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Conditions (16)–(18) and the rate (34) exactly as printed. Not sound.
    Printed,
    /// Conditions re-derived from (27) for V of eq. (19) ([theory §4](crate::theory#4-the-lyapunov-argument)).
    Corrected,
    /// General quadratic V from the S-procedure and the KYP lemma ([theory §5](crate::theory#5-the-tight-certificate)).
    Tight,
}

/// The coefficients of the paper's Lyapunov function (19),
/// `V = ½(α eᵀe + β I_p ėᵀė + 2γ I_p eᵀė)`, and the weight `ε` of Young's inequality
/// `ab ≤ εa² + b²/(4ε)` (the paper's (20) is `ε = 1/4`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PaperParameters {
    /// `α` of eq. (19).
    pub alpha: f64,
    /// `β` of eq. (19).
    pub beta: f64,
    /// `γ` of eq. (19).
    pub gamma: f64,
    /// Young weight `ε` (corrected conditions; the printed ones fix `ε = 1/4`).
    pub epsilon: f64,
}

impl PaperParameters {
    /// `(α, β, γ)` with the paper's Young split `ε = 1/4` (eq. 20).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) unless all three are finite and > 0 (Theorem 1 asks for
    /// positive constants).
    pub fn new(alpha: f64, beta: f64, gamma: f64) -> Result<Self> {
        Self::with_epsilon(alpha, beta, gamma, 0.25)
    }

    /// `(α, β, γ)` and the Young weight `ε`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) unless all four are finite and > 0.
    pub fn with_epsilon(alpha: f64, beta: f64, gamma: f64, epsilon: f64) -> Result<Self> {
        use crate::error::require_positive;
        Ok(PaperParameters {
            alpha: require_positive("alpha", alpha)?,
            beta: require_positive("beta", beta)?,
            gamma: require_positive("gamma", gamma)?,
            epsilon: require_positive("epsilon", epsilon)?,
        })
    }

    /// `P = ½[[α, γI_p], [γI_p, βI_p]]`: eq. (19) as `V = Σ_k x_kᵀ P x_k`.
    pub fn lyapunov_matrix(&self, inertia_density: f64) -> [[f64; 2]; 2] {
        let g = self.gamma * inertia_density;
        [[0.5 * self.alpha, 0.5 * g], [0.5 * g, 0.5 * self.beta * inertia_density]]
    }
}

/// The S-procedure multiplier of the tight certificate ([theory §5](crate::theory#5-the-tight-certificate)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Multiplier {
    /// Class `Both`: `θ ∈ [0, 1]` weights `θ(η1²|e|² − |w|²) + (1−θ)(η2²|ė|² − |w|²) ≥ 0`.
    Theta(f64),
    /// Class `Sum`: `ρ > 0` in `(η1|e| + η2|ė|)² ≤ (1+ρ)η1²|e|² + (1+1/ρ)η2²|ė|²`.
    Rho(f64),
}

/// One named inequality of a check and its slack (`> 0` means it holds strictly; for the
/// tight check's LMI eigenvalue, `≤ 0` is required and the slack is its negation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Slack {
    /// Equation and, for multi-segment arms, the segment (`"(16) seg 0"`).
    pub name: String,
    /// Left-hand side minus right-hand side.
    pub value: f64,
}

/// Why a check did not certify.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Failure {
    /// Segment `segment`'s nominal loop `I_p ë + (b + c*K2)ė + (EI* + c*K1)e = 0` is not
    /// exponentially stable: `slowest_decay = −max Re(pole) ≤ 0`.
    NominalUnstable {
        /// 0-based segment index.
        segment: usize,
        /// The component (`"theta"` or `"q"`) when the segment's two components have
        /// different gains, so that each is its own loop; absent when they share one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        component: Option<String>,
        /// `−max Re λ(A)` (≤ 0).
        slowest_decay: f64,
    },
    /// The nominal loop is stable but the uncertainty is too large for any certificate of
    /// this kind. `max_eta_scale` is the supremum of `s` such that `(s·η1, s·η2)` would
    /// still certify: exact for the tight check; for the corrected check the largest `s`
    /// certifying with some Young weight `ε` among `1/4` and 13 log-spaced points on
    /// `[10⁻⁴, 10⁴]` (two thirds of a decade apart), a lower bound.
    UncertaintyTooLarge {
        /// Largest factor on `(η1, η2)` that still certifies (`None` if not computed).
        max_eta_scale: Option<f64>,
    },
    /// The given `(α, β, γ[, ε])` violate the (printed or corrected) conditions.
    ConditionsViolated,
    /// No numerically found `P` verified a positive rate (should not happen for ordinary
    /// plants; possible for extremely stiff loops where `P` is too ill-conditioned to verify
    /// in double precision).
    VerificationFailed {
        /// For the tight check: the smallest `λmax(P^{-1/2} N P^{-1/2})` at `σ = 0` over the
        /// candidates tried, i.e. `−2·` the best rate found (relative to `P`, so
        /// independent of its scale; `+∞` when no candidate was positive definite).
        max_eigenvalue: f64,
    },
    /// The check does not cover the configured gains: the printed conditions (16)–(18) are
    /// stated for `k_θ = k_q` (the paper's `K_j = diag(k_θj, k_qj)`, `k_θj = k_qj = k_j`)
    /// and are not evaluated for a segment whose components differ.
    NotApplicable {
        /// One line naming what is not covered.
        reason: String,
    },
}

/// The result of any of the three checks (see the [module docs](self)).
///
/// `V = Σ_k x_kᵀ P_k x_k` over every curvature component `k` with `x_k = (e_k, ė_k)` and
/// `P_k` read from [`Certificate::lyapunov`] ([`Certificate::component_lyapunov`] gives it
/// per component whatever the layout); when `certified` (and `sound`), every `h`
/// admissible for `bound` gives `V(t) ≤ V(0) e^{−rate·t}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Certificate {
    /// Which check.
    pub method: Method,
    /// `true` when the check's conditions hold.
    pub certified: bool,
    /// `false` for [`Method::Printed`]: its conditions do not imply stability.
    pub sound: bool,
    /// Decay rate of `V` (`V(t) ≤ V(0)e^{−rate·t}`), `0` when not certified. For the printed
    /// check this is the rate (34) *claims*, `m*/M*`.
    pub rate: f64,
    /// Proportional gain `k1` (`K1 = k1 I`, eq. 15); with per-segment or per-component
    /// gains the largest.
    pub k1: f64,
    /// Derivative gain `k2` (`K2 = k2 I`, eq. 15); with per-segment or per-component gains
    /// the largest.
    pub k2: f64,
    /// The gains checked, per segment (`{"k1": [[θ, q], …], "k2": …}`).
    #[serde(default)]
    pub gains: Gains,
    /// The uncertainty bound assumed.
    pub bound: UncertaintyBound,
    /// The Lyapunov matrices (all zeros when nothing was found). One `P_i` per segment
    /// (length `N`, both components of segment `i` use `P_i`) when every segment's θ and q
    /// components share their gains; otherwise one per component in the flat state layout
    /// `[P_θ1, P_q1, P_θ2, …]` (length `2N`), each component being its own loop (see
    /// [`Certifier`]). [`Certificate::component_lyapunov`] reads either layout.
    pub lyapunov: Vec<[[f64; 2]; 2]>,
    /// `(α, β, γ, ε)` for the paper-structured checks.
    pub paper: Option<PaperParameters>,
    /// The S-procedure multiplier of the tight check.
    pub multiplier: Option<Multiplier>,
    /// Every inequality checked, with its slack.
    pub slacks: Vec<Slack>,
    /// Why not, when not certified.
    pub failure: Option<Failure>,
    /// What the check assumes about the loop ([`Assumption::IDEALISED`]).
    pub assumes: Vec<String>,
    /// `true` when the configured loop meets every assumption. A bare [`Certifier`] knows
    /// no configured loop and says `false` with nothing in `violated`;
    /// [`LoopCertifier::idealised`] compares the assumptions with the configured loop.
    pub applies_to_configured_loop: bool,
    /// The assumptions the configured loop breaks.
    pub violated: Vec<String>,
    /// `sup{s ≥ 0 : the check certifies with s·(η1, η2)}` (`+∞` = unbounded, `0` when it
    /// fails for a reason no scaling cures). Exact for the tight check; for the corrected
    /// check a lower bound (the scale its own witness survives); for the printed check the
    /// verdict of (16)–(18), found by bracketing and bisection.
    #[serde(with = "margin_serde")]
    pub margin: f64,
}

impl Certificate {
    /// The decay rate of `‖x‖`, `rate/2`.
    pub fn state_rate(&self) -> f64 {
        0.5 * self.rate
    }

    /// `true` when certified by a sound check: the guarantee can be relied on.
    pub fn is_guarantee(&self) -> bool {
        self.certified && self.sound
    }

    /// The segment (0-based; the first of its kind when several are equal) whose own decay
    /// rate is the certified one: the segment that limits the rate. Reported by the tight
    /// check, which verifies every distinct loop's rate (its slack
    /// `-lambda_max(P^-1/2 N P^-1/2) seg i` is the margin of segment `i` over the rate, or
    /// `… seg i theta` / `… seg i q` for a component of a segment whose components differ);
    /// `None` for the other checks and when not certified.
    pub fn limiting_segment(&self) -> Option<usize> {
        if !self.certified {
            return None;
        }
        self.slacks
            .iter()
            .filter_map(|s| {
                let rest = s.name.strip_prefix(tight::RATE_SLACK)?;
                let seg = rest.split_whitespace().next()?.parse::<usize>().ok()?;
                Some((seg, s.value))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(seg, _)| seg)
    }

    /// `true` when [`Certificate::lyapunov`] holds one matrix per component (some segment's
    /// θ and q gains differ), `false` for one per segment.
    pub fn is_per_component(&self) -> bool {
        let n = self.gains.n_segments();
        n > 0 && self.lyapunov.len() == 2 * n
    }

    /// `[P_θ, P_q]` per segment, whatever the layout of [`Certificate::lyapunov`] (the same
    /// matrix twice for a segment whose components share `P_i`).
    pub fn component_lyapunov(&self) -> Vec<[[[f64; 2]; 2]; 2]> {
        self.in_pairs(&self.lyapunov)
    }

    /// Matrices in the layout of [`Certificate::lyapunov`] as `[P_θ, P_q]` per segment.
    fn in_pairs(&self, ms: &[[[f64; 2]; 2]]) -> Vec<[[[f64; 2]; 2]; 2]> {
        if self.is_per_component() {
            ms.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
        } else {
            ms.iter().map(|p| [*p, *p]).collect()
        }
    }

    /// The number of segments the certificate is about.
    pub(crate) fn n_segments(&self) -> usize {
        if self.is_per_component() { self.lyapunov.len() / 2 } else { self.lyapunov.len() }
    }

    /// The matrix of flat component `k` (unchecked index).
    pub(crate) fn component_matrix(&self, k: usize) -> &[[f64; 2]; 2] {
        if self.is_per_component() { &self.lyapunov[k] } else { &self.lyapunov[k / 2] }
    }

    /// The Lyapunov matrices as `[P_θ, P_q]` per segment ([`Certificate::component_lyapunov`])
    /// divided by their common largest eigenvalue, so the largest eigenvalue is one. `V` and any positive multiple certify the same rate; the tight check's raw
    /// matrices carry the arbitrary scale of its Riccati solve (often ~1e-12), which this
    /// removes for display. All matrices share one factor, so their ratios (which the
    /// stacked-norm argument relies on) are kept. Zero matrices (no certificate) stay zero.
    pub fn normalized_lyapunov(&self) -> Vec<[[[f64; 2]; 2]; 2]> {
        let top = self.lyapunov.iter().map(|p| hinf::sym2_eigenvalues(p).1).fold(0.0, f64::max);
        if !(top > 0.0 && top.is_finite()) {
            return self.component_lyapunov();
        }
        let scaled: Vec<_> = self.lyapunov.iter().map(|p| p.map(|row| row.map(|v| v / top))).collect();
        self.in_pairs(&scaled)
    }
}

/// A plant/gain pair to certify: the arm, the PD gains `K1 = diag(k_1θ^i, k_1q^i)`,
/// `K2 = diag(k_2θ^i, k_2q^i)` (eq. 15), and the uncertainty bound on `Δh` (eqs. 8–9,
/// [theory §2](crate::theory#2-uncertainty-classes)).
///
/// # Loops
///
/// Every check is a sum over curvature components of one 2×2 loop each (eq. 12 per
/// component), so the unit of analysis is a **loop**: a segment whose θ and q components
/// share `(k1, k2)` is one loop (both components are the same problem and share `P_i`); a
/// segment whose components differ is two loops, θ and q, each with its own `(k1, k2)` and
/// its own `P`. Loops equal in segment parameters and gains are analysed once. The
/// certificates then carry one `P` per segment, or, when some segment's components differ,
/// one per component ([`Certificate::lyapunov`]). The printed conditions (16)–(18) are
/// stated for `k_θ = k_q` only and are not evaluated for a segment whose components differ
/// ([`Failure::NotApplicable`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Certifier {
    arm: Arm,
    gains: Gains,
    bound: UncertaintyBound,
    /// The first loop of each group of loops equal in segment parameters and gains.
    distinct: Vec<Loop>,
}

/// One loop of a [`Certifier`] (see its docs): a segment, and which component when the
/// segment's θ and q gains differ (`None`: both components, which share the gains).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Loop {
    pub segment: usize,
    pub component: Option<usize>,
}

/// How slacks and messages name the loop: `0` for a whole segment, `0 theta` or `0 q` for
/// one component of a segment whose components differ.
impl std::fmt::Display for Loop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.component {
            None => write!(f, "{}", self.segment),
            Some(c) => write!(f, "{} {}", self.segment, COMPONENT_NAMES[c]),
        }
    }
}

/// The names of the curvature components in slack names and messages.
pub(crate) const COMPONENT_NAMES: [&str; 2] = ["theta", "q"];

impl Certifier {
    /// Gains `k1`, `k2` on `arm`, with the bound the h-model `h` reports for `arm`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) for a negative or non-finite gain; whatever `h.check(arm)`
    /// reports.
    pub fn new(arm: &Arm, k1: f64, k2: f64, h: &dyn HModel) -> Result<Self> {
        h.check(arm)?;
        Self::with_bound(arm, k1, k2, h.bound(arm))
    }

    /// The gains of a PD-with-feedforward law (the law Theorem 1's proof analyses, eqs. 12,
    /// 14) on `arm`, with the bound the plant's h-model `h` reports. (For the literal law (15)
    /// the error dynamics are the same around its offset equilibrium, not around `κ_d`.)
    ///
    /// # Errors
    /// As [`Certifier::with_gains`]; [`Error::DimensionMismatch`](crate::Error::DimensionMismatch)
    /// if the controller does not fit `arm`.
    pub fn for_controller(arm: &Arm, controller: &PdFeedforward, h: &dyn HModel) -> Result<Self> {
        use crate::control::Controller;
        controller.check(arm)?;
        h.check(arm)?;
        Self::with_gains(arm, controller.pd().gains(), h.bound(arm))
    }

    /// Gains `k1`, `k2` on `arm` with a user-supplied `bound` (overrides the h-model's).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) for a negative or non-finite gain.
    pub fn with_bound(arm: &Arm, k1: f64, k2: f64, bound: UncertaintyBound) -> Result<Self> {
        Self::with_gains(arm, &Gains::uniform(arm.n_segments(), k1, k2)?, bound)
    }

    /// Per-segment, per-component gains on `arm` with a user-supplied `bound` (see the
    /// type's docs for how components with different gains are analysed).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`](crate::Error::DimensionMismatch) (field `gains`) unless
    /// there is one gain row per segment.
    pub fn with_gains(arm: &Arm, gains: &Gains, bound: UncertaintyBound) -> Result<Self> {
        arm.check_len("gains", gains.n_segments())?;
        let mut certifier = Certifier { arm: arm.clone(), gains: gains.clone(), bound, distinct: Vec::new() };
        let all = certifier.all_loops();
        certifier.distinct = all
            .iter()
            .enumerate()
            .filter(|&(n, l)| !all[..n].iter().any(|m| certifier.same(*m, *l)))
            .map(|(_, l)| *l)
            .collect();
        Ok(certifier)
    }

    /// Every loop, in segment order (θ before q).
    fn all_loops(&self) -> Vec<Loop> {
        (0..self.arm.n_segments())
            .flat_map(|i| match self.gains.segment(i) {
                Some(_) => vec![Loop { segment: i, component: None }],
                None => (0..2).map(|c| Loop { segment: i, component: Some(c) }).collect(),
            })
            .collect()
    }

    /// `(k1, k2)` of a loop.
    fn loop_gains(&self, l: Loop) -> (f64, f64) {
        self.gains.components(l.segment)[l.component.unwrap_or(0)]
    }

    /// Two loops are the same problem: equal segment parameters and equal gains.
    fn same(&self, a: Loop, b: Loop) -> bool {
        let segs = self.arm.segments();
        segs[a.segment] == segs[b.segment] && self.loop_gains(a) == self.loop_gains(b)
    }

    /// `true` when some segment's θ and q gains differ: the certificates then carry one `P`
    /// per component.
    pub(crate) fn per_component(&self) -> bool {
        (0..self.arm.n_segments()).any(|i| self.gains.segment(i).is_none())
    }

    /// The first segment whose θ and q gains differ, if any.
    pub(crate) fn split_segment(&self) -> Option<usize> {
        (0..self.arm.n_segments()).find(|&i| self.gains.segment(i).is_none())
    }

    /// The arm.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// The largest `k1` over the segments and components (every one's for uniform gains).
    pub fn k1(&self) -> f64 {
        self.gains.k1().iter().copied().fold(0.0, f64::max)
    }

    /// The largest `k2` over the segments and components (every one's for uniform gains).
    pub fn k2(&self) -> f64 {
        self.gains.k2().iter().copied().fold(0.0, f64::max)
    }

    /// The gains checked, per segment and component.
    pub fn gains(&self) -> Gains {
        self.gains.clone()
    }

    /// The bound assumed.
    pub fn bound(&self) -> UncertaintyBound {
        self.bound
    }

    /// The same gains with another bound.
    pub fn rebound(&self, bound: UncertaintyBound) -> Self {
        Certifier { bound, ..self.clone() }
    }

    /// Runs all three searches: `[printed, corrected, tight]`.
    ///
    /// # Errors
    /// As [`Certifier::tight`].
    pub fn all(&self) -> Result<[Certificate; 3]> {
        Ok([self.printed(), self.corrected(), self.tight()?])
    }

    /// The distinct loops and their coefficients.
    pub(crate) fn loops(&self) -> impl Iterator<Item = (Loop, SegmentLoop)> + '_ {
        self.distinct.iter().map(|&l| {
            let (k1, k2) = self.loop_gains(l);
            (l, SegmentLoop::new(&self.arm.segments()[l.segment], k1, k2))
        })
    }

    pub(crate) fn min_length(&self) -> f64 {
        self.arm.segments().iter().map(Segment::length).fold(f64::INFINITY, f64::min)
    }

    /// Maps per-distinct-loop matrices onto every segment, or onto every component (flat
    /// layout) when some segment's components differ: the layout of
    /// [`Certificate::lyapunov`].
    pub(crate) fn spread(&self, per_distinct: &[[[f64; 2]; 2]]) -> Vec<[[f64; 2]; 2]> {
        let n = self.arm.n_segments();
        let slots: Vec<Loop> = if self.per_component() {
            (0..2 * n).map(|k| Loop { segment: k / 2, component: Some(k % 2) }).collect()
        } else {
            (0..n).map(|i| Loop { segment: i, component: None }).collect()
        };
        slots
            .into_iter()
            .map(|slot| {
                let g = self.distinct.iter().position(|&l| self.same(l, slot));
                per_distinct.get(g.unwrap_or(0)).copied().unwrap_or([[0.0; 2]; 2])
            })
            .collect()
    }

    /// The matrix of distinct loop `g` in a certificate of this certifier (its layout).
    pub(crate) fn loop_matrix(&self, cert: &Certificate, g: usize) -> [[f64; 2]; 2] {
        let l = self.distinct[g];
        let slot = if self.per_component() { 2 * l.segment + l.component.unwrap_or(0) } else { l.segment };
        cert.lyapunov.get(slot).copied().unwrap_or([[0.0; 2]; 2])
    }

    pub(crate) fn blank(&self, method: Method) -> Certificate {
        let slots = if self.per_component() { 2 } else { 1 } * self.arm.n_segments();
        Certificate {
            method,
            certified: false,
            sound: method != Method::Printed,
            rate: 0.0,
            k1: self.k1(),
            k2: self.k2(),
            gains: self.gains(),
            bound: self.bound,
            lyapunov: vec![[[0.0; 2]; 2]; slots],
            paper: None,
            multiplier: None,
            slacks: Vec::new(),
            failure: None,
            assumes: Assumption::IDEALISED.iter().map(|a| (*a).to_owned()).collect(),
            applies_to_configured_loop: false,
            violated: Vec::new(),
            margin: 0.0,
        }
    }

    /// The first loop whose nominal dynamics are not exponentially stable.
    pub(crate) fn nominal_failure(&self) -> Option<Failure> {
        self.loops().find_map(|(l, s)| {
            let d = s.slowest_decay();
            (d <= 0.0).then(|| Failure::NominalUnstable {
                segment: l.segment,
                component: l.component.map(|c| COMPONENT_NAMES[c].to_owned()),
                slowest_decay: d,
            })
        })
    }
}

/// One component's closed-loop coefficients (eqs. 2, 12, 15).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SegmentLoop {
    pub ip: f64,
    pub b: f64,
    pub ei: f64,
    pub cs: f64,
    pub l: f64,
    pub k1: f64,
    pub k2: f64,
    stiff: f64,
    damp: f64,
}

impl SegmentLoop {
    pub fn new(s: &Segment, k1: f64, k2: f64) -> Self {
        SegmentLoop {
            ip: s.inertia_density(),
            b: s.damping(),
            ei: s.effective_stiffness(),
            cs: s.input_gain(),
            l: s.length(),
            k1,
            k2,
            stiff: s.closed_loop_stiffness(k1),
            damp: s.closed_loop_damping(k2),
        }
    }
    /// Closed-loop stiffness `EI* + c*K1`.
    pub fn stiff(&self) -> f64 {
        self.stiff
    }
    /// Closed-loop damping `b + c*K2`.
    pub fn damp(&self) -> f64 {
        self.damp
    }
    /// `a0 = (EI* + c*K1)/I_p`.
    pub fn a0(&self) -> f64 {
        self.stiff() / self.ip
    }
    /// `a1 = (b + c*K2)/I_p`.
    pub fn a1(&self) -> f64 {
        self.damp() / self.ip
    }
    /// `B = (0, b2)`, `b2 = 2/(l I_p)`.
    pub fn b2(&self) -> f64 {
        2.0 / (self.l * self.ip)
    }
    /// `−max Re λ` of `A = [[0, 1], [−a0, −a1]]`.
    pub fn slowest_decay(&self) -> f64 {
        hinf::slowest_decay(self.a0(), self.a1())
    }
}

/// Golden-section search for the `better` end of a unimodal `f` on `[a, b]`: `steps`
/// shrinks of the bracket by 0.618, then the two final probes `[(x1, f(x1)), (x2, f(x2))]`
/// (the callers compare them with what they already have). Shared by the multiplier and
/// scale searches of the tight check and the ε search of the corrected one.
pub(crate) fn golden_section(
    mut a: f64,
    mut b: f64,
    steps: usize,
    better: impl Fn(f64, f64) -> bool,
    f: impl Fn(f64) -> f64,
) -> [(f64, f64); 2] {
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (b - phi * (b - a), a + phi * (b - a));
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..steps {
        if better(f1, f2) {
            (b, x2, f2) = (x2, x1, f1);
            x1 = b - phi * (b - a);
            f1 = f(x1);
        } else {
            (a, x1, f1) = (x1, x2, f2);
            x2 = a + phi * (b - a);
            f2 = f(x2);
        }
    }
    [(x1, f1), (x2, f2)]
}
