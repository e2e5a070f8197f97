//! The sampled-data certificate: the PD loop of eq. (15) run by a digital controller that
//! samples `(κ, κ̇)` every `T` seconds and holds the torque in between (zero-order hold,
//! [`Sampled`](crate::control::Sampled)).
//!
//! # The loop
//!
//! Per curvature component, with `x = (e, ė)` the error from the loop's centre, the plant
//! (eq. 2) between samples `t_k = kT` is
//!
//! ```text
//! ẋ = A x + B_u u_k + B w,   A = [[0, 1], [−EI*/I_p, −b/I_p]],  B_u = (0, c*/I_p),  B = (0, 2/(l I_p)),
//! u_k = −k1 e(t_k) − k2 ė(t_k)  (held),          w = Δh + d,
//! ```
//!
//! `Δh` in the uncertainty class (stacked whole-arm norms) and `d` a disturbance with
//! `‖d(t)‖ ≤ d̄` (stacked, any time dependence: a constant offset is the case the loop
//! certificate needs). The per-component classes are handled through the stacked class
//! they imply (`component-sum` ⟹ `Sum`, `component-both` ⟹ `Both`): sound, possibly
//! conservative. With the held state `x_k` appended, `ξ = (x, x_k)` obeys the
//! time-invariant `ξ̇ = F ξ + G w`, `F = [[A, −B_u K], [0, 0]]`, `G = (B, 0)`, `K = (k1, k2)`,
//! and a sample resets `ξ ← (x, x)`. For `w = 0` one period maps `x_k` to
//! `x_{k+1} = Φ_T x_k`, `Φ_T = [I 0] e^{FT} [I; I]`: the loop is stable iff `ρ(Φ_T) < 1`, and
//! no quadratic `V` can decay faster than `V_{k+1} ≤ ρ(Φ_T)² V_k`, so **no certified rate
//! exceeds `−2 ln ρ(Φ_T)/T`** (the certifier also caps it there). When `ρ(Φ_T) ≥ 1` the loop
//! is refused: "sampled loop unstable at T = … s (ρ = …)".
//!
//! # The certificate
//!
//! `V = Σ_i Σ_c x_icᵀ S_ic x_ic` with one `S ≻ 0` per hold: a hold is one component's loop,
//! and both components of a segment share one `S_i` when they share their gains (a segment
//! whose θ and q gains differ has two holds). Everything below is per hold and summed over
//! components, so `r`, `μ` and `κ` are maxima over the holds.
//!
//! **One period (lifting).** The class gives, with the S-procedure multiplier of the tight
//! check (`θ` or `ρ`, [theory §5](crate::theory#5-the-tight-certificate)), `‖Δh‖² ≤ Σ_k x_kᵀ Q x_k`,
//! `Q = diag(q1, q2)`; Young's inequality with a split `ε > 0` then gives
//! `‖w‖² ≤ Σ_k x_kᵀ Q̂ x_k + c_d`, `Q̂ = (1+ε) Q`, `c_d = (1+1/ε) d̄²` (with `Q = 0`:
//! `Q̂ = 0`, `c_d = d̄²`). Per component let `P(t)` solve the Riccati differential equation
//! of the finite-horizon game
//!
//! ```text
//! −Ṗ = P F + Fᵀ P + Q̂₄ + P G Gᵀ P   on [0, T],   P(T) = diag(S, 0),   Q̂₄ = diag(Q̂, 0).
//! ```
//!
//! Completing the square, `d/dt ξᵀPξ = |w|² − ξᵀQ̂₄ξ − |w − GᵀPξ|² ≤ |w|² − ξᵀQ̂₄ξ` for every
//! input `w`, so summed over all components the supply is `≥ −c_d` and
//!
//! ```text
//! Σ ξ(t)ᵀP(t)ξ(t) ≤ Σ x_kᵀ S′ x_k + c_d t,   S′ = [I I] P(0) [I; I],   0 ≤ t ≤ T.      (★)
//! ```
//!
//! At `t = T`: `V_{k+1} ≤ r V_k + c_d T` with `r = max_i λmax(S_i^{-1/2} S′_i S_i^{-1/2})`,
//! hence `V_k ≤ r^k V_0 + c_d T/(1 − r)` and the V-rate is `−ln r / T`. `P(0)` comes from the
//! Hamiltonian flow `[X; Y](t) = e^{H(t−T)} [I; P(T)]`, `P = Y X⁻¹`,
//! `H = [[F, GGᵀ], [−Q̂₄, −Fᵀ]]`, stepped in `n` sub-intervals with the exponential of each
//! (Padé, scaling and squaring), and **again** with `2n`; the larger ratio, inflated by
//! eight times the discrepancy and a relative `10⁻¹⁰`, is the `r` used. That `P` exists on
//! all of `[0, T]` (no finite escape, which would make (★) void) is proved by a
//! super-solution `Π(t) ⪰ P(t)`, `Π(T) ⪰ P(T)`, `−Π̇ ⪰ ΠF + FᵀΠ + Q̂₄ + ΠGGᵀΠ`: either
//! piecewise linear through the solution of the same equation with inflated data (`Q̂₄`
//! raised by a fraction and a multiple of `I`), checked at both ends of every piece (the
//! right side is matrix-convex in `Π`, so the ends cover the piece), or
//! `Π(t) = e^{2λ(T−t)}(P(T) + αI)` with `ΠF + FᵀΠ − 2λΠ + Q̂₄/c + cΠGGᵀΠ ⪯ 0` at `c = 1` and
//! `c = e^{2λT}` (matrix-convex in `c`). By the comparison theorem for Riccati differential
//! equations `L(t) ⪯ P(t) ⪯ Π(t)`, `L(t) = e^{Fᵀ(T−t)}P(T)e^{F(T−t)}`. When neither proof
//! succeeds the loop is refused (this is what limits the certificate with uncertainty at
//! long periods: it is sound, not tight, there).
//!
//! **Between samples.** With uncertainty, `ξᵀL(t)ξ = |y|²_S` where
//! `y = e^{As}x(t) − Γ_s K x_k` (`s = T − t`, `Γ_s = ∫₀ˢ e^{Ar}dr B_u`) is the state the
//! nominal hold would reach at `T`; inverting, `x(t) = e^{−As}y + (∫₀ˢ e^{−Ar}dr) B_u K x_k`,
//! so `|x(t)|_S ≤ e^{μT}|y|_S + κ |x_k|_S` with `μ = max(0, λmax(S^{-1/2}(−AᵀS − SA)/2 S^{-1/2}))`
//! (the logarithmic norm of `−A` in the `S`-metric) and `κ = (e^{μT} − 1)/μ · ‖B_u K‖_S`,
//! `‖B_u K‖_S = √(B_uᵀ S B_u · K S⁻¹ Kᵀ)`. With (★), `|y|² ≤ ξᵀPξ`, Young with the best
//! weight, and `a = e^{μT}√r`, `b = κ` (worst segment):
//! `V(t) ≤ (a + b)² V_k + (1 + b/a) e^{2μT} c_d T`. Without any input (`Δh ≡ 0`, `d̄ = 0`)
//! the intersample map is exact, `x(t) = M(t) x_k`, `M(t) = [I 0] e^{Ft} [I; I]`, and
//! `sup_t ‖M(t)‖_S` is bounded by its maximum on a grid of 256 points plus the grid step
//! times the Lipschitz bound `e^{μ₊T}‖A − B_uK‖_S` of `M` (`μ₊` the log norm of `A`).
//!
//! **The claim.** With `G² ` the intersample factor (`(a + b)²`, or `sup ‖M‖²_S`) and
//! `r^k ≤ e^{−rate·t}/r` for `t ∈ [t_k, t_{k+1})`:
//!
//! ```text
//! V(t) ≤ gain · e^{−rate·t} · V(0) + v_inf,   rate = −ln r / T,   gain = max(1, G²/r),
//! v_inf = (a + b)² c_d T/(1 − r) + (1 + b/a) e^{2μT} c_d T.
//! ```
//!
//! Every returned number is recomputed from the returned `S_i` by the verification above,
//! never taken from the search that found them.
//!
//! # The search
//!
//! Per multiplier (coarse grid and golden section, as in the tight check), per segment:
//! candidates `S̃` from the nominal discrete Lyapunov equation `S − Φ̃ᵀSΦ̃ = I`,
//! `Φ̃ = Φ_T/√r₀` for `r₀` slightly above `ρ²`, and from the continuous tight Riccati
//! solution; each rescaled optimally (`S = u S̃`, the game is not homogeneous in `S`), then
//! refined by a few value-iteration steps `S ← S′/r`. With `d̄ > 0` the rate and `v_inf`
//! trade against each other: the split `ε` (and, without class uncertainty, the scale `u`)
//! is the one with the smallest `v_inf`, relative to `λmax(S)`, among those whose rate is
//! within [`RATE_FRACTION`] of the best.

use nalgebra::{Matrix2, Matrix4, SMatrix, Vector2, Vector4};

use crate::error::{Result, require_finite, require_non_negative, require_positive};
use crate::model::{Segment, UncertaintyBound};
use crate::stability::Multiplier;
use crate::stability::hinf::{component_peak, component_riccati};
use crate::stability::tight::{Mat2, Weights, relative_max_eigenvalue, search_1d};

type Mat8 = SMatrix<f64, 8, 8>;

/// With a disturbance bound `d̄ > 0`, the certificate accepts any rate at least this
/// fraction of the best one it finds and, among those, takes the smallest `v_inf`.
pub const RATE_FRACTION: f64 = 0.99;

/// Grid points of the exact intersample bound without inputs.
const INTERSAMPLE_GRID: usize = 256;
/// Value-iteration refinements per segment.
const REFINE: usize = 8;

/// One segment's coefficients of eq. (2) as the sampled loop sees them: plain numbers, so a
/// caller may fold a linearised h-model into `effective_stiffness` (`EI*`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantCoefficients {
    /// `I_p` (finite, > 0).
    pub inertia_density: f64,
    /// `b` (finite).
    pub damping: f64,
    /// `EI*` (finite; may be ≤ 0).
    pub effective_stiffness: f64,
    /// `c*` (finite).
    pub input_gain: f64,
    /// `l` (finite, > 0).
    pub length: f64,
}

impl PlantCoefficients {
    /// The coefficients of `segment` (eqs. 2, 4, 5).
    pub fn of(segment: &Segment) -> Self {
        PlantCoefficients {
            inertia_density: segment.inertia_density(),
            damping: segment.damping(),
            effective_stiffness: segment.effective_stiffness(),
            input_gain: segment.input_gain(),
            length: segment.length(),
        }
    }

    fn validate(&self, i: usize) -> Result<()> {
        require_positive(&format!("plant[{i}].inertia_density"), self.inertia_density)?;
        require_finite(&format!("plant[{i}].damping"), self.damping)?;
        require_finite(&format!("plant[{i}].effective_stiffness"), self.effective_stiffness)?;
        require_finite(&format!("plant[{i}].input_gain"), self.input_gain)?;
        require_positive(&format!("plant[{i}].length"), self.length)?;
        Ok(())
    }
}

/// A verified sampled-data certificate (see the [module docs](self)): for every admissible
/// `Δh`, every disturbance `‖d(t)‖ ≤ d̄` and every initial state, the sampled loop obeys
/// `V(t) ≤ gain·e^{−rate·t}·V(0) + v_inf` for all `t ≥ 0`, sampling starting at `t = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledCertificate {
    /// The sampling period `T`.
    pub period: f64,
    /// `max_i ρ(Φ_T,i)`, the spectral radius of the nominal one-period map.
    pub spectral_radius: f64,
    /// `−2 ln ρ(Φ_T)/T`: no rate can exceed it.
    pub rate_limit: f64,
    /// Per segment, `[P_θ, P_q]` (equal unless the segment's θ and q gains differ).
    pub p: Vec<[Mat2; 2]>,
    /// The V-rate (`> 0`, `≤ rate_limit`).
    pub rate: f64,
    /// The factor `≥ 1` covering the intersample excursion.
    pub gain: f64,
    /// The ultimate bound of `V` (in units of the returned, unnormalised `P`); `0` when
    /// `d̄ = 0`.
    pub v_inf: f64,
    /// The per-period contraction `r = e^{−rate·T}`.
    pub contraction: f64,
    /// The S-procedure multiplier used (none without class uncertainty).
    pub multiplier: Option<Multiplier>,
}

/// The outcome of [`certify_sampled`].
#[derive(Debug, Clone, PartialEq)]
pub enum SampledVerdict {
    /// A verified certificate.
    Certified(SampledCertificate),
    /// No certificate: `reason` names the effect that defeats it.
    Refused {
        /// One line, e.g. "sampled loop unstable at T = 0.08 s (ρ = 1.42)".
        reason: String,
        /// `max_i ρ(Φ_T,i)` (`NaN` if it could not be computed).
        spectral_radius: f64,
    },
}

impl SampledVerdict {
    /// The certificate, if any.
    pub fn certificate(&self) -> Option<&SampledCertificate> {
        match self {
            SampledVerdict::Certified(c) => Some(c),
            SampledVerdict::Refused { .. } => None,
        }
    }
}

/// The sampled-data certificate of the PD loop `u_k = −k1 e(t_k) − k2 ė(t_k)` held over
/// `[t_k, t_k + period)`, on the segments `plant`, for `Δh` in `bound` (around the loop's
/// centre) plus a disturbance of stacked norm `≤ offset_bound` (in the units of `h`). See
/// the [module docs](self) for the derivation and what is verified.
///
/// # Errors
/// [`Error::InvalidParameter`](crate::Error::InvalidParameter) naming the field for a
/// non-finite coefficient or gain, `I_p`, `l` or `period` not > 0, or a negative
/// `offset_bound`; [`Error::NoSegments`](crate::Error::NoSegments) for an empty `plant`.
pub fn certify_sampled(
    plant: &[PlantCoefficients],
    k1: f64,
    k2: f64,
    bound: &UncertaintyBound,
    offset_bound: f64,
    period: f64,
) -> Result<SampledVerdict> {
    require_finite("k1", k1)?;
    require_finite("k2", k2)?;
    certify_held(plant, &vec![[(k1, k2); 2]; plant.len()], bound, offset_bound, period)
}

/// [`certify_sampled`] with each component's own `(k1, k2)` (`gains[i] = [(k1θ, k2θ),
/// (k1q, k2q)]` on `plant[i]`). Every hold is one component's loop at its gains and the
/// argument of the module docs sums over components, so a component with gains of its own
/// is one more hold with its own `S`; components equal in plant and gains share one.
pub(crate) fn certify_held(
    plant: &[PlantCoefficients],
    gains: &[[(f64, f64); 2]],
    bound: &UncertaintyBound,
    offset_bound: f64,
    period: f64,
) -> Result<SampledVerdict> {
    if plant.is_empty() {
        return Err(crate::Error::NoSegments);
    }
    for (i, c) in plant.iter().enumerate() {
        c.validate(i)?;
    }
    if gains.len() != plant.len() {
        return Err(crate::Error::DimensionMismatch {
            field: "gains".into(),
            expected: plant.len(),
            found: gains.len(),
        });
    }
    for (i, row) in gains.iter().enumerate() {
        for &(k1, k2) in row {
            require_finite(&format!("k1[{i}]"), k1)?;
            require_finite(&format!("k2[{i}]"), k2)?;
        }
    }
    require_non_negative("offset_bound", offset_bound)?;
    require_positive("period", period)?;
    // The component loops, flat layout `k = 2i + c`.
    let gain = |k: usize| gains[k / 2][k % 2];
    let same = |k: usize, j: usize| plant[k / 2] == plant[j / 2] && gain(k) == gain(j);
    let distinct: Vec<usize> = (0..2 * plant.len()).filter(|&k| !(0..k).any(|j| same(k, j))).collect();
    let holds: Vec<Hold> = distinct.iter().map(|&k| Hold::new(&plant[k / 2], gain(k).0, gain(k).1, period)).collect();
    let rho = holds.iter().map(Hold::spectral_radius).fold(0.0, f64::max);
    let refuse = |reason: String| Ok(SampledVerdict::Refused { reason, spectral_radius: rho });
    if !rho.is_finite() {
        return refuse(format!("sampled loop at T = {period} s: one-period map is not finite"));
    }
    if rho >= 1.0 {
        return refuse(format!("sampled loop unstable at T = {period} s (ρ = {rho:.3})"));
    }
    // An unstable open loop held for long (λT large) makes `Φ_T` the difference of two huge
    // terms: its rounding error, about ε‖e^{FT}‖, is no longer small against 1 − ρ, and the
    // two exponentials above share it, so their agreement proves nothing. Refuse rather
    // than certify numbers that rounding decides.
    let growth = holds.iter().map(|h| h.growth).fold(0.0, f64::max);
    if growth > MAX_GROWTH || ROUNDING * growth > 1e-3 * (1.0 - rho) {
        return refuse(format!(
            "sampled loop at T = {period} s: the one-period map is too ill-conditioned to certify (‖e^(FT)‖ = {growth:.1e}; a shorter period or a stabler open loop)"
        ));
    }
    let w = Weights::new(bound);
    let class_free = w.range().is_none() && {
        let q = w.q(w.fixed());
        q.0 == 0.0 && q.1 == 0.0
    };
    let found = if class_free && offset_bound == 0.0 {
        nominal(&holds)
    } else {
        uncertain(&holds, &w, class_free, offset_bound)
    };
    let Some(mut cert) = found else {
        return refuse(format!(
            "sampled loop at T = {period} s (ρ = {rho:.3}): uncertainty too large for a sampled-data certificate"
        ));
    };
    let of = |k: usize| cert.p[distinct.iter().position(|&j| same(k, j)).unwrap_or(0)][0];
    cert.p = (0..plant.len()).map(|i| [of(2 * i), of(2 * i + 1)]).collect();
    Ok(SampledVerdict::Certified(cert))
}

/// The largest `‖e^{FT}‖_F` certified, so that the rounding error of `Φ_T` stays below
/// `ROUNDING·MAX_GROWTH = 10⁻⁶` however the exponential is computed.
const MAX_GROWTH: f64 = 1e8;

/// A generous relative rounding error of the 4×4 exponential (about 50 ulps); `Φ_T` is
/// certified only where `ROUNDING·‖e^{FT}‖` is below a thousandth of `1 − ρ`.
const ROUNDING: f64 = 1e-14;

/// One distinct segment's hold: `A`, `F`, `Φ_T`, and the inputs.
#[derive(Debug, Clone)]
struct Hold {
    a: Matrix2<f64>,
    f: Matrix4<f64>,
    bu: f64,
    bw: f64,
    k: Vector2<f64>,
    period: f64,
    /// `Φ_T` from one exponential, and again from 8 steps of `e^{FT/8}`.
    phi: [Matrix2<f64>; 2],
    /// `‖e^{FT}‖_F`: how much rounding `Φ_T = [I 0] e^{FT} [I; I]` can lose to cancellation.
    growth: f64,
}

/// `[I 0] E [I; I]` for a 4×4 `E`: the held-input map of one period.
fn one_period(e: &Matrix4<f64>) -> Matrix2<f64> {
    e.fixed_view::<2, 2>(0, 0) + e.fixed_view::<2, 2>(0, 2)
}

fn to_arr(m: &Matrix2<f64>) -> Mat2 {
    [[m[(0, 0)], 0.5 * (m[(0, 1)] + m[(1, 0)])], [0.5 * (m[(0, 1)] + m[(1, 0)]), m[(1, 1)]]]
}

fn from_arr(p: &Mat2) -> Matrix2<f64> {
    Matrix2::new(p[0][0], p[0][1], p[1][0], p[1][1])
}

/// `λmax(S^{-1/2} M S^{-1/2})` for symmetric `M`, `S ≻ 0` (`None` when `S` is not safely
/// positive definite).
fn rel_max(m: &Matrix2<f64>, s: &Matrix2<f64>) -> Option<f64> {
    relative_max_eigenvalue(&to_arr(m), &to_arr(s)).map(|(mu, _, _)| mu)
}

impl Hold {
    fn new(c: &PlantCoefficients, k1: f64, k2: f64, period: f64) -> Self {
        let ip = c.inertia_density;
        let a = Matrix2::new(0.0, 1.0, -c.effective_stiffness / ip, -c.damping / ip);
        let bu = c.input_gain / ip;
        let mut f = Matrix4::zeros();
        f.fixed_view_mut::<2, 2>(0, 0).copy_from(&a);
        f[(1, 2)] = -bu * k1;
        f[(1, 3)] = -bu * k2;
        let exp_ft = (f * period).exp();
        let whole = one_period(&exp_ft);
        let eighth = (f * (period / 8.0)).exp();
        let mut e = Matrix4::identity();
        for _ in 0..8 {
            e = eighth * e;
        }
        Hold {
            a,
            f,
            bu,
            bw: 2.0 / (c.length * ip),
            k: Vector2::new(k1, k2),
            period,
            phi: [whole, one_period(&e)],
            growth: exp_ft.norm(),
        }
    }

    fn spectral_radius(&self) -> f64 {
        self.phi.iter().map(spectral_radius2).fold(0.0, f64::max)
    }

    /// The continuous closed loop's `(a0, a1)`: `A − B_u K = [[0, 1], [−a0, −a1]]`.
    fn closed_loop(&self) -> (f64, f64) {
        (-(self.a[(1, 0)] - self.bu * self.k[0]), -(self.a[(1, 1)] - self.bu * self.k[1]))
    }

    /// `μ = λmax(S^{-1/2}(MᵀS + SM)/2 S^{-1/2})`: the log norm of `M` in the `S`-metric.
    fn log_norm(m: &Matrix2<f64>, s: &Matrix2<f64>) -> Option<f64> {
        rel_max(&((m.transpose() * s + s * m) * 0.5), s)
    }

    /// `sup_{0 ≤ t ≤ T} ‖M(t)‖_S` for the input-free hold `M(t) = [I 0] e^{Ft} [I; I]`: the
    /// grid maximum plus step × Lipschitz bound (module docs).
    fn exact_intersample(&self, s: &Matrix2<f64>) -> Option<f64> {
        let h = self.period / INTERSAMPLE_GRID as f64;
        let step = (self.f * h).exp();
        let mut e = Matrix4::identity();
        let mut best = 1.0f64; // t = 0: M = I.
        for _ in 0..INTERSAMPLE_GRID {
            e = step * e;
            let m = one_period(&e);
            best = best.max(rel_max(&(m.transpose() * s * m), s)?.max(0.0).sqrt());
        }
        let mu_a = Self::log_norm(&self.a, s)?.max(0.0);
        let acl = self.a - Vector2::new(0.0, self.bu) * self.k.transpose();
        let lip = (mu_a * self.period).exp() * rel_max(&(acl.transpose() * s * acl), s)?.max(0.0).sqrt();
        let g = best + h * lip;
        g.is_finite().then_some(g)
    }

    /// `(μ, κ)` of the intersample bound with inputs (module docs).
    fn intersample_terms(&self, s: &Matrix2<f64>) -> Option<(f64, f64)> {
        let mu = Self::log_norm(&(-self.a), s)?.max(0.0);
        let si = s.try_inverse()?;
        let bsb = self.bu * self.bu * s[(1, 1)];
        let ksk = (self.k.transpose() * si * self.k)[(0, 0)];
        let norm = (bsb.max(0.0) * ksk.max(0.0)).sqrt();
        let t = self.period;
        let integral = if mu * t > 1e-12 { (mu * t).exp_m1() / mu } else { t };
        let kappa = integral * norm;
        (mu.is_finite() && kappa.is_finite()).then_some((mu, kappa))
    }
}

/// Spectral radius of a real 2×2 matrix.
fn spectral_radius2(m: &Matrix2<f64>) -> f64 {
    let tr = m[(0, 0)] + m[(1, 1)];
    let det = m.determinant();
    let disc = 0.25 * tr * tr - det;
    if disc >= 0.0 {
        let r = disc.sqrt();
        (0.5 * tr + r).abs().max((0.5 * tr - r).abs())
    } else {
        det.abs().sqrt()
    }
}

/// `S` with `S − Φ̃ᵀ S Φ̃ = I` (symmetric 2×2, a 3×3 linear solve).
fn discrete_lyapunov(phi: &Matrix2<f64>) -> Option<Matrix2<f64>> {
    let basis = [Matrix2::new(1.0, 0.0, 0.0, 0.0), Matrix2::new(0.0, 1.0, 1.0, 0.0), Matrix2::new(0.0, 0.0, 0.0, 1.0)];
    let mut m = nalgebra::Matrix3::zeros();
    for (j, b) in basis.iter().enumerate() {
        let img = b - phi.transpose() * b * phi;
        m[(0, j)] = img[(0, 0)];
        m[(1, j)] = img[(0, 1)];
        m[(2, j)] = img[(1, 1)];
    }
    let x = m.lu().solve(&nalgebra::Vector3::new(1.0, 0.0, 1.0))?;
    let s = Matrix2::new(x[0], x[1], x[1], x[2]);
    (s.iter().all(|v| v.is_finite()) && s[(0, 0)] > 0.0 && s.determinant() > 0.0).then_some(s)
}

/// `S = W⁻ᵀW⁻¹` for the real eigenbasis `W` of `Φ` (eigenvectors, or the real and
/// imaginary parts of a complex one): in those coordinates `Φ` is diagonal or a
/// rotation-scaling, so `‖S^{1/2}ΦS^{-1/2}‖ = ρ(Φ)` exactly. `None` for a (nearly) defective `Φ`.
fn eigenbasis_metric(phi: &Matrix2<f64>) -> Option<Matrix2<f64>> {
    let (a, b, c, d) = (phi[(0, 0)], phi[(0, 1)], phi[(1, 0)], phi[(1, 1)]);
    let tr = a + d;
    let disc = 0.25 * tr * tr - phi.determinant();
    let scale = phi.abs().max().max(f64::MIN_POSITIVE);
    let w = if disc > 1e-6 * scale * scale {
        let r = disc.sqrt();
        let vec = |lam: f64| if b.abs() >= c.abs() { Vector2::new(b, lam - a) } else { Vector2::new(lam - d, c) };
        let (v1, v2) = (vec(0.5 * tr + r), vec(0.5 * tr - r));
        Matrix2::from_columns(&[v1 / v1.norm(), v2 / v2.norm()])
    } else if disc < -1e-6 * scale * scale {
        // λ = tr/2 + iβ, eigenvector (b, λ − a) = (b, tr/2 − a) + i(0, β).
        let beta = (-disc).sqrt();
        if b.abs() < 1e-300 {
            return None;
        }
        Matrix2::from_columns(&[Vector2::new(b, 0.5 * tr - a), Vector2::new(0.0, beta)])
    } else {
        return None;
    };
    let wi = w.try_inverse()?;
    let s = wi.transpose() * wi;
    (s.iter().all(|v| v.is_finite()) && s[(0, 0)] > 0.0 && s.determinant() > 0.0).then_some(s)
}

/// Nominal candidates: the eigenbasis metric, and `S − Φ̃ᵀSΦ̃ = I` with `Φ̃ = Φ/√r₀`,
/// `r₀ = ρ²(1 + δ)` (which also covers a defective `Φ`).
fn nominal_candidates(hold: &Hold) -> Vec<Matrix2<f64>> {
    let rho = hold.spectral_radius();
    let lyap = [1e-6, 1e-4, 1e-2, 1e-1].into_iter().filter_map(|d| {
        let r0 = (rho * rho * (1.0 + d)).max(1e-300);
        discrete_lyapunov(&(hold.phi[0] / r0.sqrt()))
    });
    eigenbasis_metric(&hold.phi[0]).into_iter().chain(lyap).map(|s| s / s.symmetric_eigenvalues().max()).collect()
}

/// The nominal loop (`Δh ≡ 0`, `d̄ = 0`): `S′ = ΦᵀSΦ`, exact intersample bound.
fn nominal(holds: &[Hold]) -> Option<SampledCertificate> {
    let mut ps = Vec::with_capacity(holds.len());
    let (mut r, mut g2) = (0.0f64, 1.0f64);
    for hold in holds {
        let mut best: Option<(f64, Matrix2<f64>, f64)> = None;
        for s in nominal_candidates(hold) {
            let Some(ri) = verified_ratio(|p| hold.phi.map(|phi| phi.transpose() * p * phi), &s) else { continue };
            let Some(gi) = hold.exact_intersample(&s) else { continue };
            // The rate first; among (numerically) equal rates, the smaller intersample factor.
            let better =
                best.as_ref().is_none_or(|b| ri < b.0 * (1.0 - 1e-9) || (ri <= b.0 * (1.0 + 1e-9) && gi < b.2));
            if better {
                best = Some((ri, s, gi));
            }
        }
        let (ri, s, gi) = best?;
        r = r.max(ri);
        g2 = g2.max(gi * gi);
        ps.push(s);
    }
    finish(holds, ps, r, g2, 0.0, None)
}

/// `λmax(S^{-1/2} S′ S^{-1/2})` from two independent computations of `S′`, inflated by
/// eight times their discrepancy and a relative `10⁻¹⁰`.
fn verified_ratio(map: impl Fn(&Matrix2<f64>) -> [Matrix2<f64>; 2], s: &Matrix2<f64>) -> Option<f64> {
    let [a, b] = map(s);
    let (ra, rb) = (rel_max(&a, s)?, rel_max(&b, s)?);
    let r = ra.max(rb) * (1.0 + 1e-10) + 8.0 * (ra - rb).abs();
    r.is_finite().then_some(r)
}

/// The common end of both cases: the rate from `r` (capped at the nominal limit), `gain`,
/// and the certificate. `None` unless `r < 1`.
fn finish(
    holds: &[Hold],
    ps: Vec<Matrix2<f64>>,
    r: f64,
    g2: f64,
    v_inf: f64,
    multiplier: Option<Multiplier>,
) -> Option<SampledCertificate> {
    let period = holds[0].period;
    let rho = holds.iter().map(Hold::spectral_radius).fold(0.0, f64::max);
    // In exact arithmetic r ≥ ρ²; the guard keeps rounding from ever beating the limit.
    let r = r.max(rho * rho * (1.0 + 1e-12));
    if !(r < 1.0 && r > 0.0 && g2.is_finite() && v_inf.is_finite()) {
        return None;
    }
    Some(SampledCertificate {
        period,
        spectral_radius: rho,
        rate_limit: -2.0 * rho.ln() / period,
        p: ps.iter().map(|s| [to_arr(s), to_arr(s)]).collect(),
        rate: -r.ln() / period,
        gain: (g2 / r).max(1.0),
        v_inf,
        contraction: r,
        multiplier,
    })
}

/// One step `h` of the Riccati flow through its Hamiltonian: the blocks of
/// `e^{−H h} = [[Ψ11, Ψ12], [Ψ21, Ψ22]]` for `H = [[F, GGᵀ], [−Q̂₄, −Fᵀ]]`, which map `P` to
/// `Y X⁻¹` with `X = Ψ11 + Ψ12 P`, `Y = Ψ21 + Ψ22 P`.
struct RiccatiStep {
    psi: [Matrix4<f64>; 4],
}

impl RiccatiStep {
    fn new(hold: &Hold, qhat: &Matrix4<f64>, h: f64) -> Self {
        let g = Vector4::new(0.0, hold.bw, 0.0, 0.0);
        let mut ham = Mat8::zeros();
        ham.fixed_view_mut::<4, 4>(0, 0).copy_from(&hold.f);
        ham.fixed_view_mut::<4, 4>(0, 4).copy_from(&(g * g.transpose()));
        ham.fixed_view_mut::<4, 4>(4, 0).copy_from(&(-qhat));
        ham.fixed_view_mut::<4, 4>(4, 4).copy_from(&(-hold.f.transpose()));
        let e = (ham * (-h)).exp();
        RiccatiStep { psi: [(0, 0), (0, 4), (4, 0), (4, 4)].map(|(i, j)| e.fixed_view::<4, 4>(i, j).into_owned()) }
    }

    fn is_finite(&self) -> bool {
        self.psi.iter().flatten().all(|v| v.is_finite())
    }

    /// `P` one step on, symmetrised; `None` unless `det X > 0`. `det X(t)` starts at 1 and
    /// vanishes at an escape, so a sign change means `P` went through infinity. Only the
    /// sign is used, so it is taken by cofactors ([`det4`]): the generic LU of `nalgebra`'s
    /// `determinant` cost a third of a sampled-data certificate.
    fn advance(&self, p: &Matrix4<f64>) -> Option<Matrix4<f64>> {
        let [a, b, c, d] = &self.psi;
        let x = a + mul4(b, p);
        let y = c + mul4(d, p);
        if !(det4(&x) > 0.0) {
            return None;
        }
        let next = mul4(&y, &x.try_inverse()?);
        Some((next + next.transpose()) * 0.5)
    }
}

/// `A B` for 4×4 matrices, each entry summed in the order `nalgebra`'s product sums it
/// (`((a₀b₀ + a₁b₁) + a₂b₂) + a₃b₃`, so the same bits), without its generic
/// matrix-vector loop, which cost a quarter of a sampled-data certificate.
#[inline(always)]
fn mul4(a: &Matrix4<f64>, b: &Matrix4<f64>) -> Matrix4<f64> {
    Matrix4::from_fn(|i, j| (1..4).fold(a[(i, 0)] * b[(0, j)], |s, k| s + a[(i, k)] * b[(k, j)]))
}

/// The determinant of a 4×4 matrix by Laplace expansion in the 2×2 minors of its first two
/// rows and their complements.
fn det4(m: &Matrix4<f64>) -> f64 {
    let minor = |r: usize, i: usize, j: usize| m[(r, i)] * m[(r + 1, j)] - m[(r, j)] * m[(r + 1, i)];
    let (top, bottom) = (|i, j| minor(0, i, j), |i, j| minor(2, i, j));
    top(0, 1) * bottom(2, 3) - top(0, 2) * bottom(1, 3) + top(0, 3) * bottom(1, 2) + top(1, 2) * bottom(0, 3)
        - top(1, 3) * bottom(0, 2)
        + top(2, 3) * bottom(0, 1)
}

/// The one-period game of the module docs for one segment and one `Q̂`, `c_d` weighting.
struct Game<'h> {
    hold: &'h Hold,
    /// `e^{−H T/n}` for `n` and for `2n` sub-intervals.
    psi: [(RiccatiStep, usize); 2],
    qhat: Matrix4<f64>,
    g: Vector4<f64>,
}

impl<'h> Game<'h> {
    fn new(hold: &'h Hold, q: (f64, f64)) -> Option<Self> {
        let mut qhat = Matrix4::zeros();
        qhat[(0, 0)] = q.0;
        qhat[(1, 1)] = q.1;
        let g = Vector4::new(0.0, hold.bw, 0.0, 0.0);
        // Sub-intervals short against the Hamiltonian's time scale (its balanced size).
        let scale = hold.f.abs().max() + (hold.bw * hold.bw * q.0.max(q.1)).sqrt() + hold.bw;
        let n = ((hold.period * scale / 0.5).ceil() as usize).clamp(1, 4096);
        let psi = [n, 2 * n].map(|m| (RiccatiStep::new(hold, &qhat, hold.period / m as f64), m));
        psi.iter().all(|(p, _)| p.is_finite()).then_some(Game { hold, psi, qhat, g })
    }

    /// `S′ = [I I] P(0) [I; I]` by `n` steps of `psi`, or `None` on (numerical) escape
    /// (the search must not score a solution past its escape; the final check proves there
    /// is none).
    fn map_with(psi: &RiccatiStep, n: usize, s: &Matrix2<f64>) -> Option<Matrix2<f64>> {
        let mut p = Matrix4::zeros();
        p.fixed_view_mut::<2, 2>(0, 0).copy_from(s);
        for _ in 0..n {
            p = psi.advance(&p)?;
        }
        let j = nalgebra::Matrix4x2::new(1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0);
        let out = j.transpose() * p * j;
        out.iter().all(|v| v.is_finite()).then_some(out)
    }

    fn map(&self, s: &Matrix2<f64>) -> Option<[Matrix2<f64>; 2]> {
        Some([Self::map_with(&self.psi[0].0, self.psi[0].1, s)?, Self::map_with(&self.psi[1].0, self.psi[1].1, s)?])
    }

    /// The verified ratio `r` for `S`, `+∞` when anything fails.
    fn ratio(&self, s: &Matrix2<f64>) -> f64 {
        let Some(maps) = self.map(s) else { return f64::INFINITY };
        verified_ratio(|_| maps, s).unwrap_or(f64::INFINITY)
    }

    /// The proof that `P` exists on `[0, T]` (module docs): a piecewise-linear
    /// super-solution `Π(t)` through matrices `Π_j` at `t_j = jT/n`, from the Riccati
    /// equation with inflated data, checked at both ends of every piece against the true
    /// data (the right side is matrix-convex in `P`, so the ends cover the piece).
    fn no_escape(&self, s: &Matrix2<f64>) -> bool {
        let top = s.symmetric_eigenvalues().max();
        let t = self.hold.period;
        let f = &self.hold.f;
        let gg = self.g * self.g.transpose();
        let rhs = |p: &Matrix4<f64>| p * f + f.transpose() * p + self.qhat + p * gg * p;
        for (gamma, n) in [(0.05, 64usize), (0.05, 512), (0.2, 4096)] {
            let slack = Matrix4::identity() * (gamma * top);
            let inflated = RiccatiStep::new(self.hold, &(self.qhat * (1.0 + gamma) + slack), t / n as f64);
            let mut pi = Matrix4::zeros();
            pi.fixed_view_mut::<2, 2>(0, 0).copy_from(s);
            pi += slack;
            let mut ok = true;
            for _ in 0..n {
                let Some(next) = inflated.advance(&pi) else {
                    ok = false;
                    break;
                };
                let slope = (next - pi) * (n as f64 / t);
                let fits = [next, pi].iter().all(|p| {
                    let d = slope - rhs(p);
                    let size =
                        slope.abs().max() + (p * f).abs().max() + self.qhat.abs().max() + (p * gg * p).abs().max();
                    (d - Matrix4::identity() * (1e-12 * size)).cholesky().is_some()
                });
                if !fits || !next.iter().all(|v| v.is_finite()) {
                    ok = false;
                    break;
                }
                pi = next;
            }
            if ok {
                return true;
            }
        }
        self.no_escape_exponential(s)
    }

    /// The other existence proof: the super-solution `Π(t) = e^{2λ(T−t)} Π`, `Π = P(T) + αI`,
    /// with `ΠF + FᵀΠ − 2λΠ + Q̂₄/c + cΠGGᵀΠ ⪯ 0` at `c = 1` and `c = e^{2λT}` (matrix-convex
    /// in `c`, so the ends cover `[1, e^{2λT}]`).
    fn no_escape_exponential(&self, s: &Matrix2<f64>) -> bool {
        let mut pt = Matrix4::zeros();
        pt.fixed_view_mut::<2, 2>(0, 0).copy_from(s);
        let top = s.symmetric_eigenvalues().max();
        let t = self.hold.period;
        let f = &self.hold.f;
        let gg = self.g * self.g.transpose();
        for alpha in [1e-3, 1e-2, 1e-1, 1.0] {
            let pi = pt + Matrix4::identity() * (alpha * top);
            let lin = pi * f + f.transpose() * pi;
            let quad = pi * gg * pi;
            for j in 0..24 {
                let lambda = 10f64.powf(-3.0 + 0.15 * j as f64) / t;
                let c = (2.0 * lambda * t).exp();
                if !c.is_finite() {
                    break;
                }
                let ok = [1.0, c].iter().all(|&cc| {
                    let n = lin - pi * (2.0 * lambda) + self.qhat / cc + quad * cc;
                    let size =
                        lin.abs().max() + 2.0 * lambda * pi.abs().max() + self.qhat.abs().max() + cc * quad.abs().max();
                    (-n - Matrix4::identity() * (1e-12 * size)).cholesky().is_some()
                });
                if ok {
                    return true;
                }
            }
        }
        false
    }

    /// `min_u ratio(u S̃)` over the scale `u` (coarse grid and golden section on `ln u`).
    fn best_scale(&self, s: &Matrix2<f64>, q_max: f64) -> (f64, Matrix2<f64>) {
        let top = s.symmetric_eigenvalues().max();
        let s = s / top;
        let u0 = if q_max > 0.0 {
            q_max.sqrt() / self.hold.bw
        } else {
            1.0 / (self.hold.bw * self.hold.bw * self.hold.period)
        };
        let (lu, r) = search_1d(u0.ln() - 12.0, u0.ln() + 12.0, false, |lu| self.ratio(&(s * lu.exp())));
        (r, s * lu.exp())
    }

    /// Without class uncertainty the ratio falls as `u → 0` (the disturbance weighs less):
    /// the largest `u` whose ratio is within `RATE_FRACTION` of the nominal one.
    fn largest_scale_within(&self, s: &Matrix2<f64>, r_target: f64) -> Option<(f64, Matrix2<f64>)> {
        let s = s / s.symmetric_eigenvalues().max();
        let mut lo = (1.0 / (self.hold.bw * self.hold.bw * self.hold.period)).ln() - 30.0;
        if !(self.ratio(&(s * lo.exp())) <= r_target) {
            return None;
        }
        let mut hi = lo + 60.0;
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if self.ratio(&(s * mid.exp())) <= r_target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some((self.ratio(&(s * lo.exp())), s * lo.exp()))
    }

    /// A few value-iteration steps `S ← S′/r` from `s`, keeping the best.
    fn refine(&self, s: Matrix2<f64>, r: f64) -> (f64, Matrix2<f64>) {
        let mut best = (r, s);
        let mut cur = (r, s);
        for _ in 0..REFINE {
            let Some([next, _]) = self.map(&cur.1) else { break };
            let next = (next + next.transpose()) * (0.5 / cur.0);
            let rn = self.ratio(&next);
            if !rn.is_finite() {
                break;
            }
            cur = (rn, next);
            if rn < best.0 {
                best = cur;
            }
        }
        best
    }
}

/// Per-segment candidates for the game: nominal discrete Lyapunov matrices and the
/// continuous tight Riccati solution for weights `q`.
fn game_candidates(hold: &Hold, q: (f64, f64)) -> Vec<Matrix2<f64>> {
    let mut c = nominal_candidates(hold);
    let (a0, a1) = hold.closed_loop();
    let peak = |sigma: f64| component_peak(a0, a1, hold.bw, q.0, q.1, sigma);
    if q.0.max(q.1) > 0.0 && peak(0.0) < 1.0 {
        // The continuous loop's best σ for these weights (bisection, as the tight check).
        let (mut lo, mut hi) = (0.0, crate::stability::hinf::slowest_decay(a0, a1));
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if peak(mid) < 1.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        for frac in [0.999, 0.9, 0.5, 0.0] {
            if let Ok(p) = component_riccati(a0, a1, hold.bw, q.0 * (1.0 + 1e-6), q.1 * (1.0 + 1e-6), frac * lo) {
                let p = from_arr(&p);
                if p[(0, 0)] > 0.0 && p.determinant() > 0.0 {
                    c.push(p);
                }
            }
        }
    }
    c
}

/// The best `(r, S)` per segment for weights `q` (true, unnormalised) and the worst `r`.
fn best_matrices(
    holds: &[Hold],
    q: (f64, f64),
    class_free: bool,
    r_target: Option<f64>,
) -> Option<(f64, Vec<Matrix2<f64>>)> {
    let mut worst = 0.0f64;
    let mut ps = Vec::with_capacity(holds.len());
    for hold in holds {
        let game = Game::new(hold, q)?;
        let mut best = (f64::INFINITY, Matrix2::identity());
        for s in game_candidates(hold, q) {
            let cand = if class_free {
                // r_target: the ratio within RATE_FRACTION of this segment's nominal one.
                let rho = hold.spectral_radius();
                let target = r_target.unwrap_or(1.0).min((rho * rho).powf(RATE_FRACTION));
                match game.largest_scale_within(&s, target) {
                    Some(c) => c,
                    None => continue,
                }
            } else {
                let (r, s) = game.best_scale(&s, q.0.max(q.1));
                game.refine(s, r)
            };
            if cand.0 < best.0 {
                best = cand;
            }
        }
        if !best.0.is_finite() {
            return None;
        }
        worst = worst.max(best.0);
        ps.push(best.1);
    }
    Some((worst, ps))
}

/// The loop with class uncertainty and/or a disturbance bound.
fn uncertain(holds: &[Hold], w: &Weights, class_free: bool, d_bar: f64) -> Option<SampledCertificate> {
    // True weights s²·q(m); the multiplier maximising the rate at ε = 0.
    let s2 = w.s * w.s;
    let true_q = |m: f64| {
        let q = w.q(m);
        (s2 * q.0, s2 * q.1)
    };
    let m = if class_free {
        w.fixed()
    } else {
        match w.range() {
            None => w.fixed(),
            Some((lo, hi)) => {
                let ratio = |m: f64| best_matrices(holds, true_q(m), false, None).map_or(f64::INFINITY, |b| b.0);
                search_1d(lo, hi, false, ratio).0
            }
        }
    };
    let q = true_q(m);
    let multiplier = if class_free { None } else { w.multiplier(m) };
    // Candidate splits ε of the disturbance (only with both a class and d̄ > 0).
    let splits: Vec<Option<f64>> = if d_bar > 0.0 && !class_free {
        (0..13).map(|j| Some(10f64.powf(-3.0 + 0.333 * j as f64))).collect()
    } else {
        vec![None]
    };
    let r_best = if d_bar > 0.0 && !class_free { best_matrices(holds, q, false, None)?.0 } else { 0.0 };
    let mut best: Option<(f64, SampledCertificate)> = None;
    for eps in splits {
        let qe = match eps {
            Some(e) => (q.0 * (1.0 + e), q.1 * (1.0 + e)),
            None => q,
        };
        let c_d = match eps {
            Some(e) => (1.0 + 1.0 / e) * d_bar * d_bar,
            None => d_bar * d_bar,
        };
        let Some((_, ps)) = best_matrices(holds, qe, class_free, None) else { continue };
        let Some(cert) = verify_game(holds, &ps, qe, c_d, multiplier) else { continue };
        if eps.is_some() && cert.rate < RATE_FRACTION * (-r_best.ln() / holds[0].period) {
            continue;
        }
        let top = ps.iter().map(|p| p.symmetric_eigenvalues().max()).fold(0.0, f64::max);
        let score = cert.v_inf / top;
        if best.as_ref().is_none_or(|b| score < b.0) {
            best = Some((score, cert));
        }
    }
    best.map(|b| b.1)
}

/// Recomputes everything from the matrices `ps` (module docs): the verified ratio, the
/// existence proof of `P` on `[0, T]`, the intersample terms, `gain` and `v_inf`.
fn verify_game(
    holds: &[Hold],
    ps: &[Matrix2<f64>],
    q: (f64, f64),
    c_d: f64,
    multiplier: Option<Multiplier>,
) -> Option<SampledCertificate> {
    let (mut r, mut mu, mut kappa) = (0.0f64, 0.0f64, 0.0f64);
    for (hold, s) in holds.iter().zip(ps) {
        let game = Game::new(hold, q)?;
        if !game.no_escape(s) {
            return None;
        }
        r = r.max(game.ratio(s));
        let (m, k) = hold.intersample_terms(s)?;
        mu = mu.max(m);
        kappa = kappa.max(k);
    }
    let period = holds[0].period;
    let rho = holds.iter().map(Hold::spectral_radius).fold(0.0, f64::max);
    let r = r.max(rho * rho * (1.0 + 1e-12));
    if !(r < 1.0) {
        return None;
    }
    let a = (mu * period).exp() * r.sqrt();
    let b = kappa;
    let g2 = (a + b) * (a + b);
    let v_inf = g2 * c_d * period / (1.0 - r) + (1.0 + b / a) * (2.0 * mu * period).exp() * c_d * period;
    finish(holds, ps.to_vec(), r, g2, v_inf, multiplier)
}

#[cfg(test)]
mod tests {
    use super::det4;
    use nalgebra::Matrix4;
    use rand::{Rng, SeedableRng};

    #[test]
    fn det4_equals_the_lu_determinant_and_the_exact_value_of_structured_matrices() {
        // Against nalgebra's LU determinant on random matrices (seeded), to rounding.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..2000 {
            let m = Matrix4::from_fn(|_, _| rng.random_range(-3.0..3.0));
            let (ours, lu) = (det4(&m), m.determinant());
            let size = m.iter().map(|v| v.abs()).fold(0.0, f64::max).powi(4);
            assert!((ours - lu).abs() <= 1e-13 * size, "{ours} vs {lu}");
        }
        // Exact values: a triangular matrix (the product of its diagonal), each of the
        // odd permutations of the rows of the identity (−1) and a rank-deficient one (0).
        let tri = Matrix4::new(2.0, 1.0, 7.0, -3.0, 0.0, -3.0, 5.0, 1.0, 0.0, 0.0, 0.5, 9.0, 0.0, 0.0, 0.0, 4.0);
        assert_eq!(det4(&tri), -12.0);
        assert_eq!(det4(&tri.transpose()), -12.0);
        for (a, b) in [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)] {
            let mut m = Matrix4::<f64>::identity();
            m.swap_rows(a, b);
            assert_eq!(det4(&m), -1.0, "rows {a} and {b} swapped");
        }
        let mut singular = Matrix4::from_fn(|i, j| (i * 4 + j) as f64);
        singular[(3, 3)] = 15.0;
        assert_eq!(det4(&singular), 0.0);
    }
}
