//! The nonlinear terms `h_i(κ, κ̇)` of eq. (2): gravity, friction, or your own.

use nalgebra::Vector2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{Result, require_finite};
use crate::model::arm::flatten_finite;
use crate::model::{Arm, UncertaintyBound, UncertaintyClass};

/// A nonlinear term `h(κ, κ̇)` of eq. (2), `I_p κ̈_i + b κ̇_i + EI* κ_i − (2/l) h_i = c* τ_i`.
///
/// `h_i` may read the whole arm's state (gravity on segment `i` depends on segments
/// `1..i`), so the model sees all curvatures at once. Implementations also report the
/// uncertainty bound they satisfy, so stability checks take it from the model rather than
/// from a guess.
///
/// `kappa` and `dkappa` are laid out `[κ_θ1, κ_q1, κ_θ2, κ_q2, …]` (length `2N`).
pub trait HModel: Send + Sync {
    /// *Adds* `h(κ, κ̇)` to `h` (length `2N`, same layout). Adding rather than writing lets
    /// models be summed without scratch space. Must not allocate: it runs in every
    /// right-hand-side evaluation.
    fn accumulate(&self, arm: &Arm, kappa: &[f64], dkappa: &[f64], h: &mut [f64]);

    /// The bound `Δh = h(κ, κ̇) − h(κ_d, 0)` satisfies on `arm` ([theory §2](crate::theory#2-uncertainty-classes)), for every
    /// target `κ_d` unless the model's docs say otherwise.
    fn bound(&self, arm: &Arm) -> UncertaintyBound;

    /// Checks that the model can be used with `arm` (e.g. a model built for `N` segments).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`](crate::Error::DimensionMismatch) by default never.
    fn check(&self, arm: &Arm) -> Result<()> {
        let _ = arm;
        Ok(())
    }

    /// The model as one law applied to each curvature component on its own, if it is one
    /// (see [`Componentwise`]). [`ClosedLoop`](crate::ClosedLoop) then fuses h, a linear
    /// control law and eq. (2) into a single pass per evaluation instead of three. The
    /// default, `None`, is always correct; a model that returns `Some` must compute exactly
    /// what [`HModel::accumulate`] adds.
    fn componentwise(&self) -> Option<Componentwise> {
        None
    }

    /// The model on every arm that differs from `arm` only in its segments' lengths, each
    /// anywhere in `lengths = [lo, hi]` (which holds `arm`'s own): a bound that holds on all
    /// of those arms, and the largest `‖h(arm′; κ, 0) − h(arm; κ, 0)‖` over them at `kappa`.
    /// The robust certificate ([`RobustCertifier`](crate::stability::RobustCertifier))
    /// widens the model's own class and `η0` with these when the length is uncertain. The
    /// default, `None`, says the model cannot bound it: a certificate over an uncertain
    /// length then refuses the model rather than assume its nominal bound.
    fn over_lengths(&self, arm: &Arm, lengths: [f64; 2], kappa: &[f64]) -> Option<(UncertaintyBound, f64)> {
        let _ = (arm, lengths, kappa);
        None
    }

    /// Evaluates `h(κ, κ̇)` into a new vector; convenient outside hot loops.
    fn eval(&self, arm: &Arm, kappa: &[f64], dkappa: &[f64]) -> Vec<f64> {
        let mut h = vec![0.0; kappa.len()];
        self.accumulate(arm, kappa, dkappa, &mut h);
        h
    }
}

impl<T: HModel + ?Sized> HModel for &T {
    fn accumulate(&self, arm: &Arm, kappa: &[f64], dkappa: &[f64], h: &mut [f64]) {
        (**self).accumulate(arm, kappa, dkappa, h)
    }
    fn bound(&self, arm: &Arm) -> UncertaintyBound {
        (**self).bound(arm)
    }
    fn check(&self, arm: &Arm) -> Result<()> {
        (**self).check(arm)
    }
    fn componentwise(&self) -> Option<Componentwise> {
        (**self).componentwise()
    }
    fn over_lengths(&self, arm: &Arm, lengths: [f64; 2], kappa: &[f64]) -> Option<(UncertaintyBound, f64)> {
        (**self).over_lengths(arm, lengths, kappa)
    }
}

impl<T: HModel + ?Sized> HModel for Box<T> {
    fn accumulate(&self, arm: &Arm, kappa: &[f64], dkappa: &[f64], h: &mut [f64]) {
        (**self).accumulate(arm, kappa, dkappa, h)
    }
    fn bound(&self, arm: &Arm) -> UncertaintyBound {
        (**self).bound(arm)
    }
    fn check(&self, arm: &Arm) -> Result<()> {
        (**self).check(arm)
    }
    fn componentwise(&self) -> Option<Componentwise> {
        (**self).componentwise()
    }
    fn over_lengths(&self, arm: &Arm, lengths: [f64; 2], kappa: &[f64]) -> Option<(UncertaintyBound, f64)> {
        (**self).over_lengths(arm, lengths, kappa)
    }
}

/// An h-model that acts on each curvature component separately, by the same law in every
/// segment (up to the segment's length `l`): the forms [`ClosedLoop`](crate::ClosedLoop)
/// can fuse into its per-component loop. Returned by [`HModel::componentwise`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Componentwise {
    /// `h ≡ 0` ([`NoH`]).
    Zero,
    /// `h = a·sin(l·κ) + μ·κ̇` per component ([`SineViscous`]).
    SineViscous {
        /// The amplitude `a`.
        a: f64,
        /// The viscous coefficient `μ`.
        mu: f64,
    },
}

impl Componentwise {
    /// `(∂h/∂κ, ∂h/∂κ̇)` of one component of a segment of length `l` at `(κ, κ̇)`: the
    /// h-term's part of the closed loop's Jacobian.
    pub fn partials(&self, l: f64, kappa: f64, _dkappa: f64) -> (f64, f64) {
        match *self {
            Componentwise::Zero => (0.0, 0.0),
            Componentwise::SineViscous { a, mu } => (a * l * (l * kappa).cos(), mu),
        }
    }
}

/// `h ≡ 0`: the linear plant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct NoH;

impl HModel for NoH {
    fn accumulate(&self, _: &Arm, _: &[f64], _: &[f64], _: &mut [f64]) {}
    fn bound(&self, _: &Arm) -> UncertaintyBound {
        UncertaintyBound::zero()
    }
    fn componentwise(&self) -> Option<Componentwise> {
        Some(Componentwise::Zero)
    }
    fn over_lengths(&self, _: &Arm, _: [f64; 2], _: &[f64]) -> Option<(UncertaintyBound, f64)> {
        Some((UncertaintyBound::zero(), 0.0))
    }
}

/// Per component `h = a·sin(l·κ) + μ·κ̇`: a restoring/destabilising elastic nonlinearity
/// plus viscous friction, applied to every curvature component of every segment.
///
/// Bound: per component `Δh_k = a(sin(lκ_k) − sin(lκ_d,k)) + μκ̇_k`, and
/// `|sin x − sin y| ≤ |x − y|` gives `|Δh_k| ≤ |a|·max l·|e_k| + |μ|·|ė_k|`: class
/// `ComponentSum`, the tightest it satisfies (not `ComponentBoth`: at `e = 0` the friction
/// term is non-zero). It implies the stacked `Sum` with the same constants.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SineViscous {
    a: f64,
    mu: f64,
}

impl SineViscous {
    /// `h = a·sin(l·κ) + μ·κ̇` per component.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) if `a` or `mu` is not finite.
    pub fn new(a: f64, mu: f64) -> Result<Self> {
        Ok(SineViscous { a: require_finite("a", a)?, mu: require_finite("mu", mu)? })
    }

    /// The amplitude `a`.
    pub fn a(&self) -> f64 {
        self.a
    }

    /// The viscous coefficient `μ`.
    pub fn mu(&self) -> f64 {
        self.mu
    }
}

impl HModel for SineViscous {
    fn accumulate(&self, arm: &Arm, kappa: &[f64], dkappa: &[f64], h: &mut [f64]) {
        // Hot path (every right-hand-side evaluation): `sin` through libm was a third of a
        // fig5-bench step and cannot vectorise. Work in blocks of 4 segments: when every
        // argument of a block lies in |x| ≤ π/4 (the normal case: curvatures below
        // π/(4l)), evaluate fdlibm's kernel polynomial, branch-free so the block
        // vectorises; otherwise use `f64::sin` for the block. Both are accurate to < 1 ulp,
        // so results agree with the plain loop `h += a·sin(lκ) + μκ̇` up to rounding.
        let (a, mu) = (self.a, self.mu);
        if h.len() < SIN_BLOCK {
            // Fewer than 4 segments (fig5-bench has 2): skip the block machinery, whose
            // zipped chunk iterators cost more than the arithmetic at this size.
            sine_viscous_scalar(a, mu, arm.segments(), kappa, dkappa, h);
            return;
        }
        let term = |x: f64, dk: f64| a * x + mu * dk;
        let blocks = h.chunks_mut(SIN_BLOCK).zip(kappa.chunks(SIN_BLOCK)).zip(dkappa.chunks(SIN_BLOCK));
        for (((hb, kb), db), sb) in blocks.zip(arm.segments().chunks(SIN_BLOCK / 2)) {
            if let (Ok(hb), Ok(kb), Ok(db), Ok(sb)) = (
                <&mut [f64; SIN_BLOCK]>::try_from(&mut *hb),
                <&[f64; SIN_BLOCK]>::try_from(kb),
                <&[f64; SIN_BLOCK]>::try_from(db),
                <&[crate::model::Segment; SIN_BLOCK / 2]>::try_from(sb),
            ) {
                let mut x = [0.0; SIN_BLOCK];
                for (j, seg) in sb.iter().enumerate() {
                    let l = seg.length();
                    x[2 * j] = l * kb[2 * j];
                    x[2 * j + 1] = l * kb[2 * j + 1];
                }
                let sines = sin_block(&x);
                for j in 0..SIN_BLOCK {
                    hb[j] += term(sines[j], db[j]);
                }
            } else {
                // The last, partial block.
                sine_viscous_scalar(a, mu, sb, kb, db, hb);
            }
        }
    }

    fn bound(&self, arm: &Arm) -> UncertaintyBound {
        let l_max = arm.segments().iter().map(|s| s.length()).fold(0.0, f64::max);
        UncertaintyBound::component_sum(self.a.abs() * l_max, self.mu.abs())
            .unwrap_or_else(|_| UncertaintyBound::zero())
    }

    fn componentwise(&self) -> Option<Componentwise> {
        Some(Componentwise::SineViscous { a: self.a, mu: self.mu })
    }

    /// The bound with `max l = hi`; per component `|a|·|sin(l′κ) − sin(lκ)| ≤
    /// |a|·min(2, |κ|·max(hi − l, l − lo))`.
    fn over_lengths(&self, arm: &Arm, lengths: [f64; 2], kappa: &[f64]) -> Option<(UncertaintyBound, f64)> {
        let [lo, hi] = lengths;
        let bound = UncertaintyBound::component_sum(self.a.abs() * hi, self.mu.abs()).ok()?;
        let mut sum = 0.0;
        for (k, x) in kappa.iter().enumerate() {
            let l = arm.segments().get(k / 2)?.length();
            let shift = self.a.abs() * (x.abs() * (hi - l).max(l - lo)).min(2.0);
            sum += shift * shift;
        }
        Some((bound, sum.sqrt()))
    }
}

/// `h += a·sin(lκ) + μκ̇` component by component, for the partial block of
/// [`SineViscous::accumulate`] (`kernel_sin` where |lκ| ≤ π/4, libm otherwise).
#[inline]
fn sine_viscous_scalar(
    a: f64,
    mu: f64,
    segments: &[crate::model::Segment],
    kappa: &[f64],
    dkappa: &[f64],
    h: &mut [f64],
) {
    let m = h.len().min(kappa.len()).min(dkappa.len()).min(2 * segments.len());
    let (h, kappa, dkappa) = (&mut h[..m], &kappa[..m], &dkappa[..m]);
    for j in 0..m {
        h[j] += sine_viscous(a, mu, segments[j / 2].length(), kappa[j], dkappa[j]);
    }
}

/// One component of [`SineViscous`], `a·sin(l·κ) + μ·κ̇` (the sine as [`sin_one`] takes it).
#[inline(always)]
pub(crate) fn sine_viscous(a: f64, mu: f64, l: f64, kappa: f64, dkappa: f64) -> f64 {
    a * sin_one(l * kappa) + mu * dkappa
}

/// Whether [`kernel_sin`] serves `x`: `|x| ≤ π/4`.
#[inline(always)]
fn in_kernel_range(x: f64) -> bool {
    x.abs() <= std::f64::consts::FRAC_PI_4
}

/// Whether every element is [`in_kernel_range`] (without branching per element).
#[inline(always)]
fn all_in_kernel_range<const M: usize>(x: &[f64; M]) -> bool {
    x.iter().fold(true, |ok, &v| ok & in_kernel_range(v))
}

/// `sin x` with its own choice: `kernel_sin` in range, libm otherwise.
#[inline(always)]
fn sin_one(x: f64) -> f64 {
    if in_kernel_range(x) { kernel_sin(x) } else { libm_sin(x) }
}

/// `f64::sin` behind a call LLVM cannot speculate: inlined, the `sin` intrinsic is
/// "speculatable", and LLVM turned the range test of [`sin_one`] into computing both
/// branches and selecting, a libm call on every component (a third of fig5-bench's time).
#[cold]
#[inline(never)]
fn libm_sin(x: f64) -> f64 {
    x.sin()
}

/// Components per block of [`SineViscous::accumulate`] (4 segments, one cache line of `h`).
pub(crate) const SIN_BLOCK: usize = 8;

/// `sin x` for one block: when every argument lies in |x| ≤ π/4 (the normal case), fdlibm's
/// branch-free kernel polynomial, so the block vectorises; libm otherwise. The one choice
/// per block is what both [`SineViscous::accumulate`] and the fused right-hand side of
/// [`ClosedLoop`](crate::ClosedLoop) make, so they agree bit for bit.
#[inline(always)]
pub(crate) fn sin_block<const M: usize>(x: &[f64; M]) -> [f64; M] {
    if all_in_kernel_range(x) { kernel_sin_lanes(x) } else { x.map(f64::sin) }
}

/// [`sin_one`] of every element (each its own choice, so the bits of the one-by-one loop);
/// when every element is in range (the normal case) the kernel runs branch-free, so the
/// group vectorises. For the partial block that [`sin_block`]'s blocks leave.
#[inline(always)]
pub(crate) fn sin_each<const M: usize>(x: &[f64; M]) -> [f64; M] {
    if all_in_kernel_range(x) { kernel_sin_lanes(x) } else { x.map(sin_one) }
}

/// [`kernel_sin`] of every element, as a plain loop: it inlines and vectorises where
/// `array::map` and `array::from_fn` stayed out-of-line calls.
#[inline(always)]
fn kernel_sin_lanes<const M: usize>(x: &[f64; M]) -> [f64; M] {
    let mut s = [0.0; M];
    for j in 0..M {
        s[j] = kernel_sin(x[j]);
    }
    s
}

/// `sin x` for `|x| ≤ π/4`: the minimax polynomial of fdlibm's `__kernel_sin` (error below
/// 1 ulp on that interval). Straight-line code, so a loop over it vectorises.
#[inline(always)]
// The coefficients as fdlibm prints them (they round to the intended doubles).
#[allow(clippy::excessive_precision)]
fn kernel_sin(x: f64) -> f64 {
    const S1: f64 = -1.666_666_666_666_663_243_48e-1;
    const S2: f64 = 8.333_333_333_322_489_461_24e-3;
    const S3: f64 = -1.984_126_982_985_794_931_34e-4;
    const S4: f64 = 2.755_731_370_707_006_767_89e-6;
    const S5: f64 = -2.505_076_025_340_686_341_95e-8;
    const S6: f64 = 1.589_690_995_211_550_102_21e-10;
    let z = x * x;
    let v = z * x;
    let r = S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)));
    x + v * (S1 + z * r)
}

/// Coupled gravity: segment `i` feels the inclination `θ_i = Σ_{j ≤ i} l_j κ_θj` of its
/// terminal point built up by segments `1..i` ([theory §6](crate::theory#6-kinematics): θ is continuous across joints
/// and linear inside each segment), `h_θi = g·sin θ_i`, `h_qi = 0`.
///
/// `g > 0` pulls the arm away from the vertical (gravity on an upright arm destabilises);
/// `g < 0` models a hanging arm. One evaluation is a prefix sum: `O(N)`, not `O(N²)`.
///
/// Bound: `|sin θ − sin θ_d| ≤ |θ − θ_d|` and `θ − θ_d = L·D_l·e_θ` with `L` the
/// lower-triangular matrix of ones, so `‖Δh‖ ≤ |g|·max l·‖L‖₂·‖e‖` with the closed form
/// `‖L‖₂ = 1 / (2 sin(π/(4N+2)))` (the inverse of `L` is bidiagonal; its Gram matrix is the
/// tridiagonal matrix with known eigenvalues `4 sin²((2k−1)π/(4N+2))`). Class `Sum`, `η2 = 0`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Gravity {
    g: f64,
}

impl Gravity {
    /// Gravity of strength `g` (N·m per unit `sin θ`, in the units of `h`).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) if `g` is not finite.
    pub fn new(g: f64) -> Result<Self> {
        Ok(Gravity { g: require_finite("g", g)? })
    }

    /// The strength `g`.
    pub fn g(&self) -> f64 {
        self.g
    }

    /// `‖L‖₂` for the `n × n` lower-triangular matrix of ones (see the type's docs).
    pub fn prefix_sum_norm(n: usize) -> f64 {
        0.5 / (std::f64::consts::PI / (4.0 * n as f64 + 2.0)).sin()
    }
}

impl HModel for Gravity {
    fn accumulate(&self, arm: &Arm, kappa: &[f64], _: &[f64], h: &mut [f64]) {
        let mut theta = 0.0;
        for ((hh, k), seg) in h.chunks_exact_mut(2).zip(kappa.chunks_exact(2)).zip(arm.segments()) {
            theta += seg.length() * k[0];
            hh[0] += self.g * theta.sin();
        }
    }

    fn bound(&self, arm: &Arm) -> UncertaintyBound {
        let l_max = arm.segments().iter().map(|s| s.length()).fold(0.0, f64::max);
        let eta1 = self.g.abs() * l_max * Gravity::prefix_sum_norm(arm.n_segments());
        UncertaintyBound::sum(eta1, 0.0).unwrap_or_else(|_| UncertaintyBound::zero())
    }

    /// The bound with `max l = hi`; `|sin θ′_j − sin θ_j| ≤ min(2, Σ_{m ≤ j} Δl_m |κ_θm|)`,
    /// `Δl_m = max(hi − l_m, l_m − lo)`.
    fn over_lengths(&self, arm: &Arm, lengths: [f64; 2], kappa: &[f64]) -> Option<(UncertaintyBound, f64)> {
        let [lo, hi] = lengths;
        let eta1 = self.g.abs() * hi * Gravity::prefix_sum_norm(arm.n_segments());
        let bound = UncertaintyBound::sum(eta1, 0.0).ok()?;
        let (mut reach, mut sum) = (0.0, 0.0);
        for (k, seg) in kappa.chunks_exact(2).zip(arm.segments()) {
            let l = seg.length();
            reach += (hi - l).max(l - lo) * k[0].abs();
            let shift = self.g.abs() * reach.min(2.0);
            sum += shift * shift;
        }
        Some((bound, sum.sqrt()))
    }
}

/// The sum of two h-models; its bound is the sum of theirs ([`UncertaintyBound::plus`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HSum<A, B>(pub A, pub B);

impl<A: HModel, B: HModel> HModel for HSum<A, B> {
    fn accumulate(&self, arm: &Arm, kappa: &[f64], dkappa: &[f64], h: &mut [f64]) {
        self.0.accumulate(arm, kappa, dkappa, h);
        self.1.accumulate(arm, kappa, dkappa, h);
    }
    fn bound(&self, arm: &Arm) -> UncertaintyBound {
        self.0.bound(arm).plus(&self.1.bound(arm))
    }
    fn check(&self, arm: &Arm) -> Result<()> {
        self.0.check(arm)?;
        self.1.check(arm)
    }
    fn over_lengths(&self, arm: &Arm, lengths: [f64; 2], kappa: &[f64]) -> Option<(UncertaintyBound, f64)> {
        let (a, sa) = self.0.over_lengths(arm, lengths, kappa)?;
        let (b, sb) = self.1.over_lengths(arm, lengths, kappa)?;
        Some((a.plus(&b), sa + sb))
    }
}

/// A seeded, random h that satisfies a given bound around a given target `κ_d`, with
/// `h(κ_d, 0) = 0`: a test model for "any admissible h".
///
/// With `φ_k(x) = sin(ω_k x)/ω_k` and `ψ_k(x) = tanh(ω'_k x)/ω'_k` (so `|φ_k(x)| ≤ |x|`),
/// random signs and magnitudes `d_k ∈ [−1, 1]` and random permutations `π` that couple
/// segments, let `u = D₁ φ(e)_π` and `v = D₂ ψ(ė)_π'`. Then
/// - `Sum`: `Δh = η1 u + η2 v`, so `‖Δh‖ ≤ η1‖e‖ + η2‖ė‖`;
/// - `Both`: `Δh = s·min(η1‖e‖, η2‖ė‖)·w/max(‖w‖, ε)` with `w = u + v`, `s ∈ [0.5, 1]`.
/// - `ComponentSum`, `ComponentBoth`: the same per component, each `Δh_k` from its own
///   `e_k`, `ė_k` (no permutation), with `|Δh_k|` at most `η1|e_k| + η2|ė_k|` or
///   `s·min(η1|e_k|, η2|ė_k|)`.
///
/// Each evaluation is `O(N)`.
#[derive(Debug, Clone, PartialEq)]
pub struct RandomAdmissible {
    bound: UncertaintyBound,
    target: Vec<f64>,
    freq_e: Vec<f64>,
    freq_de: Vec<f64>,
    gain_e: Vec<f64>,
    gain_de: Vec<f64>,
    perm_e: Vec<usize>,
    perm_de: Vec<usize>,
    scale: f64,
}

impl RandomAdmissible {
    /// A random h satisfying `bound` around `target` (one `κ_d` per segment), drawn from
    /// `seed`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) for a non-finite target.
    pub fn new(bound: UncertaintyBound, target: &[Vector2<f64>], seed: u64) -> Result<Self> {
        let target = flatten_finite("target", target)?;
        let n = target.len();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let draw = |lo: f64, hi: f64, rng: &mut ChaCha8Rng| (0..n).map(|_| rng.random_range(lo..hi)).collect();
        let freq_e = draw(0.2, 5.0, &mut rng);
        let freq_de = draw(0.2, 5.0, &mut rng);
        let gain_e = draw(-1.0, 1.0, &mut rng);
        let gain_de = draw(-1.0, 1.0, &mut rng);
        let shuffled = |rng: &mut ChaCha8Rng| {
            let mut p: Vec<usize> = (0..n).collect();
            for i in (1..n).rev() {
                p.swap(i, rng.random_range(0..=i));
            }
            p
        };
        let perm_e = shuffled(&mut rng);
        let perm_de = shuffled(&mut rng);
        let scale = rng.random_range(0.5..=1.0);
        Ok(RandomAdmissible { bound, target, freq_e, freq_de, gain_e, gain_de, perm_e, perm_de, scale })
    }

    /// The target `κ_d` this model is built around (flat layout).
    pub fn target(&self) -> &[f64] {
        &self.target
    }

    fn u(&self, k: usize, kappa: &[f64]) -> f64 {
        let j = self.perm_e[k];
        let w = self.freq_e[k];
        self.gain_e[k] * (w * (kappa[j] - self.target[j])).sin() / w
    }

    /// `u` of component `k` from its own error (per-component classes).
    fn own_u(&self, k: usize, kappa: &[f64]) -> f64 {
        let w = self.freq_e[k];
        self.gain_e[k] * (w * (kappa[k] - self.target[k])).sin() / w
    }

    /// `v` of component `k` from its own rate (per-component classes).
    fn own_v(&self, k: usize, dkappa: &[f64]) -> f64 {
        let w = self.freq_de[k];
        self.gain_de[k] * (w * dkappa[k]).tanh() / w
    }

    fn v(&self, k: usize, dkappa: &[f64]) -> f64 {
        let j = self.perm_de[k];
        let w = self.freq_de[k];
        self.gain_de[k] * (w * dkappa[j]).tanh() / w
    }
}

impl HModel for RandomAdmissible {
    fn accumulate(&self, _: &Arm, kappa: &[f64], dkappa: &[f64], h: &mut [f64]) {
        let (eta1, eta2) = (self.bound.eta1(), self.bound.eta2());
        match self.bound.class() {
            UncertaintyClass::ComponentSum => {
                // Each component from its own e_k, ė_k only (no coupling permutation).
                for (k, hk) in h.iter_mut().enumerate() {
                    *hk += eta1 * self.own_u(k, kappa) + eta2 * self.own_v(k, dkappa);
                }
            }
            UncertaintyClass::ComponentBoth => {
                for (k, hk) in h.iter_mut().enumerate() {
                    let m = self.bound.component_max_magnitude(kappa[k] - self.target[k], dkappa[k]);
                    let w = self.own_u(k, kappa) + self.own_v(k, dkappa);
                    *hk += self.scale * m * w / w.abs().max(1e-12);
                }
            }
            UncertaintyClass::Sum => {
                for (k, hk) in h.iter_mut().enumerate() {
                    *hk += eta1 * self.u(k, kappa) + eta2 * self.v(k, dkappa);
                }
            }
            UncertaintyClass::Both => {
                let (mut e2, mut de2, mut w2) = (0.0, 0.0, 0.0);
                for k in 0..h.len() {
                    e2 += (kappa[k] - self.target[k]).powi(2);
                    de2 += dkappa[k].powi(2);
                    w2 += (self.u(k, kappa) + self.v(k, dkappa)).powi(2);
                }
                let m = self.scale * self.bound.max_magnitude(e2.sqrt(), de2.sqrt());
                let c = m / w2.sqrt().max(1e-12);
                for (k, hk) in h.iter_mut().enumerate() {
                    *hk += c * (self.u(k, kappa) + self.v(k, dkappa));
                }
            }
        }
    }

    fn bound(&self, _: &Arm) -> UncertaintyBound {
        self.bound
    }

    fn check(&self, arm: &Arm) -> Result<()> {
        arm.check_len("RandomAdmissible target", self.target.len() / 2)
    }

    /// The same: the model does not read the arm.
    fn over_lengths(&self, _: &Arm, _: [f64; 2], _: &[f64]) -> Option<(UncertaintyBound, f64)> {
        Some((self.bound, 0.0))
    }
}

#[cfg(test)]
mod kernel_sin_tests {
    use super::*;

    /// Distance in units in the last place between two finite doubles of the same sign.
    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    #[test]
    fn kernel_sin_is_within_one_ulp_of_libm_on_its_interval() {
        let n = 200_000;
        for i in 0..=n {
            let x = std::f64::consts::FRAC_PI_4 * (2.0 * i as f64 / n as f64 - 1.0);
            let (fast, libm) = (kernel_sin(x), x.sin());
            assert!(fast == libm || ulps(fast, libm) <= 1, "x = {x}: {fast} vs {libm}");
        }
    }

    #[test]
    fn sine_viscous_blocks_match_the_plain_formula_inside_and_outside_the_fast_range() {
        let arm = Arm::paper(7).unwrap();
        let h = SineViscous::new(-0.3, -0.1).unwrap();
        // Block 1 within |lκ| ≤ π/4, block 2 with a large argument (fallback), tail of 6.
        let kappa: Vec<f64> = (0..14).map(|k| if k == 9 { 40.0 } else { 0.1 * k as f64 - 0.6 }).collect();
        let dkappa: Vec<f64> = (0..14).map(|k| 0.05 * k as f64).collect();
        let got = h.eval(&arm, &kappa, &dkappa);
        for k in 0..14 {
            let want = -0.3 * (0.5 * kappa[k]).sin() - 0.1 * dkappa[k];
            assert!((got[k] - want).abs() <= 4.0 * f64::EPSILON * want.abs().max(1.0), "{k}");
        }
    }
}
