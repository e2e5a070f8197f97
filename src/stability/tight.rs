//! The tight certificate (MODEL.md §5): a general quadratic `V = Σ_k x_kᵀ P_i x_k` per
//! component, found with the S-procedure and the KYP lemma, then verified directly.
//!
//! # Derivation
//!
//! Per component, `ẋ = A x + B w`, `A = [[0, 1], [−a0, −a1]]`, `a0 = (EI* + c*K1)/I_p`,
//! `a1 = (b + c*K2)/I_p`, `B = (0, 2/(l I_p))`, `w = Δh` (eq. 12). For `V̇ ≤ −2σV` write
//! `Ā = A + σI`; then `V̇ + 2σV = Σ_k 2x_kᵀP(Ā x_k + B w_k)`. The class constraints are sums
//! over components of quadratic forms:
//!
//! - `Both`: `η1²‖e‖² − ‖w‖² ≥ 0` and `η2²‖ė‖² − ‖w‖² ≥ 0`; multipliers `θ, 1 − θ ≥ 0`
//!   (normalised so the `‖w‖²` weight is 1; the absolute scale is absorbed by `P`);
//! - `Sum`: `(η1‖e‖ + η2‖ė‖)² ≤ (1+ρ)η1²‖e‖² + (1+1/ρ)η2²‖ė‖²` (Young, any `ρ > 0`), one
//!   multiplier.
//!
//! Adding them (S-procedure) gives `V̇ + 2σV ≤ Σ_k [x_k; w_k]ᵀ M [x_k; w_k]` with
//!
//! ```text
//! M = [[PĀ + ĀᵀP + Q, PB], [BᵀP, −1]],   Q = diag(q1, q2) = EᵀE,
//! Both: Q = diag(θη1², (1−θ)η2²)        Sum: Q = diag((1+ρ)η1², (1+1/ρ)η2²).
//! ```
//!
//! `M ⪯ 0` per component suffices for the stacked arm (it is a sum over components, so the
//! adversary may put its whole budget on one component and still cannot win). By the KYP
//! lemma a `P` with `M ≺ 0` exists iff `Ā` is Hurwitz and `‖E(sI − Ā)⁻¹B‖∞ < 1`
//! ([`hinf::component_peak`], closed form). So: bisection on `σ`, a 1-D search on the
//! multiplier (the feasible multipliers at fixed `σ` form an interval, so `σ*` is
//! quasi-concave in it: coarse grid, then golden section), `P` from the Hamiltonian's stable
//! subspace ([`hinf::component_riccati`]) at a slightly smaller `σ` with `Q` slightly
//! inflated (so `P ≻ 0` and `M ≺ 0` strictly), and finally the direct check
//! `λmax(M) ≤ tol` with the true `Q` before anything is returned.
//!
//! Different segments get their own `P_i`, but share `σ` and the multiplier (the
//! constraints are on the stacked norms). The reported rate is the worst segment's.

use crate::error::Result;
use crate::model::{UncertaintyBound, UncertaintyClass};
use crate::stability::hinf::{component_lmi_max_eigenvalue, component_peak, component_riccati, sym2_eigenvalues};
use crate::stability::{Certificate, Certifier, Failure, Method, Multiplier, SegmentLoop, Slack};

/// Grid points of the multiplier search before golden-section refinement.
const GRID: usize = 17;
/// Bisection steps on σ.
const BISECT: usize = 52;

/// How the multiplier parameter `m ∈ [0, 1]` maps to the weights `(q1, q2)`.
#[derive(Debug, Clone, Copy)]
struct Weights {
    class: UncertaintyClass,
    e1: f64,
    e2: f64,
}

impl Weights {
    fn new(bound: &UncertaintyBound) -> Self {
        let zero = bound.is_zero();
        Weights {
            class: bound.class(),
            e1: if zero { 0.0 } else { bound.eta1() * bound.eta1() },
            e2: if zero { 0.0 } else { bound.eta2() * bound.eta2() },
        }
    }

    /// Range of `m` searched, or `None` when a single value is optimal.
    fn range(&self) -> Option<(f64, f64)> {
        match self.class {
            _ if self.e1 == 0.0 && self.e2 == 0.0 => None,
            UncertaintyClass::Both => Some((0.0, 1.0)),
            UncertaintyClass::Sum if self.e1 == 0.0 || self.e2 == 0.0 => None,
            UncertaintyClass::Sum => Some((1e-9, 1.0 - 1e-9)),
        }
    }

    /// The single optimal `m` when [`Weights::range`] is `None`.
    fn fixed(&self) -> f64 {
        if self.e1 == 0.0 { 0.0 } else { 1.0 }
    }

    /// `(q1, q2)`. Both: `θ = m`. Sum: `t = m = 1/(1+ρ)`, `q = (η1²/t, η2²/(1−t))`.
    fn q(&self, m: f64) -> (f64, f64) {
        match self.class {
            UncertaintyClass::Both => (m * self.e1, (1.0 - m) * self.e2),
            UncertaintyClass::Sum => {
                let q1 = if self.e1 == 0.0 { 0.0 } else { self.e1 / m };
                let q2 = if self.e2 == 0.0 { 0.0 } else { self.e2 / (1.0 - m) };
                (q1, q2)
            }
        }
    }

    fn multiplier(&self, m: f64) -> Option<Multiplier> {
        if self.e1 == 0.0 && self.e2 == 0.0 {
            return None;
        }
        Some(match self.class {
            UncertaintyClass::Both => Multiplier::Theta(m),
            UncertaintyClass::Sum if m <= 0.0 => Multiplier::Rho(f64::MAX),
            UncertaintyClass::Sum => Multiplier::Rho((1.0 - m) / m),
        })
    }
}

fn peak_all(loops: &[SegmentLoop], q: (f64, f64), sigma: f64) -> f64 {
    loops.iter().map(|s| component_peak(s.a0(), s.a1(), s.b2(), q.0, q.1, sigma)).fold(0.0, f64::max)
}

/// Largest σ with all peaks `< 1`; if even `σ = 0` fails, `1 − peak(σ = 0) ≤ 0`, so that
/// the function stays unimodal in the multiplier (the peak at σ = 0 is convex in it and
/// smallest inside the feasible interval) and the search walks towards feasibility instead
/// of facing a flat plateau.
fn best_sigma(loops: &[SegmentLoop], q: (f64, f64)) -> f64 {
    let p0 = peak_all(loops, q, 0.0);
    if !(p0 < 1.0) {
        return if p0.is_finite() { 1.0 - p0 } else { f64::MIN };
    }
    let mut lo = 0.0;
    let mut hi = loops.iter().map(SegmentLoop::slowest_decay).fold(f64::INFINITY, f64::min);
    for _ in 0..BISECT {
        let mid = 0.5 * (lo + hi);
        if peak_all(loops, q, mid) < 1.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Maximises (`maximise = true`) or minimises a unimodal `f` on `[lo, hi]`: grid, then
/// golden section around the best grid point. Returns `(argbest, best)`.
fn search_1d(lo: f64, hi: f64, maximise: bool, f: impl Fn(f64) -> f64) -> (f64, f64) {
    let better = |a: f64, b: f64| if maximise { a > b } else { a < b };
    let step = (hi - lo) / (GRID - 1) as f64;
    let mut best = (lo, f(lo));
    for k in 1..GRID {
        let m = if k + 1 == GRID { hi } else { lo + k as f64 * step };
        let v = f(m);
        if better(v, best.1) {
            best = (m, v);
        }
    }
    let (mut a, mut b) = ((best.0 - step).max(lo), (best.0 + step).min(hi));
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (b - phi * (b - a), a + phi * (b - a));
    let (mut f1, mut f2) = (f(x1), f(x2));
    // 0.618^34 ≈ 8e-8 of the bracket: far below what the rate tolerance needs.
    for _ in 0..34 {
        if better(f1, f2) {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - phi * (b - a);
            f1 = f(x1);
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + phi * (b - a);
            f2 = f(x2);
        }
    }
    for (x, v) in [(x1, f1), (x2, f2)] {
        if better(v, best.1) {
            best = (x, v);
        }
    }
    best
}

impl Certifier {
    /// The tight certificate (MODEL.md §5; see the `tight` module docs for the derivation):
    /// the largest `σ` such that `V = Σ x_kᵀ P_i x_k` decays as `V̇ ≤ −2σV` under every
    /// admissible `Δh`, the multiplier, and `P_i` per segment, verified directly
    /// (`λmax(M) ≤ 0` up to rounding) before it is returned. `rate = 2σ`.
    ///
    /// When no certificate exists, `failure` says why: a nominally unstable segment, or an
    /// uncertainty too large, with the largest scale `s` such that `(sη1, sη2)` would still
    /// certify (`s = 1/min_mult max_i ‖E G_i‖∞` at `σ = 0`).
    ///
    /// # Errors
    /// None at present: a failed eigen-decomposition or Riccati solve is retried with a
    /// larger back-off on σ and, if it keeps failing, reported as
    /// [`Failure::VerificationFailed`] inside an uncertified certificate. The `Result` is kept
    /// so a future solver can report [`Error::NoConvergence`](crate::Error::NoConvergence).
    pub fn tight(&self) -> Result<Certificate> {
        let mut cert = self.blank(Method::Tight);
        if let Some(f) = self.nominal_failure() {
            cert.failure = Some(f);
            return Ok(cert);
        }
        let loops: Vec<SegmentLoop> = self.loops().map(|(_, s)| s).collect();
        let w = Weights::new(&self.bound);
        let (m, sigma) = match w.range() {
            None => (w.fixed(), best_sigma(&loops, w.q(w.fixed()))),
            Some((lo, hi)) => search_1d(lo, hi, true, |m| best_sigma(&loops, w.q(m))),
        };
        if sigma <= 0.0 {
            cert.failure = Some(Failure::UncertaintyTooLarge { max_eta_scale: Some(self.max_eta_scale(&loops, &w)) });
            return Ok(cert);
        }
        let q = w.q(m);
        let mut last_eig = f64::NAN;
        for backoff in [1e-4, 1e-3, 1e-2, 1e-1] {
            let sc = sigma * (1.0 - backoff);
            for delta in [1e-6, 1e-8, 1e-4] {
                let base =
                    if q.0.max(q.1) > 0.0 { q.0.max(q.1) } else { 0.25 / peak_all(&loops, (1.0, 1.0), sc).powi(2) };
                let qr = (q.0 * (1.0 + delta) + delta * base, q.1 * (1.0 + delta) + delta * base);
                if !(peak_all(&loops, qr, sc) < 1.0) {
                    continue;
                }
                match self.verified_matrices(&loops, q, qr, sc)? {
                    Ok((ps, slacks)) => {
                        cert.certified = true;
                        cert.rate = 2.0 * sc;
                        cert.lyapunov = self.spread(&ps);
                        cert.multiplier = w.multiplier(m);
                        cert.slacks = slacks;
                        return Ok(cert);
                    }
                    Err(eig) => last_eig = eig,
                }
            }
        }
        cert.multiplier = w.multiplier(m);
        cert.failure = Some(Failure::VerificationFailed { max_eigenvalue: last_eig });
        Ok(cert)
    }

    /// `P_i` from the Riccati equation with inflated weights `qr`, verified against the
    /// true weights `q`. `Ok(Err(λ))` when verification fails with largest eigenvalue `λ`.
    #[allow(clippy::type_complexity)]
    fn verified_matrices(
        &self,
        loops: &[SegmentLoop],
        q: (f64, f64),
        qr: (f64, f64),
        sigma: f64,
    ) -> Result<std::result::Result<(Vec<[[f64; 2]; 2]>, Vec<Slack>), f64>> {
        let mut ps = Vec::with_capacity(loops.len());
        let mut slacks = Vec::new();
        for (g, s) in loops.iter().enumerate() {
            let seg = self.distinct[g];
            let (a0, a1, b2) = (s.a0(), s.a1(), s.b2());
            let p = match component_riccati(a0, a1, b2, qr.0, qr.1, sigma) {
                Ok(p) => p,
                Err(_) => return Ok(Err(f64::NAN)),
            };
            let eig = component_lmi_max_eigenvalue(&p, a0, a1, b2, q.0, q.1, sigma);
            let (pmin, pmax) = sym2_eigenvalues(&p);
            let scale = 1.0 + pmax * (a0.abs() + a1.abs() + 2.0 * sigma + b2) + q.0 + q.1;
            if !(eig <= 1e-10 * scale && pmin > 0.0) {
                return Ok(Err(eig));
            }
            slacks.push(Slack { name: format!("-lambda_max(LMI) seg {seg}"), value: -eig });
            slacks.push(Slack { name: format!("lambda_min(P) seg {seg}"), value: pmin });
            slacks.push(Slack {
                name: format!("1 - Hinf peak seg {seg}"),
                value: 1.0 - component_peak(a0, a1, b2, q.0, q.1, sigma),
            });
            ps.push(p);
        }
        Ok(Ok((ps, slacks)))
    }

    /// `sup s` such that `(sη1, sη2)` certifies: `1 / min_m max_i ‖E_m G_i‖∞` at `σ = 0`.
    fn max_eta_scale(&self, loops: &[SegmentLoop], w: &Weights) -> f64 {
        let peak = |m: f64| peak_all(loops, w.q(m), 0.0);
        let p = match w.range() {
            None => peak(w.fixed()),
            Some((lo, hi)) => search_1d(lo, hi, false, peak).1,
        };
        if p > 0.0 { 1.0 / p } else { f64::INFINITY }
    }

    /// The largest factor `s` such that the tight check certifies `(s·η1, s·η2)` (same
    /// class) at some `σ > 0`: `1 / min_mult max_i ‖E_mult G_i‖∞` at `σ = 0` (supremum, not
    /// attained). `None` when the nominal loop is unstable; `+∞` for a zero bound direction.
    pub fn max_uncertainty_scale(&self) -> Option<f64> {
        if self.nominal_failure().is_some() {
            return None;
        }
        let loops: Vec<SegmentLoop> = self.loops().map(|(_, s)| s).collect();
        Some(self.max_eta_scale(&loops, &Weights::new(&self.bound)))
    }

    /// The nominal loop's slowest decay rate `min_i (−max Re λ(A_i))` (MODEL.md §5: the
    /// tight `σ` can never exceed it).
    pub fn nominal_decay(&self) -> f64 {
        self.loops().map(|(_, s)| s.slowest_decay()).fold(f64::INFINITY, f64::min)
    }
}
