//! Curvatures → backbone in 3D ([theory §6](crate::theory#6-kinematics), the paper's Figs. 2, 3, 5, 6).
//!
//! The orientation of the backbone at arc length `s` is given by two angles: `θ(s)`, the
//! bending angle from the base axis `z`, and `q(s)`, the azimuth (the paper's Fig. 3). The
//! unit tangent is
//!
//! ```text
//! t(s) = (sin θ cos q, sin θ sin q, cos θ),      r(s) = ∫₀ˢ t(σ) dσ,
//! ```
//!
//! and the curvature vector of eq. (1) is `κ = (dθ/ds, dq/ds)`. In the lumped model each
//! segment has constant curvature, so `θ` and `q` are **linear inside each segment and
//! continuous across joints**; the base sits at the origin with the arm vertical
//! (`θ(0) = q(0) = 0`), the paper's initial position.
//!
//! # Closed form
//!
//! Inside a segment of length `L` starting at `(θ₀, q₀)` with slopes `(a, b) = (κ_θ, κ_q)`,
//! write the mid-segment angles `Θ = θ₀ + aL/2`, `Q = q₀ + bL/2`, the half-angles
//! `α = aL/2`, `β = bL/2` and `sinc x = sin x / x`. Since
//! `sin θ e^{iq} = (e^{i(q+θ)} − e^{i(q−θ)}) / 2i` and `∫₀ᴸ e^{i(w₀+ws)} ds = L e^{i(w₀+wL/2)} sinc(wL/2)`,
//! the segment's chord is exactly
//!
//! ```text
//! x + i y = (L/2) e^{iQ} [ sin Θ (S₊ + S₋) − i cos Θ D ],     z = L cos Θ sinc α,
//! S± = sinc(α ± β),   D = S₊ − S₋ = sinc(α + β) − sinc(α − β).
//! ```
//!
//! This one formula covers every case, including the "degenerate" ones `κ_θ = ±κ_q` (where
//! a textbook antiderivative divides by `κ_θ ∓ κ_q`) and `κ → 0`. The only cancellation
//! left is in `D`, which vanishes like `αβ`; it is evaluated without cancellation (a series
//! for small arguments, a product form otherwise, see [`sinc_difference`]), so that a
//! nearly straight arm (`κ = 10⁻⁹`) keeps full relative accuracy in its small lateral
//! deflection, even at `θ = 0`.
//!
//! The tip costs `O(N)`: one chord per segment. [`Backbone::position_quadrature`]
//! integrates `t(s)` by composite Gauss–Legendre quadrature instead, an independent check
//! of the closed form.
//!
//! # Frame
//!
//! The frame at `s` is `R = R_z(q) R_y(θ) = [e_θ | e_q | t]` with
//! `e_θ = ∂t/∂θ = (cos θ cos q, cos θ sin q, −sin θ)` and `e_q = (−sin q, cos q, 0)`
//! (`e_θ × e_q = t`): the identity for the vertical arm.

use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};

use crate::error::{Error, Result, require_finite, require_positive};
use crate::model::Arm;

/// Position and orientation of the backbone at one arc length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Arc length `s` from the base (m).
    pub s: f64,
    /// Backbone point `r(s)` (m).
    pub position: Vector3<f64>,
    /// Bending angle `θ(s)` from the base axis (rad).
    pub theta: f64,
    /// Azimuth `q(s)` (rad).
    pub q: f64,
}

impl Pose {
    /// The unit tangent `t = (sin θ cos q, sin θ sin q, cos θ)` ([theory §6](crate::theory#6-kinematics)).
    pub fn tangent(&self) -> Vector3<f64> {
        tangent(self.theta, self.q)
    }

    /// The frame `R = R_z(q) R_y(θ)`, columns `[e_θ | e_q | t]` (see the module docs).
    pub fn frame(&self) -> Rotation3<f64> {
        frame(self.theta, self.q)
    }
}

/// The unit tangent `t(θ, q) = (sin θ cos q, sin θ sin q, cos θ)`.
pub fn tangent(theta: f64, q: f64) -> Vector3<f64> {
    let (st, ct) = theta.sin_cos();
    let (sq, cq) = q.sin_cos();
    Vector3::new(st * cq, st * sq, ct)
}

/// The frame `R_z(q) R_y(θ) = [e_θ | e_q | t]` with `e_θ = ∂t/∂θ`, `e_q = (−sin q, cos q, 0)`.
pub fn frame(theta: f64, q: f64) -> Rotation3<f64> {
    let (st, ct) = theta.sin_cos();
    let (sq, cq) = q.sin_cos();
    #[rustfmt::skip]
    let m = Matrix3::new(
        ct * cq, -sq, st * cq,
        ct * sq,  cq, st * sq,
        -st,     0.0, ct,
    );
    Rotation3::from_matrix_unchecked(m)
}

/// `sinc x = sin x / x`, with `sinc 0 = 1`; a Taylor series near 0 keeps full accuracy.
pub fn sinc(x: f64) -> f64 {
    let x2 = x * x;
    if x2 < 1e-2 {
        // Truncation error below x^12/13! < 1e-21 for |x| < 0.1.
        1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0 * (1.0 - x2 / 110.0))))
    } else {
        x.sin() / x
    }
}

/// `D(α, β) = sinc(α + β) − sinc(α − β)` without cancellation: it vanishes like `−2αβ/3`
/// as either argument goes to 0, where the plain difference would lose all relative
/// accuracy.
///
/// - `|α| + |β| < 1/2`: the series `Σ_k (−1)^k [(α+β)^{2k} − (α−β)^{2k}] / (2k+1)!`, with
///   the bracket expanded as `2 Σ_{j odd} C(2k, j) α^j β^{2k−j}` (terms of one sign);
/// - `α` and `β` far apart (`|α² − β²| ≥ max(α², β²)/4`): the product form
///   `2 (α cos α sin β − β sin α cos β) / (α² − β²)`;
/// - otherwise (both large and close) the difference itself, which is then not small.
pub fn sinc_difference(alpha: f64, beta: f64) -> f64 {
    let (a2, b2) = (alpha * alpha, beta * beta);
    if alpha.abs() + beta.abs() < 0.5 {
        // Σ_k (−1)^k/(2k+1)! · 2 Σ_{j odd ≤ 2k−1} C(2k, j) α^j β^{2k−j}; the terms fall
        // like 0.5^{2k}/(2k+1)!, so 10 orders reach far below one ulp.
        let mut total = 0.0;
        let mut factorial = 1.0; // (2k+1)!
        for k in 1..=10usize {
            factorial *= (2 * k) as f64 * (2 * k + 1) as f64;
            let n = 2 * k;
            let mut bracket = 0.0;
            let mut binom = n as f64; // C(n, 1)
            for j in (1..n).step_by(2) {
                bracket += binom * alpha.powi(j as i32) * beta.powi((n - j) as i32);
                // C(n, j+2) = C(n, j) (n−j)(n−j−1) / ((j+1)(j+2))
                binom *= ((n - j) * (n - j - 1)) as f64 / ((j + 1) * (j + 2)) as f64;
            }
            let term = 2.0 * bracket / factorial;
            total += if k % 2 == 1 { -term } else { term };
        }
        total
    } else if (a2 - b2).abs() >= 0.25 * a2.max(b2) {
        let (sa, ca) = alpha.sin_cos();
        let (sb, cb) = beta.sin_cos();
        2.0 * (alpha * ca * sb - beta * sa * cb) / ((alpha - beta) * (alpha + beta))
    } else {
        sinc(alpha + beta) - sinc(alpha - beta)
    }
}

/// The chord `r(L) − r(0)` of one constant-curvature piece of length `length` that starts
/// at angles `(theta0, q0)` with slopes `(kappa_theta, kappa_q)`: the closed form of the
/// module docs. Exact up to rounding for every curvature, including `κ_θ = ±κ_q` and
/// `κ → 0`.
pub fn chord(theta0: f64, q0: f64, kappa_theta: f64, kappa_q: f64, length: f64) -> Vector3<f64> {
    let alpha = 0.5 * kappa_theta * length;
    let beta = 0.5 * kappa_q * length;
    let (st, ct) = (theta0 + alpha).sin_cos();
    let (sq, cq) = (q0 + beta).sin_cos();
    let p = st * (sinc(alpha + beta) + sinc(alpha - beta));
    let r = ct * sinc_difference(alpha, beta);
    let half = 0.5 * length;
    Vector3::new(half * (cq * p + sq * r), half * (sq * p - cq * r), length * ct * sinc(alpha))
}

/// Gauss–Legendre nodes and weights on `[-1, 1]` (Newton's method on `P_n`).
fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        // Tricomi's initial guess, then Newton on the three-term recurrence.
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            // p1 = P_n(x), p0 = P_{n−1}(x)
            dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        out.push((x, 2.0 / ((1.0 - x * x) * dp * dp)));
    }
    out
}

/// A backbone: per-segment lengths and curvatures, with the angles at each joint
/// precomputed (`O(N)`), so every point query costs `O(1)` after locating its segment.
#[derive(Debug, Clone, PartialEq)]
pub struct Backbone {
    lengths: Vec<f64>,
    kappa: Vec<Vector2<f64>>,
    /// Arc length at the start of each segment, and the total at the end (`N + 1` entries).
    s_joint: Vec<f64>,
    /// `(θ, q)` at each joint, base first (`N + 1` entries).
    angle_joint: Vec<Vector2<f64>>,
    /// `r` at each joint, base first (`N + 1` entries).
    r_joint: Vec<Vector3<f64>>,
}

impl Backbone {
    /// The backbone of segments of lengths `lengths` with curvatures `kappa` (base first).
    ///
    /// # Errors
    /// [`Error::NoSegments`] for an empty list; [`Error::DimensionMismatch`] when the two
    /// lists differ in length; [`Error::InvalidParameter`] for a non-positive or
    /// non-finite length or a non-finite curvature.
    pub fn new(lengths: &[f64], kappa: &[Vector2<f64>]) -> Result<Self> {
        if lengths.is_empty() {
            return Err(Error::NoSegments);
        }
        if kappa.len() != lengths.len() {
            return Err(Error::DimensionMismatch {
                field: "kappa".into(),
                expected: lengths.len(),
                found: kappa.len(),
            });
        }
        let n = lengths.len();
        let (mut s_joint, mut angle_joint, mut r_joint) =
            (Vec::with_capacity(n + 1), Vec::with_capacity(n + 1), Vec::with_capacity(n + 1));
        let (mut s, mut angles, mut r) = (0.0, Vector2::zeros(), Vector3::zeros());
        for (i, (&l, k)) in lengths.iter().zip(kappa).enumerate() {
            require_positive(&format!("lengths[{i}]"), l)?;
            require_finite(&format!("kappa[{i}].theta"), k.x)?;
            require_finite(&format!("kappa[{i}].q"), k.y)?;
            s_joint.push(s);
            angle_joint.push(angles);
            r_joint.push(r);
            r += chord(angles.x, angles.y, k.x, k.y, l);
            angles += k * l;
            s += l;
        }
        s_joint.push(s);
        angle_joint.push(angles);
        r_joint.push(r);
        Ok(Backbone { lengths: lengths.to_vec(), kappa: kappa.to_vec(), s_joint, angle_joint, r_joint })
    }

    /// The backbone of `arm` (its segment lengths) at curvatures `kappa`.
    ///
    /// # Errors
    /// As [`Backbone::new`].
    pub fn from_arm(arm: &Arm, kappa: &[Vector2<f64>]) -> Result<Self> {
        let lengths: Vec<f64> = arm.segments().iter().map(|s| s.length()).collect();
        Backbone::new(&lengths, kappa)
    }

    /// The backbone of `arm` at flat curvatures `[κ_θ1, κ_q1, …]` (the state layout of
    /// [`Arm`], e.g. the first `2N` entries of a state vector).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] unless `kappa.len() = 2N`; otherwise as
    /// [`Backbone::new`].
    pub fn from_flat(arm: &Arm, kappa: &[f64]) -> Result<Self> {
        if kappa.len() != 2 * arm.n_segments() {
            return Err(Error::DimensionMismatch {
                field: "kappa".into(),
                expected: 2 * arm.n_segments(),
                found: kappa.len(),
            });
        }
        let per_segment: Vec<Vector2<f64>> = kappa.chunks_exact(2).map(|c| Vector2::new(c[0], c[1])).collect();
        Backbone::from_arm(arm, &per_segment)
    }

    /// Number of segments `N`.
    pub fn n_segments(&self) -> usize {
        self.lengths.len()
    }

    /// Total arc length `Σ l_i`.
    pub fn total_length(&self) -> f64 {
        self.s_joint[self.n_segments()]
    }

    /// The curvatures, base first.
    pub fn kappa(&self) -> &[Vector2<f64>] {
        &self.kappa
    }

    /// The segment lengths, base first.
    pub fn lengths(&self) -> &[f64] {
        &self.lengths
    }

    /// The segment holding arc length `s` (the lower one at a joint) and the local arc
    /// length inside it.
    fn locate(&self, s: f64) -> Result<(usize, f64)> {
        let total = self.total_length();
        // A rounding ulp past the tip (e.g. `total·k/n` for k = n) still means the tip.
        let slack = 4.0 * f64::EPSILON * total;
        if !(s.is_finite() && (-slack..=total + slack).contains(&s)) {
            return Err(Error::invalid("s", s, format!("must lie in [0, {total}]")));
        }
        let s = s.clamp(0.0, total);
        // First joint at or beyond s, minus one: O(log N).
        let i = self.s_joint[1..].partition_point(|&sj| sj < s).min(self.n_segments() - 1);
        Ok((i, (s - self.s_joint[i]).clamp(0.0, self.lengths[i])))
    }

    /// The angles `(θ(s), q(s))`, linear inside each segment and continuous at joints.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `0 ≤ s ≤ total length`.
    pub fn angles(&self, s: f64) -> Result<Vector2<f64>> {
        let (i, u) = self.locate(s)?;
        Ok(self.angle_joint[i] + self.kappa[i] * u)
    }

    /// The unit tangent `t(s)`.
    ///
    /// # Errors
    /// As [`Backbone::angles`].
    pub fn tangent(&self, s: f64) -> Result<Vector3<f64>> {
        let a = self.angles(s)?;
        Ok(tangent(a.x, a.y))
    }

    /// The backbone point `r(s)` by the closed form (`O(1)` after locating `s`).
    ///
    /// # Errors
    /// As [`Backbone::angles`].
    pub fn position(&self, s: f64) -> Result<Vector3<f64>> {
        Ok(self.pose(s)?.position)
    }

    /// Position and angles at arc length `s`.
    ///
    /// # Errors
    /// As [`Backbone::angles`].
    pub fn pose(&self, s: f64) -> Result<Pose> {
        let (i, u) = self.locate(s)?;
        let (a0, k) = (self.angle_joint[i], self.kappa[i]);
        let position = self.r_joint[i] + chord(a0.x, a0.y, k.x, k.y, u);
        let a = a0 + k * u;
        Ok(Pose { s, position, theta: a.x, q: a.y })
    }

    /// The poses at the base, at every joint and at the tip (`N + 1` entries, base first).
    pub fn joints(&self) -> Vec<Pose> {
        (0..=self.n_segments())
            .map(|j| Pose {
                s: self.s_joint[j],
                position: self.r_joint[j],
                theta: self.angle_joint[j].x,
                q: self.angle_joint[j].y,
            })
            .collect()
    }

    /// The tip pose (computed at construction, `O(N)`).
    pub fn tip(&self) -> Pose {
        let n = self.n_segments();
        Pose { s: self.s_joint[n], position: self.r_joint[n], theta: self.angle_joint[n].x, q: self.angle_joint[n].y }
    }

    /// Points along the backbone, `per_segment` equal arc-length steps in each segment,
    /// from the base to the tip (`N·per_segment + 1` points; joints included).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when `per_segment = 0`.
    pub fn points(&self, per_segment: usize) -> Result<Vec<Vector3<f64>>> {
        if per_segment == 0 {
            return Err(Error::invalid("per_segment", 0.0, "must be at least 1"));
        }
        let mut out = Vec::with_capacity(self.n_segments() * per_segment + 1);
        out.push(self.r_joint[0]);
        for i in 0..self.n_segments() {
            let (a0, k, l) = (self.angle_joint[i], self.kappa[i], self.lengths[i]);
            for j in 1..per_segment {
                let u = l * j as f64 / per_segment as f64;
                out.push(self.r_joint[i] + chord(a0.x, a0.y, k.x, k.y, u));
            }
            out.push(self.r_joint[i + 1]);
        }
        Ok(out)
    }

    /// `r(s)` by composite Gauss–Legendre quadrature of the tangent: every segment (up to
    /// `s`) is split into `panels` equal panels with `nodes` Gauss points each. Independent
    /// of the closed form; the error falls like `(|κ| l / panels)^{2·nodes}`.
    ///
    /// # Errors
    /// As [`Backbone::angles`]; [`Error::InvalidParameter`] when `nodes` or `panels` is 0
    /// or `nodes > 64`.
    pub fn position_quadrature(&self, s: f64, nodes: usize, panels: usize) -> Result<Vector3<f64>> {
        if nodes == 0 || nodes > 64 {
            return Err(Error::invalid("nodes", nodes as f64, "must lie in 1..=64"));
        }
        if panels == 0 {
            return Err(Error::invalid("panels", 0.0, "must be at least 1"));
        }
        let (last, u_last) = self.locate(s)?;
        let rule = gauss_legendre(nodes);
        let mut r = Vector3::zeros();
        for i in 0..=last {
            let span = if i == last { u_last } else { self.lengths[i] };
            let (a0, k) = (self.angle_joint[i], self.kappa[i]);
            let h = span / panels as f64;
            for p in 0..panels {
                let mid = (p as f64 + 0.5) * h;
                for &(x, w) in &rule {
                    let u = mid + 0.5 * h * x;
                    let a = a0 + k * u;
                    r += tangent(a.x, a.y) * (0.5 * h * w);
                }
            }
        }
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        for n in [1, 2, 5, 10, 20] {
            let rule = gauss_legendre(n);
            let w: f64 = rule.iter().map(|p| p.1).sum();
            assert!((w - 2.0).abs() < 1e-14, "n = {n}: weights sum {w}");
            // ∫ x^{2n−2} over [−1, 1] = 2/(2n−1)
            let m = (2 * n - 2) as i32;
            let integral: f64 = rule.iter().map(|&(x, w)| w * x.powi(m)).sum();
            assert!((integral - 2.0 / (m as f64 + 1.0)).abs() < 1e-13, "n = {n}: {integral}");
        }
    }

    #[test]
    fn sinc_difference_matches_plain_difference_where_that_is_accurate() {
        for &(a, b) in &[(0.3, 0.1), (0.2, -0.25), (1.0, 0.5), (2.0, 1.9), (-3.0, 0.7), (0.49, 0.0), (0.6, 0.6)] {
            let plain = sinc(a + b) - sinc(a - b);
            assert!((sinc_difference(a, b) - plain).abs() < 1e-15, "({a}, {b})");
        }
        // Leading order −2αβ/3 for tiny arguments, where the plain difference is all noise.
        let (a, b) = (1e-9, 3e-9);
        assert!((sinc_difference(a, b) / (-2.0 * a * b / 3.0) - 1.0).abs() < 1e-15);
        // Tiny α, large β: sinc is even, so D = sinc(β + α) − sinc(β − α) = 2α sinc'(β) + O(α³).
        let (a, b): (f64, f64) = (1e-10, 1.3);
        let dsinc = (b * b.cos() - b.sin()) / (b * b);
        let expected = 2.0 * a * dsinc;
        assert!((sinc_difference(a, b) / expected - 1.0).abs() < 1e-8, "{} vs {expected}", sinc_difference(a, b));
    }
}
