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
//! rate such that **every** admissible `Δh` gives `V(t) ≤ V(0) e^{−rate·t}`.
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
mod gain_map;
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
pub use gain_map::{GainMap, GainPoint, MAX_GRID_STEPS, gain_grid};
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
}

/// The result of any of the three checks (see the [module docs](self)).
///
/// `V = Σ_i Σ_{k ∈ segment i} x_kᵀ P_i x_k` with `x_k = (e_k, ė_k)` and `P_i = lyapunov[i]`;
/// when `certified` (and `sound`), every `h` admissible for `bound` gives
/// `V(t) ≤ V(0) e^{−rate·t}`.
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
    /// Proportional gain `k1` (`K1 = k1 I`, eq. 15); with per-segment gains the largest.
    pub k1: f64,
    /// Derivative gain `k2` (`K2 = k2 I`, eq. 15); with per-segment gains the largest.
    pub k2: f64,
    /// The gains checked, per segment (`{"k1": [[θ, q], …], "k2": …}`).
    #[serde(default)]
    pub gains: Gains,
    /// The uncertainty bound assumed.
    pub bound: UncertaintyBound,
    /// `P_i` per segment (length `N`; all zeros when nothing was found).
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
    /// check, which verifies every distinct segment's rate (its slack
    /// `-lambda_max(P^-1/2 N P^-1/2) seg i` is the margin of segment `i` over the rate);
    /// `None` for the other checks and when not certified.
    pub fn limiting_segment(&self) -> Option<usize> {
        if !self.certified {
            return None;
        }
        self.slacks
            .iter()
            .filter_map(|s| {
                let seg = s.name.strip_prefix(tight::RATE_SLACK)?.trim().parse::<usize>().ok()?;
                Some((seg, s.value))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(seg, _)| seg)
    }

    /// The Lyapunov matrices divided by their common largest eigenvalue, so the largest
    /// eigenvalue is one. `V` and any positive multiple certify the same rate; the tight check's raw
    /// matrices carry the arbitrary scale of its Riccati solve (often ~1e-12), which this
    /// removes for display. All matrices share one factor, so their ratios (which the
    /// stacked-norm argument relies on) are kept. Zero matrices (no certificate) stay zero.
    pub fn normalized_lyapunov(&self) -> Vec<[[f64; 2]; 2]> {
        let top = self.lyapunov.iter().map(|p| hinf::sym2_eigenvalues(p).1).fold(0.0, f64::max);
        if !(top > 0.0 && top.is_finite()) {
            return self.lyapunov.clone();
        }
        self.lyapunov.iter().map(|p| p.map(|row| row.map(|v| v / top))).collect()
    }
}

/// A plant/gain pair to certify: the arm, PD gains per segment (eq. 15,
/// `K_j = k_j^i I` on segment `i`), and the uncertainty bound on `Δh` (eqs. 8–9,
/// [theory §2](crate::theory#2-uncertainty-classes)).
///
/// Segments decouple in every check (each has its own `P_i`), so each segment is analysed at
/// its own `(k1, k2)`; segments equal in parameters and gains are analysed once. Gains that
/// differ between the θ and q components of one segment are not a case of these checks
/// (their `V` shares one `P_i` per segment and one scalar loop per component).
#[derive(Debug, Clone, PartialEq)]
pub struct Certifier {
    arm: Arm,
    /// `(k1, k2)` of each segment.
    gains: Vec<(f64, f64)>,
    bound: UncertaintyBound,
    /// Indices of the first segment of each group of segments equal in parameters and gains.
    distinct: Vec<usize>,
}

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

    /// Per-segment gains on `arm` with a user-supplied `bound`.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`](crate::Error::DimensionMismatch) (field `gains`) unless
    /// there is one gain row per segment; [`Error::Unsupported`](crate::Error::Unsupported)
    /// when a segment's θ and q gains differ (see the type's docs).
    pub fn with_gains(arm: &Arm, gains: &Gains, bound: UncertaintyBound) -> Result<Self> {
        arm.check_len("gains", gains.n_segments())?;
        let gains = (0..arm.n_segments())
            .map(|i| {
                gains.segment(i).ok_or_else(|| {
                    crate::Error::Unsupported(format!(
                        "segment {i} has different theta and q gains (k1 = {:?}, k2 = {:?}): \
                         the idealised checks take one (k1, k2) per segment",
                        gains.k1_rows()[i],
                        gains.k2_rows()[i]
                    ))
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let segs = arm.segments();
        let same = |i: usize, j: usize| segs[i] == segs[j] && gains[i] == gains[j];
        let distinct = (0..segs.len()).filter(|&i| !(0..i).any(|j| same(i, j))).collect();
        Ok(Certifier { arm: arm.clone(), gains, bound, distinct })
    }

    /// The arm.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// The largest `k1` over the segments (every segment's for uniform gains).
    pub fn k1(&self) -> f64 {
        self.gains.iter().map(|g| g.0).fold(0.0, f64::max)
    }

    /// The largest `k2` over the segments (every segment's for uniform gains).
    pub fn k2(&self) -> f64 {
        self.gains.iter().map(|g| g.1).fold(0.0, f64::max)
    }

    /// The gains checked, per segment and component.
    pub fn gains(&self) -> Gains {
        let (k1, k2): (Vec<f64>, Vec<f64>) = self.gains.iter().copied().unzip();
        // Entries were validated on the way in.
        Gains::per_segment(&k1, &k2).unwrap_or_else(|_| unreachable!("validated gains"))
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

    pub(crate) fn loops(&self) -> impl Iterator<Item = (usize, SegmentLoop)> + '_ {
        self.distinct.iter().map(|&i| {
            let (k1, k2) = self.gains[i];
            (i, SegmentLoop::new(&self.arm.segments()[i], k1, k2))
        })
    }

    pub(crate) fn min_length(&self) -> f64 {
        self.arm.segments().iter().map(Segment::length).fold(f64::INFINITY, f64::min)
    }

    /// Maps per-distinct-segment matrices onto every segment.
    pub(crate) fn spread(&self, per_distinct: &[[[f64; 2]; 2]]) -> Vec<[[f64; 2]; 2]> {
        let segs = self.arm.segments();
        (0..segs.len())
            .map(|i| {
                let g = self.distinct.iter().position(|&j| segs[j] == segs[i] && self.gains[j] == self.gains[i]);
                per_distinct.get(g.unwrap_or(0)).copied().unwrap_or([[0.0; 2]; 2])
            })
            .collect()
    }

    pub(crate) fn blank(&self, method: Method) -> Certificate {
        Certificate {
            method,
            certified: false,
            sound: method != Method::Printed,
            rate: 0.0,
            k1: self.k1(),
            k2: self.k2(),
            gains: self.gains(),
            bound: self.bound,
            lyapunov: vec![[[0.0; 2]; 2]; self.arm.n_segments()],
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

    /// The first segment whose nominal loop is not exponentially stable.
    pub(crate) fn nominal_failure(&self) -> Option<Failure> {
        self.loops().find_map(|(i, s)| {
            let d = s.slowest_decay();
            (d <= 0.0).then_some(Failure::NominalUnstable { segment: i, slowest_decay: d })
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
