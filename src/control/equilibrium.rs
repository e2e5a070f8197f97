//! Static equilibria of the closed loop.

use nalgebra::{DMatrix, DVector, Vector2};

use crate::control::Controller;
use crate::error::{Error, Result};
use crate::model::{Arm, HModel, flatten_finite};

/// The curvatures `κ` at which the closed loop rests (`κ̇ = 0`, `κ̈ = 0`): the root of
/// `F(κ) = c* τ(0, κ, 0) + (2/l) h(κ, 0) − EI* κ` (eq. 2 at rest), found by Newton's method
/// from `guess` with a finite-difference Jacobian.
///
/// # Errors
/// [`Error::Unsupported`] for a law with continuous states or a sampling period: its
/// torque at rest depends on more than `κ` (an integral, a held command);
/// [`Error::DimensionMismatch`] if `guess`, `h` or `controller` do not fit `arm`;
/// [`Error::NoConvergence`] if Newton's method fails (singular Jacobian, no root nearby).
pub fn static_equilibrium(
    arm: &Arm,
    h: &dyn HModel,
    controller: &dyn Controller,
    guess: &[Vector2<f64>],
) -> Result<Vec<Vector2<f64>>> {
    arm.check_len("guess", guess.len())?;
    h.check(arm)?;
    controller.check(arm)?;
    if controller.state_dim() > 0 || controller.sample_period().is_some() {
        return Err(Error::Unsupported(
            "the static equilibrium of a law with continuous states or a sampling period".into(),
        ));
    }
    let n2 = 2 * arm.n_segments();
    let zeros = vec![0.0; n2];
    let mut tau = vec![0.0; n2];
    let mut residual = |kappa: &[f64], out: &mut [f64]| {
        controller.torque(0.0, kappa, &zeros, &[], &mut tau);
        out.fill(0.0);
        h.accumulate(arm, kappa, &zeros, out);
        for (i, s) in arm.segments().iter().enumerate() {
            for k in 2 * i..2 * i + 2 {
                out[k] = s.static_residual(kappa[k], out[k], tau[k]);
            }
        }
    };
    let mut kappa = flatten_finite("guess", guess)?;
    let mut f = vec![0.0; n2];
    let mut f_shift = vec![0.0; n2];
    for _ in 0..50 {
        residual(&kappa, &mut f);
        let mut jac = DMatrix::zeros(n2, n2);
        for j in 0..n2 {
            let delta = f64::EPSILON.sqrt() * kappa[j].abs().max(1.0);
            let saved = kappa[j];
            kappa[j] = saved + delta;
            residual(&kappa, &mut f_shift);
            kappa[j] = saved;
            for i in 0..n2 {
                jac[(i, j)] = (f_shift[i] - f[i]) / delta;
            }
        }
        let step = jac
            .lu()
            .solve(&DVector::from_column_slice(&f))
            .ok_or_else(|| Error::NoConvergence("static equilibrium: singular Jacobian".into()))?;
        let mut size: f64 = 0.0;
        for (k, dk) in kappa.iter_mut().zip(step.iter()) {
            *k -= dk;
            size = size.max(dk.abs() / (1.0 + k.abs()));
        }
        if !size.is_finite() {
            break;
        }
        if size < 1e-13 {
            return Ok(kappa.chunks_exact(2).map(|c| Vector2::new(c[0], c[1])).collect());
        }
    }
    Err(Error::NoConvergence("static equilibrium: Newton's method did not converge in 50 iterations".into()))
}
