//! The certificate of the loop exactly as configured: the law the controller describes
//! (literal PD or PD with any feedforward), the configured h-model, a zero-order hold or
//! per-component torque saturation, an offset bound `η0`, and the uncertainty bound scaled
//! by `scale` ([theory §8](crate::theory#8-certificates-of-the-configured-loop) has the
//! figures).
//!
//! # The claim
//!
//! For every **admissible** `h`, every initial state with `V(0) ≤ region` (every state when
//! `region` is `None`) and all `t ≥ 0`:
//!
//! ```text
//! V(t) ≤ gain · e^(−rate·t) · V(0) + v_inf,     V = Σ_i Σ_c z_icᵀ P_ic z_ic,   z_ic = (κ_ic − center_ic, κ̇_ic).
//! ```
//!
//! **Admissible h.** With `h_m` the configured h-model, `(η1, η2)` the bound (the
//! `[uncertainty]` one or the model's own report, times `scale`) and `η0` (times `scale`):
//! every `h` with
//!
//! 1. `h(κ, κ̇) − h(κ_d, 0)` in the class `(η1, η2)`, with `e = κ − κ_d` (the same reading
//!    of the bound as every other check), and
//! 2. `‖h(κ_d, 0) − h_m(κ_d, 0)‖ ≤ η0`: the class bounds only differences, so the value at
//!    the target needs its own bound.
//!
//! The configured `h_m` is admissible when its own bound fits inside `(η1, η2)`; it does by
//! default (the bound is its own). "Does it survive 30% more gravity?" is
//! `scale = 1.3, eta0 = 0.3·‖h_g(κ_d, 0)‖`: the true `h = 1.3 h_g` has differences in
//! `1.3·(η1, η2)` and is `0.3 h_g(κ_d, 0)` away from the model at the target.
//!
//! # Offsets: an input-to-state bound
//!
//! `center` `c` is the rest point of the configured loop with `h_m` (eq. 2 at rest,
//! [`static_equilibrium`] from `κ_d`, or from the offset equilibrium of the literal law).
//! With `e = κ − c`, the unsaturated error dynamics of every component are
//! `I_p ë + (b + c*k2) ė + (EI* + c*k1) e = (2/l) w`, `w = h(κ, κ̇) − h_m(c, 0)`, and
//!
//! ```text
//! w = [h(κ, κ̇) − h(κ_d, 0)] + [h(κ_d, 0) − h_m(κ_d, 0)] + [h_m(κ_d, 0) − h_m(c, 0)].
//! ```
//!
//! The first term is in the class around `κ_d`; around `c` that is the class plus at most
//! `η1‖c − κ_d‖` (`‖e + δ‖ ≤ ‖e‖ + ‖δ‖`, and `min(a + d, b) ≤ min(a, b) + d`). So
//! `w = w_c + d` with `w_c` in the class around `c` and `‖d(t)‖ ≤ offset`:
//!
//! ```text
//! offset = η0 + η1‖c − κ_d‖ + ‖h_m(c, 0) − h_m(κ_d, 0)‖ + (l/2)‖F(c)‖,
//! ```
//!
//! where `F(c)` is the residual of eq. (2) at rest at the computed `c` (Newton's root is a
//! rest point only to rounding; for an exact feedforward `c = κ_d` and the offset is `η0`).
//!
//! The S-procedure certificate of the tight check (verified, `P_i` with multiplier 1) gives
//! `Σ 2x_kᵀP(Ax_k + Bw_c,k) ≤ −2σV`, and Cauchy–Schwarz in the `P` inner product,
//! `(BᵀPx)² ≤ (BᵀPB)(xᵀPx)`, bounds the rest: `V̇ ≤ −2σV + 2√(βV)·offset`,
//! `β = max_i BᵢᵀPᵢBᵢ`. For `W = √V`, `Ẇ ≤ −σW + √β·offset`, so
//! `√V(t) ≤ e^(−σt)√V(0) + r`, `r = √β·offset/σ`, and with `(a + b)² ≤ 2a² + 2b²`:
//!
//! ```text
//! rate = 2σ (undiminished),   gain = 2,   v_inf = 2r²       (gain = 1, v_inf = 0 when offset = 0).
//! ```
//!
//! # Saturation: a sector argument
//!
//! Per component `τ = sat_L(τ_c + u)`, `u = −k1 e − k2 ė`, `τ_c` the unclamped torque at the
//! center. A target that needs `|τ_c| ≥ L` is refused. Otherwise
//! `φ(u) = sat_L(τ_c + u) − τ_c = λu` with `λ ∈ (0, 1]`, and on `|u| ≤ U_k`,
//! `λ ≥ (L − |τ_c,k|)/U_k`. The loop is then the polytopic linear differential inclusion
//! with vertices `λ ∈ {α, 1}` (gains `λk1`, `λk2`), and a common `P` whose S-procedure matrix
//! is negative at both vertices (it is affine in `λ`) certifies it.
//!
//! - **Global** (`α = 0`, `region = None`): true for every state since `φ(u)/u ∈ (0, 1]`
//!   always; possible only when the open loop (`λ = 0`) is robustly stable, which needs
//!   `EI* > 0`. The rate is lower than the unsaturated one.
//! - **Region of attraction** (`α > 0`): valid while `|u_k| ≤ U_k = (L − |τ_c,k|)/α`.
//!   `|Kx|² ≤ (KP⁻¹Kᵀ)(xᵀPx)` gives `region = min_k U_k²/(K P_i⁻¹ Kᵀ)`, and the level set
//!   `√V ≤ √region` is invariant when `r < √region`, so the bound above holds inside it.
//!
//! Which one is returned: the certificate is a promise about the run the user makes. When
//! the configured initial state is known, the best rate among the certificates whose region
//! holds it (the global one always does; a local one can be much faster); else the widest
//! region, refused for that start (see [the configured start](#the-configured-start)). Without an initial state, the
//! global certificate when one exists (a promise about every initial state), else the best
//! rate on a grid of `α`.
//!
//! # Per-component gains
//!
//! Every step above is per component: the split `w = w_c + d`, the S-procedure, the sector
//! `λ_k` with that component's `(k1, k2)` and the region's `K_k P_k⁻¹ K_kᵀ`, and the
//! sampled-data certificate's holds. A segment whose θ and q gains differ is therefore two
//! loops with their own `P` (`p[i] = [P_θ, P_q]`, different), and the argument carries over
//! verbatim ([theory §5.7](crate::theory#57-per-component-gains)).
//!
//! # Verification
//!
//! Every returned number is computed from the returned `P` itself: per component the rate
//! `P` certifies at its own scale, worst vertex, with a rounding allowance (as the tight
//! check does), then `β`, `r`, `v_inf` and `region` from the same `P`.
//!
//! # Sampling: the sampled-data certificate
//!
//! A zero-order-hold PD loop ([`LawDescription::Sampled`] around a PD law) is certified by
//! [`certify_sampled`](crate::stability::certify_sampled): the same split `w = w_c + d`
//! (the class around `center` plus the constant part, `‖d‖ ≤ offset`) enters it as the class
//! and the disturbance bound `d̄ = offset`, and it returns per segment `[P_θ, P_q]` (one
//! matrix for both unless their gains differ), `rate ≤ −2 ln ρ(Φ_T)/T` (it caps it there), `gain` (the intersample
//! excursion), `v_inf` and no region; it verifies its own numbers against its returned
//! `P` (see [`sampled`](mod@crate::stability::sampled)). A loop with `ρ(Φ_T) ≥ 1` is refused as
//! "sampled loop unstable at T = … s (ρ = …)". Sampling starts at `t = 0` (the simulation
//! samples first at the start of the run). A loop that is sampled **and** saturated is
//! refused: the sector argument needs the continuous law, the sampled-data certificate a
//! linear hold, and neither bounds the other.
//!
//! # What every check assumes
//!
//! `assumes` lists: the PD law, **exact integration** (the bound is about the exact flow of
//! the configured loop, which `simulate` approximates to its integrator's tolerance: a run
//! obeys it up to that error; a fixed step that is unstable on the loop's linear part is
//! refused, see [`LoopCertifier::fixed_step`]), the plant's h within the bound, the offset bound `η0`, the stacked-norm
//! reading of the class (per-component classes are handled exactly in the continuous loop
//! and through the stacked class they imply in the sampled one), the hold or
//! continuous-time control, the saturation or none, and for a local certificate the start
//! inside `region`. `violated` lists what the configured loop breaks; it is empty whenever
//! the certificate is about the configured loop.
//!
//! # The configured start
//!
//! The scenario's initial state is part of the configured run. A local (region) certificate
//! whose region does not hold it is **not** a certificate of that run: `certified = false`
//! with the reason (`V(0)` against `region`), `applies_to_configured_loop = false` and
//! "initial state inside region" in `violated`; the numbers of the local certificate are
//! kept for information.
//!
//! # The configured h
//!
//! The run drives the configured h-model, so it must be admissible: its own bound must fit
//! inside the effective one. When an explicit `[uncertainty]` bound leaves it out, or a
//! `scale` below 1 shrinks the model's own bound, the proof covers other h and the loop that
//! runs is not among them: `certified = false` with the reason (both bounds),
//! `applies_to_configured_loop = false` and "h within the stated bound" in `violated`; the
//! numbers are kept for information (they hold for every h of the stated bound).
//!
//! # Refusals
//!
//! `certified = false` with a one-line `reason` naming the effect: a law the certifier cannot
//! see into ([`Controller::describe`] returns
//! [`LawDescription::Unsupported`]: user types, stateful sensor or observer laws such as the
//! platform rig), a test torque added for an identification experiment
//! ([`LawDescription::Excited`]: a bounded exogenous input that the certificates here do not
//! bound), no rest point near the target, a target that needs more torque than the
//! limit, a nominal loop that is unstable (continuous or sampled), an uncertainty too large,
//! no sector certificate, a sampled and saturated loop, and a configured start outside the
//! region.
//!
//! # Margins
//!
//! `margin = sup{s ≥ 0 : the loop certifies with s·(η0, η1, η2)}`. For the continuous loop
//! without saturation `η0` only moves `v_inf`, so the margin is the tight check's exact scale
//! on `(η1, η2)`. With saturation `offset` moves the region, and for a sampled loop the
//! search is not the tight one: there the margin is the largest verified scale found by
//! bisection (a lower bound; `+∞` for a sampled loop without a class, whose verdict `η0`
//! does not change). It is `+∞` ("unbounded") when the bound is zero and the
//! loop certifies, `0` when the loop is refused for a reason no scaling cures.

use std::borrow::Cow;

use serde::{Deserialize, Serialize};

use crate::control::{Controller, Gains, LawDescription, LinearLaw, static_equilibrium};
use crate::error::{Error, Result, require_finite, require_non_negative};
use crate::model::{Arm, ArmState, HModel, Segment, UncertaintyBound, UncertaintyClass};
use crate::stability::component::component_sigma;
use crate::stability::hinf::sym2_eigenvalues;
use crate::stability::sampled::{self, PlantCoefficients, SampledVerdict};
use crate::stability::tight::{Mat2, Weights, certified_sigma, lyapunov_candidate, sigma_at_unit_multiplier};
use crate::stability::{Assumption, Certificate, Certifier, Failure, SegmentLoop};

/// How uncertain the configured loop's `h` is: the class bound (explicit, or the h-model's
/// own), the offset bound `η0` at the target, and a `scale` on all three (see the
/// [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoopUncertainty {
    bound: Option<UncertaintyBound>,
    eta0: f64,
    scale: f64,
}

impl Default for LoopUncertainty {
    fn default() -> Self {
        LoopUncertainty { bound: None, eta0: 0.0, scale: 1.0 }
    }
}

impl LoopUncertainty {
    /// The h-model's own bound, `η0 = 0`, `scale = 1`.
    pub fn model() -> Self {
        Self::default()
    }

    /// `bound` (`None`: the h-model's own), `η0 ≥ 0` on `‖h(κ_d, 0) − h_m(κ_d, 0)‖` and
    /// `scale ≥ 0` multiplying the effective `η0, η1, η2`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `eta0` or `scale` when negative or non-finite.
    pub fn new(bound: Option<UncertaintyBound>, eta0: f64, scale: f64) -> Result<Self> {
        require_non_negative("eta0", eta0)?;
        require_non_negative("scale", scale)?;
        Ok(LoopUncertainty { bound, eta0, scale })
    }

    /// The explicit bound, if any.
    pub fn bound(&self) -> Option<UncertaintyBound> {
        self.bound
    }

    /// `η0` before scaling.
    pub fn eta0(&self) -> f64 {
        self.eta0
    }

    /// The scale.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The effective class bound and `η0` for an h-model whose own bound is `own`.
    pub fn effective(&self, own: UncertaintyBound) -> (UncertaintyBound, f64) {
        let b = self.bound.unwrap_or(own);
        (scaled(b, self.scale), self.eta0 * self.scale)
    }
}

/// `b` with both constants times `s` (finite, so valid).
fn scaled(b: UncertaintyBound, s: f64) -> UncertaintyBound {
    // An overflowing product saturates at the largest finite bound, which no check certifies:
    // it must never fall back to a smaller bound than the one asked for.
    let big = |x: f64| if x.is_nan() { f64::MAX } else { x.min(f64::MAX) };
    UncertaintyBound::new(b.class(), big(s * b.eta1()), big(s * b.eta2()))
        .or_else(|_| UncertaintyBound::new(b.class(), f64::MAX, f64::MAX))
        .unwrap_or(b)
}

/// The refusal of a loop whose configured h-model (own bound `own`) is outside the stated
/// bound `stated`.
pub(crate) fn h_outside_reason(stated: &UncertaintyBound, own: &UncertaintyBound) -> String {
    format!(
        "the configured h-model is outside the stated uncertainty bound (its own: {} eta1 = {} eta2 = {}; \
         stated: {} eta1 = {} eta2 = {}): the proof covers other h, not the loop that runs",
        own.class().key(),
        own.eta1(),
        own.eta2(),
        stated.class().key(),
        stated.eta1(),
        stated.eta2()
    )
}

/// `true` when every `Δh` of class `inner` is also of class `outer` (sufficient test), to
/// rounding: a constant may fall short by `10⁻¹²` relative, so that a stated `η1 = g·l`
/// covers a model whose own bound computes the same product as `1.0000000000000002·g·l`
/// (the certificates' own rounding allowances are of that order).
pub(crate) fn bound_covers(outer: &UncertaintyBound, inner: &UncertaintyBound) -> bool {
    if inner.is_zero() {
        return true;
    }
    let ge = |a: f64, b: f64| a >= b * (1.0 - 1e-12);
    if outer.class() == inner.class() && ge(outer.eta1(), inner.eta1()) && ge(outer.eta2(), inner.eta2()) {
        return true;
    }
    // min(a, b) ≤ a, ≤ b, ≤ (a + b)/2: a `Both` class is inside the `Sum` class of its kind.
    let sum_of_kind = match inner.class() {
        UncertaintyClass::Both => Some(UncertaintyClass::Sum),
        UncertaintyClass::ComponentBoth => Some(UncertaintyClass::ComponentSum),
        _ => None,
    };
    if sum_of_kind == Some(outer.class()) {
        let half = inner.as_sum();
        if (ge(outer.eta1(), half.eta1()) && ge(outer.eta2(), half.eta2()))
            || ge(outer.eta1(), inner.eta1())
            || ge(outer.eta2(), inner.eta2())
        {
            return true;
        }
    }
    // A per-component class is inside the stacked one with the same constants.
    inner.class().is_componentwise() && bound_covers(outer, &inner.stacked())
}

/// The certificate of the configured loop (see the [module docs](self) for the claim).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopCertificate {
    /// `true` when the claim is proven.
    pub certified: bool,
    /// Why not, when not certified: one line naming the effect.
    pub reason: Option<String>,
    /// The rest point `[κ_θ, κ_q]` per segment the error is measured from (empty when none
    /// was found).
    pub center: Vec<[f64; 2]>,
    /// Per segment, `[P_θ, P_q]` (unnormalised: the S-procedure normalisation, multiplier 1).
    pub p: Vec<[Mat2; 2]>,
    /// `rate` of `V` (a V-rate, like every certificate's).
    pub rate: f64,
    /// `gain ≥ 1` on `V(0)`.
    pub gain: f64,
    /// The floor `v_inf ≥ 0` that offsets can hold `V` at, in units of `V` with `p`.
    pub v_inf: f64,
    /// `V(0) ≤ region` required; `None`: every initial state.
    pub region: Option<f64>,
    /// The effective class bound (scaled).
    pub bound: UncertaintyBound,
    /// The effective `η0` (scaled).
    pub eta0: f64,
    /// `sup ‖d(t)‖`, the constant part of the disturbance around `center`.
    pub offset: f64,
    /// What the certificate assumes about the loop.
    pub assumes: Vec<String>,
    /// `true` when the configured loop meets every assumption.
    pub applies_to_configured_loop: bool,
    /// The assumptions the configured loop breaks.
    pub violated: Vec<String>,
    /// `sup{s : certifies with s·(η0, η1, η2)}` (`+∞`: unbounded).
    #[serde(with = "super::margin_serde")]
    pub margin: f64,
}

impl LoopCertificate {
    /// `V` at a flat state `[κ | κ̇]` (length `4N`).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when the length is not `4N`; [`Error::Unsupported`] when
    /// the certificate carries no `P` (not certified).
    pub fn value(&self, state: &[f64]) -> Result<f64> {
        let n = self.p.len();
        if n == 0 || self.center.len() != n {
            return Err(Error::Unsupported("the loop certificate has no Lyapunov matrix (it did not certify)".into()));
        }
        if state.len() != 4 * n {
            return Err(Error::DimensionMismatch { field: "state".into(), expected: 4 * n, found: state.len() });
        }
        let n2 = 2 * n;
        let mut v = 0.0;
        for k in 0..n2 {
            let p = &self.p[k / 2][k % 2];
            let (e, de) = (state[k] - self.center[k / 2][k % 2], state[n2 + k]);
            v += p[0][0] * e * e + 2.0 * p[0][1] * e * de + p[1][1] * de * de;
        }
        Ok(v)
    }

    /// The claimed bound `gain·e^(−rate·t)·v0 + v_inf` at time `t` after a state with
    /// `V = v0`.
    pub fn envelope(&self, v0: f64, t: f64) -> f64 {
        self.gain * (-self.rate * t).exp() * v0 + self.v_inf
    }

    fn refused(reason: String, base: &Base) -> Self {
        LoopCertificate {
            certified: false,
            reason: Some(reason),
            center: base.center.clone(),
            p: Vec::new(),
            rate: 0.0,
            gain: 1.0,
            v_inf: 0.0,
            region: None,
            bound: base.bound,
            eta0: base.eta0,
            offset: base.offset,
            assumes: base.assumes.clone(),
            applies_to_configured_loop: true,
            violated: Vec::new(),
            margin: 0.0,
        }
    }
}

/// What a loop-certificate back end gets: the configured loop reduced to per-segment
/// coefficients (see the [module docs](self)).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct LoopProblem {
    /// The arm.
    pub arm: Arm,
    /// The gains, per segment and component.
    pub gains: Gains,
    /// The effective class bound.
    pub bound: UncertaintyBound,
    /// `sup ‖d(t)‖` around the center.
    pub offset: f64,
    /// Per component `L − |τ_c,k|` when saturated.
    pub headroom: Option<Vec<f64>>,
    /// The zero-order-hold period, when sampled.
    pub period: Option<f64>,
    /// The configured initial `(e, ė)` per component, relative to the center, if known.
    pub initial: Option<Vec<[f64; 2]>>,
}

impl LoopProblem {
    /// One [`SegmentLoop`] per component (flat layout `[θ1, q1, θ2, …]`) at its gains
    /// `λ·(k1, k2)`.
    pub fn components(&self, lambda: f64) -> Vec<SegmentLoop> {
        let (g, segs) = (&self.gains, self.arm.segments());
        (0..2 * segs.len()).map(|k| SegmentLoop::new(&segs[k / 2], lambda * g.k1()[k], lambda * g.k2()[k])).collect()
    }

    /// The idealised certifier of the problem's arm and bound at `λ` times its gains.
    fn certifier(&self, lambda: f64) -> Result<Certifier> {
        let gains = if lambda == 1.0 { self.gains.clone() } else { self.gains.scaled(lambda) };
        Certifier::with_gains(&self.arm, &gains, self.bound)
    }
}

/// What a loop-certificate back end returns.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct LoopBound {
    /// Per segment `[P_θ, P_q]`.
    pub p: Vec<[Mat2; 2]>,
    /// V-rate.
    pub rate: f64,
    /// Gain on `V(0)`.
    pub gain: f64,
    /// Floor.
    pub v_inf: f64,
    /// Region, `None` = global.
    pub region: Option<f64>,
}

/// The parts of a certificate known before the search.
struct Base {
    center: Vec<[f64; 2]>,
    bound: UncertaintyBound,
    eta0: f64,
    offset: f64,
    assumes: Vec<String>,
}

/// The law as configured: the PD part and its wrappers.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Configured<'a> {
    pub(crate) law: LinearLaw<'a>,
    pub(crate) limit: Option<f64>,
    pub(crate) period: Option<f64>,
}

pub(crate) fn configured<'a>(d: &LawDescription<'a>) -> std::result::Result<Configured<'a>, Cow<'a, str>> {
    match d {
        LawDescription::Linear(law) => Ok(Configured { law: *law, limit: None, period: None }),
        LawDescription::Saturated { inner, limit } => {
            let mut c = configured(inner)?;
            c.limit = Some(c.limit.map_or(*limit, |l| l.min(*limit)));
            Ok(c)
        }
        LawDescription::Sampled { inner, period } => {
            let mut c = configured(inner)?;
            if c.period.is_some() {
                return Err(Cow::Borrowed("a law sampled twice (nested zero-order holds)"));
            }
            c.period = Some(*period);
            Ok(c)
        }
        LawDescription::Excited { amplitude, .. } => Err(Cow::Owned(format!(
            "a test torque of amplitude {amplitude} N m (an [excitation] chirp or PRBS) is added to the PD law: \
             an identification experiment, not a loop the certificates cover; certify it without the excitation"
        ))),
        LawDescription::Unsupported(reason) => Err(reason.clone()),
    }
}

/// `d` without its test torques, and whether it had any: the idealised checks read the gains
/// of the law an experiment excites.
fn without_excitation(d: LawDescription<'_>) -> (LawDescription<'_>, bool) {
    match d {
        LawDescription::Excited { inner, .. } => (without_excitation(*inner).0, true),
        LawDescription::Saturated { inner, limit } => {
            let (inner, excited) = without_excitation(*inner);
            (LawDescription::Saturated { inner: Box::new(inner), limit }, excited)
        }
        LawDescription::Sampled { inner, period } => {
            let (inner, excited) = without_excitation(*inner);
            (LawDescription::Sampled { inner: Box::new(inner), period }, excited)
        }
        other => (other, false),
    }
}

/// The unclamped, continuous PD law of a [`LinearLaw`], for the rest-point search.
struct LinearController<'a>(LinearLaw<'a>);

impl Controller for LinearController<'_> {
    fn torque(&self, _t: f64, kappa: &[f64], dkappa: &[f64], _state: &[f64], tau: &mut [f64]) {
        for k in 0..tau.len() {
            tau[k] = self.0.torque(k, kappa[k], dkappa[k]);
        }
    }
}

/// The certifier of a configured loop: arm, h-model, controller and uncertainty.
///
/// ```
/// use flexarm::prelude::*;
/// use flexarm::stability::{LoopCertifier, LoopUncertainty};
///
/// let arm = Arm::paper(2)?;
/// let target = [Vector2::new(-PI / 14.0, -PI / 24.0); 2];
/// let h = SineViscous::new(-0.3, -0.1)?;
/// let pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target)?; // ignores h: an offset
/// let cert = LoopCertifier::new(&arm, &h, &pd, LoopUncertainty::model())?.certify()?;
/// assert!(cert.certified && cert.v_inf > 0.0);
/// # Ok::<(), flexarm::Error>(())
/// ```
pub struct LoopCertifier<'a> {
    arm: &'a Arm,
    h: &'a dyn HModel,
    controller: &'a dyn Controller,
    uncertainty: LoopUncertainty,
    initial: Option<ArmState>,
    fixed_step: Option<FixedStep>,
}

/// How the configured run integrates the loop when it takes fixed steps
/// ([`LoopCertifier::fixed_step`]): the method, its step and its one-step map on a linear
/// 2×2 system.
pub struct FixedStep {
    /// The method's name, for the reason of a refusal.
    pub method: String,
    /// Its step `dt`, s.
    pub dt: f64,
    /// `(M, h) ↦ Φ`: one step of length `h` of the method on `ẏ = M y` from `y0`, as
    /// `y1 = Φ y0` (`None` when the step fails).
    #[allow(clippy::type_complexity)]
    pub step_map: Box<dyn Fn(&[[f64; 2]; 2], f64) -> Option<[[f64; 2]; 2]>>,
}

impl<'a> LoopCertifier<'a> {
    /// The loop `controller` closes on `arm` with the plant's h-model `h`.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when `h` or `controller` do not fit `arm`.
    pub fn new(
        arm: &'a Arm,
        h: &'a dyn HModel,
        controller: &'a dyn Controller,
        uncertainty: LoopUncertainty,
    ) -> Result<Self> {
        h.check(arm)?;
        controller.check(arm)?;
        Ok(LoopCertifier { arm, h, controller, uncertainty, initial: None, fixed_step: None })
    }

    /// The configured run takes fixed steps: the certificate, about the exact flow, is
    /// refused when one step of the method is unstable on a linear loop the run integrates
    /// whose flow decays ([`LoopCertifier::fixed_step_leaves_the_flow`]).
    pub fn fixed_step(mut self, step: FixedStep) -> Self {
        self.fixed_step = Some(step);
        self
    }

    /// The arm the loop closes on.
    pub(crate) fn arm(&self) -> &'a Arm {
        self.arm
    }

    /// The plant's h-model.
    pub(crate) fn h(&self) -> &'a dyn HModel {
        self.h
    }

    /// The configured law.
    pub(crate) fn controller(&self) -> &'a dyn Controller {
        self.controller
    }

    /// The uncertainty the loop is certified against.
    pub(crate) fn uncertainty(&self) -> LoopUncertainty {
        self.uncertainty
    }

    /// The configured initial state: a finite `region` is then checked to contain it.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when it does not fit the arm.
    pub fn initial_state(mut self, initial: ArmState) -> Result<Self> {
        self.arm.check_len("initial", initial.n_segments())?;
        self.initial = Some(initial);
        Ok(self)
    }

    /// The effective class bound and `η0`.
    pub fn effective_bound(&self) -> (UncertaintyBound, f64) {
        self.uncertainty.effective(self.h.bound(self.arm))
    }

    fn base_assumes(&self, c: Option<&Configured<'_>>) -> Vec<String> {
        let mut a = vec![
            Assumption::PD_LAW.to_owned(),
            Assumption::EXACT_INTEGRATION.to_owned(),
            Assumption::H_IN_BOUND.to_owned(),
        ];
        a.push(Assumption::OFFSET_BOUND.to_owned());
        a.push(Assumption::STACKED.to_owned());
        match c.and_then(|c| c.period) {
            Some(t) => a.push(format!("zero-order hold at T = {t} s")),
            None => a.push(Assumption::CONTINUOUS.to_owned()),
        }
        match c.and_then(|c| c.limit) {
            Some(l) => a.push(format!("per-component saturation at torque_limit {l}")),
            None => a.push(Assumption::NO_SATURATION.to_owned()),
        }
        a
    }

    /// The loop certificate (see the [module docs](self)), with its margin.
    ///
    /// # Errors
    /// None at present for a valid set-up (refusals are `certified = false` with the
    /// reason); the `Result` leaves room for solver failures.
    pub fn certify(&self) -> Result<LoopCertificate> {
        let (mut cert, problem) = self.certify_at(1.0, false)?;
        cert.margin = match &problem {
            None => 0.0,
            Some(p) if p.headroom.is_none() && p.period.is_none() => self.margin_unsaturated(p),
            // Without a class and without saturation the offset moves only v_inf: the
            // verdict does not depend on the scale.
            Some(p) if p.headroom.is_none() && p.bound.is_zero() && cert.certified => f64::INFINITY,
            Some(p) if p.headroom.is_none() && p.bound.is_zero() => 0.0,
            Some(_) => self.margin_by_bisection(cert.certified),
        };
        if cert.certified {
            if let Some(reason) = self.h_outside_bound() {
                // The proof covers the h of the stated bound; the run drives the configured
                // h, which is not among them, so it is not a certificate of that run.
                cert.certified = false;
                cert.reason = Some(reason);
                cert.violated.push(Assumption::H_IN_BOUND.to_owned());
            }
            if let Some(reason) = self.fixed_step_leaves_the_flow().filter(|_| cert.certified) {
                // The proof is about the exact flow; a run whose steps blow up on the loop's
                // linear part does not follow it.
                cert.certified = false;
                cert.reason = Some(reason);
                cert.violated.push(Assumption::EXACT_INTEGRATION.to_owned());
            }
            cert.applies_to_configured_loop = cert.violated.is_empty();
        }
        Ok(cert)
    }

    /// Why the configured fixed step cannot follow the certified flow, or `None` (also for
    /// an adaptive run, whose error control keeps it on the flow, and for a law the
    /// certifier cannot see into, which is refused anyway).
    ///
    /// The check is necessary, not sufficient: on each component's linear loop of eq. (2)
    /// that the steps integrate — the PD law's block, the open-loop plant's under a
    /// zero-order hold (the torque is held between samples, and the step is at most the
    /// period), both under saturation (the law's effective gain lies between none and
    /// all of it) — with the configured h's partial derivatives at the target added for a
    /// componentwise h, and whose flow decays, one step of the method must not grow the
    /// error (spectral radius of its one-step map at most 1).
    pub fn fixed_step_leaves_the_flow(&self) -> Option<String> {
        self.fixed_step_leaves_the_flow_of(|s| vec![*s])
    }

    /// [`LoopCertifier::fixed_step_leaves_the_flow`] on the plants `plants(segment)` of each
    /// segment (the robust certificate's box corners).
    pub(crate) fn fixed_step_leaves_the_flow_of(&self, plants: impl Fn(&Segment) -> Vec<Segment>) -> Option<String> {
        let step = self.fixed_step.as_ref()?;
        let (description, _) = without_excitation(self.controller.describe());
        let c = configured(&description).ok()?;
        let h = c.period.map_or(step.dt, |t| step.dt.min(t));
        let (k1, k2) = (c.law.gains.k1_rows(), c.law.gains.k2_rows());
        let scales: &[f64] = match (c.period, c.limit) {
            (Some(_), _) => &[0.0],
            (None, Some(_)) => &[1.0, 0.0],
            (None, None) => &[1.0],
        };
        let partials = self.h.componentwise();
        for (i, nominal) in self.arm.segments().iter().enumerate() {
            for seg in plants(nominal) {
                for (j, component) in ["theta", "q"].into_iter().enumerate() {
                    let (dk, dv) =
                        partials.map_or((0.0, 0.0), |p| p.partials(seg.length(), c.law.target[2 * i + j], 0.0));
                    for &scale in scales {
                        let mut m = seg.linear_block(scale * k1[i][j], scale * k2[i][j]);
                        (m[1][0], m[1][1]) = (m[1][0] + seg.h_gain() * dk, m[1][1] + seg.h_gain() * dv);
                        // The flow of `[[0, 1], [m10, m11]]` decays iff `m10 < 0` and `m11 < 0`.
                        if !(m[1][0] < 0.0 && m[1][1] < 0.0) {
                            continue;
                        }
                        let growth = (step.step_map)(&m, h).map_or(f64::INFINITY, |phi| spectral_radius(&phi));
                        if !(growth <= 1.0) {
                            let loop_name = if scale == 0.0 { "open-loop plant" } else { "PD loop" };
                            return Some(format!(
                                "the configured fixed step ({} at dt = {h} s) does not follow the loop's flow: on \
                                 segment {i} {component}'s {loop_name}, which decays, one step grows the error by \
                                 {growth:.4} > 1",
                                step.method
                            ));
                        }
                    }
                }
            }
        }
        None
    }

    /// Why the configured h-model is not an admissible h (its own bound does not fit inside
    /// the effective one: an explicit `[uncertainty]` bound or a `scale` below 1), or `None`.
    pub(crate) fn h_outside_bound(&self) -> Option<String> {
        let (stated, own) = (self.effective_bound().0, self.h.bound(self.arm));
        (!bound_covers(&stated, &own)).then(|| h_outside_reason(&stated, &own))
    }

    /// The certificate at `s` times the effective uncertainty, and the problem it reduced
    /// to (`None` when refused before any search: a reason no scaling cures).
    fn certify_at(&self, s: f64, quick: bool) -> Result<(LoopCertificate, Option<LoopProblem>)> {
        let (bound, eta0) = self.effective_bound();
        let (bound, eta0) = (scaled(bound, s), eta0 * s);
        let description = self.controller.describe();
        let parsed = configured(&description);
        let mut base = Base {
            center: Vec::new(),
            bound,
            eta0,
            offset: f64::NAN,
            assumes: self.base_assumes(parsed.as_ref().ok()),
        };
        let c = match parsed {
            Ok(c) => c,
            Err(reason) => {
                return Ok((LoopCertificate::refused(format!("law not certifiable: {reason}"), &base), None));
            }
        };
        let n2 = 2 * self.arm.n_segments();
        if c.law.target.len() != n2 || c.law.feedforward.is_some_and(|f| f.len() != n2) {
            return Err(Error::DimensionMismatch {
                field: "controller target".into(),
                expected: self.arm.n_segments(),
                found: c.law.target.len() / 2,
            });
        }
        let center = match self.center(&c.law) {
            Ok(center) => center,
            Err(e) => {
                let reason = format!("no rest point of the configured loop found near kappa_d ({e})");
                return Ok((LoopCertificate::refused(reason, &base), None));
            }
        };
        base.center = center.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
        let zeros = vec![0.0; n2];
        let tau_c: Vec<f64> = (0..n2).map(|k| c.law.torque(k, center[k], 0.0)).collect();
        let headroom = match c.limit {
            None => None,
            Some(limit) => {
                let need = tau_c.iter().fold(0.0f64, |m, t| m.max(t.abs()));
                if !(need < limit) {
                    let reason = format!("the rest point needs |tau_c| = {need:.3} > torque_limit {limit}");
                    return Ok((LoopCertificate::refused(reason, &base), None));
                }
                Some(tau_c.iter().map(|t| limit - t.abs()).collect())
            }
        };
        let h_d = self.h.eval(self.arm, c.law.target, &zeros);
        let h_c = self.h.eval(self.arm, &center, &zeros);
        let shift = norm((0..n2).map(|k| center[k] - c.law.target[k]));
        let model_shift = norm((0..n2).map(|k| h_c[k] - h_d[k]));
        // Newton's root is a rest point only up to its residual F(c) = c*τ_c + (2/l)h_m(c, 0)
        // − EI* c; in the units of h it is one more constant disturbance, (l/2)·F(c).
        let residual = norm(self.arm.segments().iter().enumerate().flat_map(|(i, s)| {
            let (tau_c, h_c, center) = (&tau_c, &h_c, &center);
            (2 * i..2 * i + 2).map(move |k| {
                let f = s.input_gain() * tau_c[k] + 2.0 / s.length() * h_c[k] - s.effective_stiffness() * center[k];
                0.5 * s.length() * f
            })
        }));
        base.offset = eta0 + bound.eta1() * shift + model_shift + residual;
        if let (Some(t), Some(limit)) = (c.period, c.limit) {
            // Neither argument covers both: the sector argument needs the continuous law and
            // the sampled-data certificate a linear hold. Never certify it as either.
            let reason = format!(
                "sampled loop with torque saturation (T = {t} s, torque_limit {limit}): not covered; \
                 neither the sampled-data nor the sector certificate applies"
            );
            return Ok((LoopCertificate::refused(reason, &base), None));
        }
        let initial = self.initial.as_ref().map(|init| {
            let y = init.as_slice();
            (0..n2).map(|k| [y[k] - center[k], y[n2 + k]]).collect()
        });
        let problem = LoopProblem {
            arm: self.arm.clone(),
            gains: c.law.gains.clone(),
            bound,
            offset: base.offset,
            headroom,
            period: c.period,
            initial,
        };
        let found = match (problem.period, &problem.headroom) {
            (Some(t), _) => sampled(&problem, t),
            (None, None) => continuous(&problem),
            (None, Some(_)) => saturated(&problem, quick),
        };
        let mut cert = match found {
            Err(reason) => LoopCertificate::refused(reason, &base),
            Ok(b) => LoopCertificate {
                certified: true,
                reason: None,
                center: base.center,
                p: b.p,
                rate: b.rate,
                gain: b.gain,
                v_inf: b.v_inf,
                region: b.region,
                bound,
                eta0,
                offset: base.offset,
                assumes: base.assumes,
                applies_to_configured_loop: true,
                violated: Vec::new(),
                margin: f64::NAN,
            },
        };
        if let (true, Some(region)) = (cert.certified, cert.region) {
            cert.assumes.push(Assumption::INITIAL_IN_REGION.to_owned());
            // The scenario's start is part of the configured run: a region that does not hold
            // it certifies other runs, not this one.
            if let Some(init) = &problem.initial {
                let v0 = value_of(&cert.p, init);
                if !(v0 <= region) {
                    cert.certified = false;
                    cert.reason = Some(format!(
                        "the configured initial state lies outside the certified region (V(0) = {v0:.6e} > region {region:.6e})"
                    ));
                    cert.violated.push(Assumption::INITIAL_IN_REGION.to_owned());
                    cert.applies_to_configured_loop = false;
                }
            }
        }
        Ok((cert, Some(problem)))
    }

    /// The idealised checks `[printed, corrected, tight]` for the configured gains and the
    /// effective bound, with `violated` from [`LoopCertifier::idealised_violations`] and
    /// `applies_to_configured_loop` when it is empty.
    ///
    /// # Errors
    /// [`Error::Unsupported`] when the law does not describe itself as a PD law (the
    /// idealised checks need its gains); as [`Certifier::all`].
    pub fn idealised(&self) -> Result<[Certificate; 3]> {
        let violated = self.idealised_violations()?;
        let (description, _) = without_excitation(self.controller.describe());
        let c = configured(&description).map_err(|r| Error::Unsupported(format!("law not certifiable: {r}")))?;
        let mut certs = Certifier::with_gains(self.arm, c.law.gains, self.effective_bound().0)?.all()?;
        for cert in &mut certs {
            cert.violated = violated.iter().map(|v| (*v).to_owned()).collect();
            cert.applies_to_configured_loop = violated.is_empty();
        }
        Ok(certs)
    }

    /// Which of [`Assumption::IDEALISED`] the configured loop breaks (empty: the idealised
    /// checks are about it): "exact feedforward" when `η0 > 0` or the law's torque at rest
    /// at `κ_d` does not balance eq. (2) with the configured h (a linear feedforward on a
    /// plant with h, the literal PD law); "PD law" when a test torque
    /// ([`LawDescription::Excited`]) is added (the checks are then about the law without
    /// it); "continuous-time control" under a zero-order hold; "no saturation" under a
    /// torque limit; "h within the stated bound" when the configured h's own bound does
    /// not fit inside the effective one.
    ///
    /// # Errors
    /// [`Error::Unsupported`] when the law does not describe itself as a PD law.
    pub fn idealised_violations(&self) -> Result<Vec<&'static str>> {
        let (description, excited) = without_excitation(self.controller.describe());
        let c = configured(&description).map_err(|r| Error::Unsupported(format!("law not certifiable: {r}")))?;
        let (bound, eta0) = self.effective_bound();
        let mut violated = Vec::new();
        if excited {
            // A test torque on top of the PD law: the checks are about the law without it.
            violated.push(Assumption::PD_LAW);
        }
        let n2 = 2 * self.arm.n_segments();
        let zeros = vec![0.0; n2];
        let h_d = self.h.eval(self.arm, c.law.target, &zeros);
        let mut worst = 0.0f64;
        let mut size = 0.0f64;
        for (i, s) in self.arm.segments().iter().enumerate() {
            for k in 2 * i..2 * i + 2 {
                let holding = s.effective_stiffness() * c.law.target[k] - 2.0 / s.length() * h_d[k];
                let given = s.input_gain() * c.law.feedforward.map_or(0.0, |f| f[k]);
                worst = worst.max((holding - given).abs());
                size = size.max(holding.abs()).max(given.abs());
            }
        }
        if eta0 > 0.0 || worst > 1e-9 * (1.0 + size) {
            violated.push(Assumption::EXACT_FEEDFORWARD);
        }
        if c.period.is_some() {
            violated.push(Assumption::CONTINUOUS);
        }
        if c.limit.is_some() {
            violated.push(Assumption::NO_SATURATION);
        }
        if !bound_covers(&bound, &self.h.bound(self.arm)) {
            violated.push(Assumption::H_IN_BOUND);
        }
        Ok(violated)
    }

    /// The rest point near the target (from the offset equilibrium of the literal law when
    /// there is no feedforward).
    pub(crate) fn center(&self, law: &LinearLaw<'_>) -> Result<Vec<f64>> {
        let guess = law.rest_guess(self.arm);
        let c = static_equilibrium(self.arm, self.h, &LinearController(*law), &guess)?;
        let flat: Vec<f64> = c.iter().flat_map(|v| [v.x, v.y]).collect();
        for (k, v) in flat.iter().enumerate() {
            require_finite(&format!("center[{k}]"), *v)?;
        }
        Ok(flat)
    }

    /// Without saturation `η0` moves only `v_inf`: the tight check's exact scale on `(η1, η2)`.
    fn margin_unsaturated(&self, p: &LoopProblem) -> f64 {
        match p.certifier(1.0) {
            Ok(c) => c.max_uncertainty_scale().unwrap_or(0.0),
            Err(_) => 0.0,
        }
    }

    /// The largest scale that certifies, by bracketing and bisection on verified runs.
    fn margin_by_bisection(&self, certified_at_one: bool) -> f64 {
        let ok = |s: f64| self.certify_at(s, true).is_ok_and(|(c, _)| c.certified);
        let (bound, eta0) = self.effective_bound();
        if bound.is_zero() && eta0 == 0.0 {
            return if certified_at_one { f64::INFINITY } else { 0.0 };
        }
        let (mut lo, mut hi) = if certified_at_one {
            let mut lo = 1.0;
            loop {
                if lo > 1e6 {
                    return f64::INFINITY;
                }
                if !ok(2.0 * lo) {
                    break (lo, 2.0 * lo);
                }
                lo *= 2.0;
            }
        } else {
            let mut hi = 1.0;
            loop {
                let lo = 0.5 * hi;
                if lo < 1e-6 {
                    return 0.0;
                }
                if ok(lo) {
                    break (lo, hi);
                }
                hi = lo;
            }
        };
        for _ in 0..6 {
            let mid = 0.5 * (lo + hi);
            if ok(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }
}

fn norm(v: impl Iterator<Item = f64>) -> f64 {
    v.map(|x| x * x).sum::<f64>().sqrt()
}

/// The continuous, unsaturated loop: the tight certificate's `P`, re-verified, plus the
/// input-to-state bound.
fn continuous(problem: &LoopProblem) -> std::result::Result<LoopBound, String> {
    let certifier = problem.certifier(1.0).map_err(|e| format!("invalid gains: {e}"))?;
    let tight = certifier.tight().map_err(|e| format!("tight search failed: {e}"))?;
    if !tight.certified {
        return Err(refusal_of(&tight));
    }
    let w = Weights::new(&problem.bound);
    let m = w.parameter(tight.multiplier);
    let ps: Vec<Mat2> = (0..2 * problem.arm.n_segments()).map(|k| *tight.component_matrix(k)).collect();
    finish(problem, &ps, &[1.0], m, &w).ok_or_else(|| "the tight P did not verify".to_owned())
}

/// The sampled loop (zero-order hold, no saturation): the sampled-data certificate of
/// [`certify_sampled`](sampled::certify_sampled) for the class around the center plus the offset as its disturbance
/// bound `d̄` (the same split `w = w_c + d` as the continuous loop). It verifies its own
/// numbers against its returned `P`; it is global.
fn sampled(problem: &LoopProblem, period: f64) -> std::result::Result<LoopBound, String> {
    let plant: Vec<PlantCoefficients> = problem.arm.segments().iter().map(PlantCoefficients::of).collect();
    let gains: Vec<[(f64, f64); 2]> = (0..problem.arm.n_segments()).map(|i| problem.gains.components(i)).collect();
    match sampled::certify_held(&plant, &gains, &problem.bound, problem.offset, period) {
        Ok(SampledVerdict::Certified(c)) => {
            Ok(LoopBound { p: c.p, rate: c.rate, gain: c.gain, v_inf: c.v_inf, region: None })
        }
        Ok(SampledVerdict::Refused { reason, .. }) => Err(reason),
        Err(e) => Err(format!("sampled-data certificate at T = {period} s: {e}")),
    }
}

/// One line for an uncertified idealised certificate.
pub(crate) fn refusal_of(c: &Certificate) -> String {
    match &c.failure {
        Some(Failure::NominalUnstable { segment, component, slowest_decay }) => {
            let which = component.as_ref().map_or(String::new(), |c| format!(" {c}"));
            format!("nominal loop unstable: segment {segment}{which} decays at {slowest_decay:.4} <= 0")
        }
        Some(Failure::UncertaintyTooLarge { max_eta_scale: Some(s) }) => {
            format!("uncertainty too large: (eta1, eta2) certify only up to {s:.4} times the bound")
        }
        Some(Failure::UncertaintyTooLarge { max_eta_scale: None }) => "uncertainty too large".to_owned(),
        Some(Failure::ConditionsViolated) => "conditions violated".to_owned(),
        Some(Failure::NotApplicable { reason }) => reason.clone(),
        Some(Failure::VerificationFailed { .. }) | None => "no certificate verified".to_owned(),
    }
}

/// The sector vertices `λ ∈ {α, 1}` of a saturated loop.
fn vertices(alpha: f64) -> Vec<f64> {
    if alpha >= 1.0 { vec![1.0] } else { vec![alpha, 1.0] }
}

/// `α` tried for a region-of-attraction certificate (1 = the linear zone only).
const ALPHAS: [f64; 6] = [1.0, 0.5, 0.25, 0.1, 0.04, 0.015];

/// A saturated loop. Without a known initial state: the global sector certificate if one
/// exists, else the best-rate region. With one: the best rate among the certificates whose
/// region holds it (the global one always does), else the widest region. `any` stops at
/// the first certificate found (the margin search only needs the verdict).
fn saturated(problem: &LoopProblem, any: bool) -> std::result::Result<LoopBound, String> {
    let global = sector(problem, 0.0);
    if global.is_some() && (any || problem.initial.is_none()) {
        return global.ok_or_else(String::new);
    }
    let holds_initial =
        |b: &LoopBound| problem.initial.as_ref().is_none_or(|x| b.region.is_none_or(|r| value_of(&b.p, x) <= r));
    let mut found: Vec<LoopBound> = Vec::new();
    for &a in &ALPHAS {
        if let Some(b) = sector(problem, a) {
            let done = any && holds_initial(&b);
            found.push(b);
            if done {
                break;
            }
        }
    }
    found.extend(global);
    if found.is_empty() {
        return Err(format!(
            "torque saturation: no sector certificate found, neither global nor on a region (alpha down to {})",
            ALPHAS[ALPHAS.len() - 1]
        ));
    }
    found.sort_by(|a, b| b.rate.total_cmp(&a.rate));
    if let Some(init) = &problem.initial {
        if let Some(i) = found.iter().position(|b| b.region.is_none_or(|r| value_of(&b.p, init) <= r)) {
            return Ok(found.swap_remove(i));
        }
        let widest = (0..found.len())
            .max_by(|&i, &j| found[i].region.unwrap_or(0.0).total_cmp(&found[j].region.unwrap_or(0.0)))
            .unwrap_or(0);
        return Ok(found.swap_remove(widest));
    }
    Ok(found.swap_remove(0))
}

/// `V` of per-component `(e, ė)` rows.
fn value_of(p: &[[Mat2; 2]], x: &[[f64; 2]]) -> f64 {
    x.iter()
        .enumerate()
        .map(|(k, z)| {
            let m = &p[k / 2][k % 2];
            m[0][0] * z[0] * z[0] + 2.0 * m[0][1] * z[0] * z[1] + m[1][1] * z[1] * z[1]
        })
        .sum()
}

/// A common `P` per component loop for the sector vertices `{alpha, 1}`, verified (`None`
/// when none certifies).
fn sector(problem: &LoopProblem, alpha: f64) -> Option<LoopBound> {
    let lambdas = vertices(alpha);
    let w = Weights::new(&problem.bound);
    let q_of = |m: f64| w.q(m);
    // Starting points: the tight certificates of the vertex loops.
    let mut starts: Vec<(f64, Vec<Mat2>)> = Vec::new();
    for &l in &lambdas {
        if let Ok(c) = problem.certifier(l) {
            if let Ok(t) = c.tight() {
                if t.certified {
                    let ps = (0..2 * problem.arm.n_segments()).map(|k| *t.component_matrix(k)).collect();
                    starts.push((w.parameter(t.multiplier), ps));
                }
            }
        }
    }
    let mut ms: Vec<f64> = starts.iter().map(|s| s.0).collect();
    if let Some((lo, hi)) = w.range() {
        ms.extend((1..4).map(|k| lo + (hi - lo) * k as f64 / 4.0));
    } else {
        ms.push(w.fixed());
    }
    // Per component (flat layout), the vertex loops.
    let at: Vec<Vec<SegmentLoop>> = lambdas.iter().map(|&l| problem.components(l)).collect();
    let segs: Vec<Vec<(f64, f64)>> =
        (0..2 * problem.arm.n_segments()).map(|k| at.iter().map(|c| (c[k].a0(), c[k].a1())).collect()).collect();
    let b2: Vec<f64> = problem.components(1.0).iter().map(SegmentLoop::b2).collect();
    let mut best: Option<(f64, f64, Vec<Mat2>)> = None;
    for &m in &ms {
        let q = q_of(m);
        let mut ps = Vec::with_capacity(segs.len());
        let mut worst = f64::INFINITY;
        for (i, verts) in segs.iter().enumerate() {
            // Distinct component loops only: reuse an identical earlier one.
            if let Some(j) = (0..i).find(|&j| segs[j] == *verts && b2[j] == b2[i]) {
                let p: Mat2 = ps[j];
                ps.push(p);
                continue;
            }
            let mut cands: Vec<Mat2> = starts.iter().map(|s| s.1[i]).collect();
            for &(a0, a1) in verts {
                cands.extend(lyapunov_candidate(a0, a1, 0.0));
            }
            let score = |p: &Mat2| certified_sigma(p, verts, b2[i], w.s, q).0;
            let (sg, p) = optimise_shape(&cands, score);
            worst = worst.min(sg);
            ps.push(p);
        }
        if worst > best.as_ref().map_or(0.0, |b| b.0) {
            best = Some((worst, m, ps));
        }
    }
    let (_, m, ps) = best?;
    // Scale each P to the unit multiplier (the scale its own search found).
    let q = q_of(m);
    let scaled: Vec<Mat2> = ps
        .iter()
        .zip(&segs)
        .zip(&b2)
        .map(|((p, verts), b)| {
            let (_, u) = certified_sigma(p, verts, *b, w.s, q);
            let t = if w.s > 0.0 && q.0.max(q.1) > 0.0 { w.s * u } else { 1.0 / sym2_eigenvalues(p).1 };
            p.map(|r| r.map(|v| v * t))
        })
        .collect();
    finish(problem, &scaled, &lambdas, m, &w)
}

/// Nelder–Mead on the shape of `P = LLᵀ`, `L = [[1, 0], [x, e^y]]`, from the best of
/// `cands`; returns the best score and `P`.
pub(crate) fn optimise_shape(cands: &[Mat2], score: impl Fn(&Mat2) -> f64) -> (f64, Mat2) {
    let shape = |v: [f64; 2]| -> Mat2 {
        let z = v[1].exp();
        [[1.0, v[0]], [v[0], v[0] * v[0] + z * z]]
    };
    let coords = |p: &Mat2| -> Option<[f64; 2]> {
        let x = p[0][1] / p[0][0];
        let z2 = p[1][1] / p[0][0] - x * x;
        (p[0][0] > 0.0 && z2 > 0.0 && x.is_finite()).then(|| [x, 0.5 * z2.ln()])
    };
    let f = |v: [f64; 2]| {
        let s = score(&shape(v));
        if s.is_nan() { f64::NEG_INFINITY } else { s }
    };
    let mut best = ([0.0, 0.0], f64::NEG_INFINITY);
    for c in cands {
        if let Some(v) = coords(c) {
            let s = f(v);
            if s > best.1 {
                best = (v, s);
            }
        }
    }
    if best.1 == f64::NEG_INFINITY {
        best = ([0.0, 0.0], f([0.0, 0.0]));
    }
    // Nelder–Mead (maximising), a few restarts with shrinking simplex.
    let mut x0 = best.0;
    for step in [1.0, 0.2] {
        let scale = [step * x0[0].abs().max(0.1), step];
        let mut simplex = [x0, [x0[0] + scale[0], x0[1]], [x0[0], x0[1] + scale[1]]];
        let mut vals = simplex.map(f);
        for _ in 0..80 {
            let mut idx = [0, 1, 2];
            idx.sort_by(|&a, &b| vals[b].total_cmp(&vals[a]));
            let (bi, mi, wi) = (idx[0], idx[1], idx[2]);
            let c = [(simplex[bi][0] + simplex[mi][0]) / 2.0, (simplex[bi][1] + simplex[mi][1]) / 2.0];
            let at = |t: f64| [c[0] + t * (simplex[wi][0] - c[0]), c[1] + t * (simplex[wi][1] - c[1])];
            let r = at(-1.0);
            let fr = f(r);
            if fr > vals[bi] {
                let e = at(-2.0);
                let fe = f(e);
                (simplex[wi], vals[wi]) = if fe > fr { (e, fe) } else { (r, fr) };
            } else if fr > vals[mi] {
                (simplex[wi], vals[wi]) = (r, fr);
            } else {
                let k = at(0.5);
                let fk = f(k);
                if fk > vals[wi] {
                    (simplex[wi], vals[wi]) = (k, fk);
                } else {
                    for j in [mi, wi] {
                        simplex[j] = [
                            simplex[bi][0] + 0.5 * (simplex[j][0] - simplex[bi][0]),
                            simplex[bi][1] + 0.5 * (simplex[j][1] - simplex[bi][1]),
                        ];
                        vals[j] = f(simplex[j]);
                    }
                }
            }
        }
        for j in 0..3 {
            if vals[j] > best.1 {
                best = (simplex[j], vals[j]);
            }
        }
        x0 = best.0;
    }
    (best.1, shape(best.0))
}

/// Every number of the certificate from the given `P_k` (one per component, flat layout,
/// unit multiplier) and vertex set: the verification. `None` when they do not certify a
/// positive rate, or a region cannot contain the offset's floor.
fn finish(problem: &LoopProblem, ps: &[Mat2], lambdas: &[f64], m: f64, w: &Weights) -> Option<LoopBound> {
    let q = w.q(m);
    let n = problem.arm.n_segments();
    if ps.len() != 2 * n {
        return None;
    }
    let loops = problem.components(1.0);
    let at: Vec<Vec<SegmentLoop>> = lambdas.iter().map(|&l| problem.components(l)).collect();
    let mut sigma = f64::INFINITY;
    let mut beta = 0.0f64;
    let mut gram = Vec::with_capacity(2 * n);
    for (k, p) in ps.iter().enumerate() {
        let verts: Vec<(f64, f64)> = at.iter().map(|c| (c[k].a0(), c[k].a1())).collect();
        let b2 = loops[k].b2();
        let loop_sigma = if problem.bound.class().is_componentwise() && !problem.bound.is_zero() {
            // The exact per-component worst case: scale-free, and at least the stacked σ.
            at.iter().map(|c| component_sigma(p, &c[k], &problem.bound)).fold(f64::INFINITY, f64::min)
        } else {
            sigma_at_unit_multiplier(p, &verts, b2, w.s, q)
        };
        sigma = sigma.min(loop_sigma);
        beta = beta.max(b2 * b2 * p[1][1]);
        // K P⁻¹ Kᵀ with K = (k1, k2) of the component.
        let (k1, k2) = (loops[k].k1, loops[k].k2);
        let det = p[0][0] * p[1][1] - p[0][1] * p[0][1];
        gram.push((k1 * k1 * p[1][1] - 2.0 * k1 * k2 * p[0][1] + k2 * k2 * p[0][0]) / det);
    }
    if !(sigma > 0.0 && sigma.is_finite() && beta.is_finite()) {
        return None;
    }
    let offset = problem.offset;
    if !(offset >= 0.0 && offset.is_finite()) {
        return None;
    }
    let r = beta.sqrt() * offset / sigma;
    let region = match (&problem.headroom, lambdas.iter().copied().fold(1.0, f64::min)) {
        (None, _) => None,
        (Some(_), a) if a <= 0.0 => None,
        (Some(room), a) => {
            let mut reg = f64::INFINITY;
            for (k, h) in room.iter().enumerate() {
                let g = gram[k];
                if !(g > 0.0 && g.is_finite()) {
                    return None;
                }
                reg = reg.min((h / a).powi(2) / g);
            }
            // Invariance needs the floor strictly inside; keep a relative safety factor.
            if !(r * r < reg * (1.0 - 1e-9)) {
                return None;
            }
            Some(reg)
        }
    };
    let (gain, v_inf) = if offset == 0.0 { (1.0, 0.0) } else { (2.0, 2.0 * r * r) };
    Some(LoopBound { p: ps.chunks_exact(2).map(|c| [c[0], c[1]]).collect(), rate: 2.0 * sigma, gain, v_inf, region })
}

/// The spectral radius of a 2×2 matrix (NaN entries give NaN).
fn spectral_radius(m: &[[f64; 2]; 2]) -> f64 {
    let (tr, det) = (m[0][0] + m[1][1], m[0][0] * m[1][1] - m[0][1] * m[1][0]);
    let disc = tr * tr - 4.0 * det;
    if disc >= 0.0 {
        let r = disc.sqrt();
        ((tr + r) / 2.0).abs().max(((tr - r) / 2.0).abs())
    } else {
        det.sqrt()
    }
}
