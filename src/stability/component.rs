//! The tight check for the per-component classes `component-both` and `component-sum`: the
//! exact per-component worst case ([theory §5](crate::theory#5-the-tight-certificate)).
//!
//! # Why the stacked machinery gains nothing
//!
//! The S-procedure with one multiplier per component, on components that share `A`, `B`
//! and `P`, adds identical blocks: the LMI is the stacked one. What helps is to let the
//! worst `w_k` depend on the **direction** of `x_k`.
//!
//! # The exact worst case
//!
//! Per component, `V̇_k + 2σV_k = x_kᵀ(PĀ + ĀᵀP)x_k + 2 (BᵀP x_k) w_k` is largest at
//! `w_k = m(x_k)·sign(BᵀP x_k)`, `m = η1|e_k| + η2|ė_k|` (`component-sum`) or
//! `min(η1|e_k|, η2|ė_k|)` (`component-both`), so the certificate holds iff
//!
//! ```text
//! f(x) = xᵀ(PA + AᵀP)x + 2|BᵀP x|·m(x) ≤ −2σ xᵀP x   for every x ∈ ℝ².
//! ```
//!
//! `f` is even and homogeneous of degree 2, so only directions `x = (cos φ, sin φ)`,
//! `φ ∈ [0, π]`, matter. Between the breakpoints `e = 0`, `ė = 0`, `BᵀPx = 0` and (for
//! `component-both`) `η1|e| = η2|ė|`, every sign and the branch of the `min` are fixed, so
//! `f(x) = xᵀ M x` with `M = PA + AᵀP + s(PB cᵀ + c BᵀP)` (`s` the sign of `BᵀPx`,
//! `c = (±η1, ±η2)`, or one of its entries for the `min`). For `component-sum` this is the
//! four-vertex linear differential inclusion `w = c_1 e + c_2 ė`, `|c_j| ≤ η_j`, evaluated
//! losslessly. The largest certified `σ` is `−½ max_sectors max_{x ∈ sector} xᵀMx / xᵀPx`,
//! and on a sector (at most a quarter turn) the generalised Rayleigh quotient peaks at an end
//! or at a generalised eigenvector inside it: a closed form, minus a rounding allowance.
//! That exact `σ(P)` is maximised over `P = [[1, c√z], [c√z, z]]` (coordinate searches on
//! `c` and `ln z`) from the stacked tight `P` (which the per-component class, being
//! smaller, certifies at least as fast) and the nominal Lyapunov matrix. Since every
//! candidate is scored by the exact `σ(P)`, the result is never below the stacked rate.

use crate::error::Result;
use crate::model::{UncertaintyBound, UncertaintyClass};
use crate::stability::hinf::sym2_eigenvalues;
use crate::stability::tight::{Mat2, lyapunov_candidate, search_1d};
use crate::stability::{Certificate, Certifier, Failure, Method, SegmentLoop, Slack};

/// Rounds of the coordinate search on `P`.
const ROUNDS: usize = 5;

/// The decay `σ` that `P` certifies exactly for one component of `s` under the
/// per-component `bound` (module docs), `−∞` when `P` is not safely positive definite.
pub(super) fn component_sigma(p: &Mat2, s: &SegmentLoop, bound: &UncertaintyBound) -> f64 {
    let (a0, a1, b2) = (s.a0(), s.a1(), s.b2());
    let (eta1, eta2) = if bound.is_zero() { (0.0, 0.0) } else { (bound.eta1(), bound.eta2()) };
    let both = bound.class() == UncertaintyClass::ComponentBoth;
    // Cholesky P = LLᵀ.
    let l11 = p[0][0].sqrt();
    if !(l11 > 0.0 && l11.is_finite()) {
        return f64::NEG_INFINITY;
    }
    let l21 = p[0][1] / l11;
    let d = p[1][1] - l21 * l21;
    if !(d > 0.0) {
        return f64::NEG_INFINITY;
    }
    let l22 = d.sqrt();
    let (_, pmax) = sym2_eigenvalues(p);
    let pmin = (l11 * l22).powi(2) / pmax;
    if !(pmin > 1e-12 * pmax && pmax.is_finite()) {
        return f64::NEG_INFINITY;
    }
    // PA + AᵀP, A = [[0, 1], [−a0, −a1]].
    let pa = [[-a0 * p[0][1], p[0][0] - a1 * p[0][1]], [-a0 * p[1][1], p[1][0] - a1 * p[1][1]]];
    let lin = [[2.0 * pa[0][0], pa[0][1] + pa[1][0]], [pa[0][1] + pa[1][0], 2.0 * pa[1][1]]];
    let lin_mag = 2.0 * (a0 * p[0][1].abs() + p[0][0] + a1 * p[0][1].abs() + a0 * p[1][1] + a1 * p[1][1]);
    let pb = [b2 * p[0][1], b2 * p[1][1]];
    // Breakpoints in [0, π].
    let pi = std::f64::consts::PI;
    let mut cuts = vec![0.0, 0.5 * pi, pi];
    let bp = (-pb[0]).atan2(pb[1]).rem_euclid(pi);
    cuts.push(bp);
    if both && eta1 > 0.0 && eta2 > 0.0 {
        let t = eta1.atan2(eta2);
        cuts.extend([t, pi - t]);
    }
    cuts.sort_by(f64::total_cmp);
    cuts.dedup();
    // y = Lᵀx; M̃ = L⁻¹ M L⁻ᵀ.
    let lt = |x: [f64; 2]| [l11 * x[0] + l21 * x[1], l22 * x[1]];
    let li = [[1.0 / l11, 0.0], [-l21 / (l11 * l22), 1.0 / l22]];
    let mut worst = f64::NEG_INFINITY;
    let mut mag = lin_mag;
    for w in cuts.windows(2) {
        let (fa, fb) = (w[0], w[1]);
        if !(fb > fa) {
            continue;
        }
        let fm = 0.5 * (fa + fb);
        let (cm, sm) = (fm.cos(), fm.sin());
        let s3 = (pb[0] * cm + pb[1] * sm).signum();
        let (s1, s2) = (cm.signum(), sm.signum());
        let c = if !both {
            [s1 * eta1, s2 * eta2]
        } else if eta1 * cm.abs() < eta2 * sm.abs() {
            [s1 * eta1, 0.0]
        } else {
            [0.0, s2 * eta2]
        };
        let mut m = lin;
        for i in 0..2 {
            for j in 0..2 {
                m[i][j] += s3 * (pb[i] * c[j] + c[i] * pb[j]);
            }
        }
        mag = mag.max(lin_mag + 4.0 * (pb[0].abs() + pb[1].abs()) * (c[0].abs() + c[1].abs()));
        // M̃ = L⁻¹ M L⁻ᵀ.
        let mut lm = [[0.0; 2]; 2];
        for i in 0..2 {
            for j in 0..2 {
                lm[i][j] = li[i][0] * m[0][j] + li[i][1] * m[1][j];
            }
        }
        let mut mt = [[0.0; 2]; 2];
        for i in 0..2 {
            for j in 0..2 {
                mt[i][j] = lm[i][0] * li[j][0] + lm[i][1] * li[j][1];
            }
        }
        let ya = lt([fa.cos(), fa.sin()]);
        let yb = lt([fb.cos(), fb.sin()]);
        let rq = |y: [f64; 2]| {
            let n = y[0] * y[0] + y[1] * y[1];
            (mt[0][0] * y[0] * y[0] + 2.0 * mt[0][1] * y[0] * y[1] + mt[1][1] * y[1] * y[1]) / n
        };
        let mut best = rq(ya).max(rq(yb));
        let cross = |u: [f64; 2], v: [f64; 2]| u[0] * v[1] - u[1] * v[0];
        // Eigenvectors of the symmetric 2×2 M̃.
        let (_, lmax) = sym2_eigenvalues(&mt);
        let (lmin, _) = sym2_eigenvalues(&mt);
        for lam in [lmin, lmax] {
            let v = if mt[0][1].abs() > 1e-300 {
                [mt[0][1], lam - mt[0][0]]
            } else if (mt[0][0] - lam).abs() <= (mt[1][1] - lam).abs() {
                [1.0, 0.0]
            } else {
                [0.0, 1.0]
            };
            for v in [v, [-v[0], -v[1]]] {
                if cross(ya, v) >= 0.0 && cross(v, yb) >= 0.0 {
                    best = best.max(lam);
                }
            }
        }
        worst = worst.max(best);
    }
    let err = 64.0 * f64::EPSILON * (mag / pmin + worst.abs() * pmax / pmin);
    let sigma = -0.5 * (worst + err);
    if sigma.is_nan() { f64::NEG_INFINITY } else { sigma }
}

/// `P = [[1, c√z], [c√z, z]]`.
fn param(c: f64, lz: f64) -> Mat2 {
    let z = lz.exp();
    let off = c * z.sqrt();
    [[1.0, off], [off, z]]
}

/// Maximises [`component_sigma`] over `P` from the starting matrices; `(σ, P)`.
fn best_component_matrix(starts: &[Mat2], s: &SegmentLoop, bound: &UncertaintyBound) -> (f64, Mat2) {
    let mut best = (f64::NEG_INFINITY, [[1.0, 0.0], [0.0, 1.0]]);
    for p in starts {
        if !(p[0][0] > 0.0 && p[1][1] > 0.0) {
            continue;
        }
        let n = p.map(|r| r.map(|v| v / p[0][0]));
        let (mut c, mut lz) = (n[0][1] / n[1][1].sqrt(), n[1][1].ln());
        if !(c.abs() < 1.0 && lz.is_finite()) {
            continue;
        }
        let mut cur = component_sigma(&n, s, bound);
        let (mut wc, mut wz) = (0.5, 4.0);
        for _ in 0..ROUNDS {
            let (lo, hi) = ((c - wc).max(-0.999_999), (c + wc).min(0.999_999));
            let (cc, v) = search_1d(lo, hi, true, |x| component_sigma(&param(x, lz), s, bound));
            if v > cur {
                (c, cur) = (cc, v);
            }
            let (zz, v) = search_1d(lz - wz, lz + wz, true, |x| component_sigma(&param(c, x), s, bound));
            if v > cur {
                (lz, cur) = (zz, v);
            }
            wc *= 0.5;
            wz *= 0.5;
        }
        if cur > best.0 {
            best = (cur, param(c, lz));
        }
    }
    best
}

impl Certifier {
    /// The tight check for a per-component class (see the `component` module docs):
    /// starts from the stacked tight certificate of the implied stacked class.
    pub(super) fn tight_componentwise(&self) -> Result<Certificate> {
        let stacked = self.rebound(self.bound.stacked()).tight()?;
        let mut cert = self.blank(Method::Tight);
        if let Some(f @ Failure::NominalUnstable { .. }) = &stacked.failure {
            cert.failure = Some(f.clone());
            return Ok(cert);
        }
        let mut sigmas = Vec::new();
        let mut ps = Vec::new();
        for (g, (_, s)) in self.loops().enumerate() {
            let mut starts: Vec<Mat2> = lyapunov_candidate(s.a0(), s.a1(), 0.0).into_iter().collect();
            if stacked.certified {
                starts.push(self.loop_matrix(&stacked, g));
            }
            let (sigma, p) = best_component_matrix(&starts, &s, &self.bound);
            sigmas.push(sigma);
            ps.push(p);
        }
        let sigma = sigmas.iter().copied().fold(f64::INFINITY, f64::min);
        if !(sigma > 0.0) {
            // The stacked class's largest scale is a lower bound for the smaller class.
            let max_eta_scale = match stacked.failure {
                Some(Failure::UncertaintyTooLarge { max_eta_scale }) => max_eta_scale,
                _ => None,
            };
            cert.failure = Some(Failure::UncertaintyTooLarge { max_eta_scale });
            return Ok(cert);
        }
        cert.certified = true;
        cert.rate = 2.0 * sigma;
        cert.lyapunov = self.spread(&ps);
        for (g, p) in ps.iter().enumerate() {
            let seg = self.distinct[g];
            let (pmin, pmax) = sym2_eigenvalues(p);
            cert.slacks.push(Slack {
                name: format!("-max per-component worst case (V' + rate V)/V seg {seg}"),
                value: 2.0 * (sigmas[g] - sigma),
            });
            cert.slacks.push(Slack { name: format!("lambda_min(P)/lambda_max(P) seg {seg}"), value: pmin / pmax });
        }
        Ok(cert)
    }
}
