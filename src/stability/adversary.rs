//! The hardest admissible `h` for a certificate ([theory §5](crate::theory#5-the-tight-certificate)).

use nalgebra::Vector2;

use crate::error::{Error, Result};
use crate::model::{Arm, HModel, UncertaintyBound, flatten_finite};
use crate::stability::Certificate;

/// For a certificate with matrices `P_k` (one per component, [`Certificate::component_lyapunov`]),
/// the admissible `Δh` that maximises `V̇`:
/// `w = m·v/‖v‖` with `v = (Bᵢᵀ P_k x_k)_k` stacked over all components (`k` of segment
/// `i`, `B_i = (0, 2/(l_i I_p,i))`, `x_k = (e_k, ė_k)`), and the largest magnitude the class allows on the
/// stacked norms: `m = min(η1‖e‖, η2‖ė‖)` (`Both`) or `m = η1‖e‖ + η2‖ė‖` (`Sum`). For a
/// per-component class, per component: `w_k = m_k·sign(Bᵢᵀ P_k x_k)` with `m_k` the largest
/// admissible `|Δh_k|` (the exact worst case for `V̇`). For the paper's `V` (eq. 19) `v ∝ βė + γe`, the direction of [theory §4](crate::theory#4-the-lyapunov-argument)'s counterexample.
///
/// `h(κ_d, 0) = 0`, so `Δh = h` around the target it was built for, and it reports the
/// certificate's bound. `O(N)` per evaluation, no allocation.
#[derive(Debug, Clone, PartialEq)]
pub struct Adversary {
    bound: UncertaintyBound,
    target: Vec<f64>,
    /// `Bᵢᵀ P_k` per component (flat layout): `b2·(P_10, P_11)`.
    row: Vec<[f64; 2]>,
}

impl Adversary {
    /// The adversary for `certificate` on `arm` around `target` (`κ_d` per segment), with the
    /// certificate's bound.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when `certificate`, `arm` and `target` disagree on `N`;
    /// [`Error::InvalidParameter`] for a non-finite target; [`Error::Unsupported`] when the
    /// certificate carries no Lyapunov matrix (all zeros).
    pub fn new(certificate: &Certificate, arm: &Arm, target: &[Vector2<f64>]) -> Result<Self> {
        Self::with_bound(certificate, arm, target, certificate.bound)
    }

    /// As [`Adversary::new`] with another bound (e.g. a scaled one, to probe how much
    /// uncertainty a certificate survives).
    ///
    /// # Errors
    /// As [`Adversary::new`].
    pub fn with_bound(
        certificate: &Certificate,
        arm: &Arm,
        target: &[Vector2<f64>],
        bound: UncertaintyBound,
    ) -> Result<Self> {
        let target = flatten_finite("target", target)?;
        arm.check_len("target", target.len() / 2)?;
        arm.check_len("certificate.lyapunov", certificate.n_segments())?;
        if certificate.lyapunov.iter().all(|p| p.iter().flatten().all(|v| *v == 0.0)) {
            return Err(Error::Unsupported("the certificate has no Lyapunov matrix (it did not certify)".into()));
        }
        let row = (0..2 * arm.n_segments())
            .map(|k| {
                let (s, p) = (&arm.segments()[k / 2], certificate.component_matrix(k));
                let b2 = 2.0 / (s.length() * s.inertia_density());
                [b2 * 0.5 * (p[1][0] + p[0][1]), b2 * p[1][1]]
            })
            .collect();
        Ok(Adversary { bound, target, row })
    }

    /// The target `κ_d` (flat layout).
    pub fn target(&self) -> &[f64] {
        &self.target
    }
}

impl HModel for Adversary {
    fn accumulate(&self, _: &Arm, kappa: &[f64], dkappa: &[f64], h: &mut [f64]) {
        if self.bound.class().is_componentwise() {
            // Per component the worst w_k has the largest admissible magnitude and the sign
            // of B_iᵀP_i x_k: the whole budget of every component, each on its own.
            for k in 0..h.len() {
                let (e, de) = (kappa[k] - self.target[k], dkappa[k]);
                let r = &self.row[k];
                let v = r[0] * e + r[1] * de;
                if v != 0.0 {
                    h[k] += self.bound.component_max_magnitude(e, de).copysign(v);
                }
            }
            return;
        }
        let (mut e2, mut de2, mut v2) = (0.0, 0.0, 0.0);
        for k in 0..h.len() {
            let (e, de) = (kappa[k] - self.target[k], dkappa[k]);
            let r = &self.row[k];
            let v = r[0] * e + r[1] * de;
            e2 += e * e;
            de2 += de * de;
            v2 += v * v;
        }
        let m = self.bound.max_magnitude(e2.sqrt(), de2.sqrt());
        if !(v2 > 0.0 && m > 0.0) {
            return;
        }
        let c = m / v2.sqrt();
        for k in 0..h.len() {
            let r = &self.row[k];
            h[k] += c * (r[0] * (kappa[k] - self.target[k]) + r[1] * dkappa[k]);
        }
    }

    fn bound(&self, _: &Arm) -> UncertaintyBound {
        self.bound
    }

    fn check(&self, arm: &Arm) -> Result<()> {
        arm.check_len("Adversary target", self.target.len() / 2)?;
        arm.check_len("Adversary segments", self.row.len() / 2)
    }

    /// The same: the adversary does not read the arm.
    fn over_lengths(&self, _: &Arm, _: [f64; 2], _: &[f64]) -> Option<(UncertaintyBound, f64)> {
        Some((self.bound, 0.0))
    }
}
