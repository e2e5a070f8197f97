//! H∞ norms: a closed form for the second-order component systems of the tight
//! certificate, a general Hamiltonian-based routine (Boyd–Balakrishnan) for single-input
//! systems, and the stabilising Riccati solution from the Hamiltonian's stable invariant
//! subspace ([theory §5](crate::theory#5-the-tight-certificate)).
//!
//! # The component system
//!
//! Shifted by `σ`, a component of the error loop is `ẋ = (A + σI)x + Bw`,
//! `A = [[0, 1], [−a0, −a1]]`, `B = (0, b2)`, with output `z = E x`,
//! `EᵀE = diag(q1, q2)`. With `u = ω²`, `ā0 = a0 − a1σ + σ²`, `ā1 = a1 − 2σ`:
//!
//! ```text
//! |G(jω)|² = b2² (q1 + q2(ω² + σ²)) / ((ā0 − ω²)² + ā1² ω²),
//! ```
//!
//! a ratio of a linear and a quadratic in `u`, whose supremum over `u ≥ 0` is at `u = 0` or
//! at the positive root of `c1u² + 2c0u − (c1ā0² − c0k) = 0` (`c0 = b2²(q1 + q2σ²)`,
//! `c1 = b2²q2`, `k = ā1² − 2ā0`): [`component_peak`].

use faer::Mat;
use faer::linalg::solvers::Eigen;

use crate::error::{Error, Result};

type C64 = faer::c64;

/// `−max Re λ` of `[[0, 1], [−a0, −a1]]` (positive when exponentially stable).
pub fn slowest_decay(a0: f64, a1: f64) -> f64 {
    let disc = a1 * a1 - 4.0 * a0;
    if disc >= 0.0 {
        // −max root of s² + a1 s + a0; the stable form avoids cancellation.
        let r = disc.sqrt();
        if a1 >= 0.0 { 2.0 * a0 / (a1 + r) } else { 0.5 * (a1 - r) }
    } else {
        0.5 * a1
    }
}

/// `‖E ((sI − (A + σI))⁻¹ B‖∞` for the component system of the [module docs](self):
/// `+∞` when `A + σI` is not Hurwitz. Closed form, `O(1)`.
pub fn component_peak(a0: f64, a1: f64, b2: f64, q1: f64, q2: f64, sigma: f64) -> f64 {
    let ab0 = a0 - a1 * sigma + sigma * sigma;
    let ab1 = a1 - 2.0 * sigma;
    if !(ab0 > 0.0 && ab1 > 0.0) {
        return f64::INFINITY;
    }
    let bb = b2 * b2;
    let c0 = bb * (q1 + q2 * sigma * sigma);
    let c1 = bb * q2;
    let k = ab1 * ab1 - 2.0 * ab0;
    let g = |u: f64| (c0 + c1 * u) / ((ab0 - u).powi(2) + ab1 * ab1 * u);
    let mut best = g(0.0);
    let num = c1 * ab0 * ab0 - c0 * k;
    if num > 0.0 {
        let u = num / (c0 + (c0 * c0 + c1 * num).sqrt());
        if u.is_finite() && u > 0.0 {
            best = best.max(g(u));
        }
    }
    best.sqrt()
}

/// `G(jω) = C (jωI − A)⁻¹ b` for a single-input system, as the Euclidean norm of the output
/// vector.
///
/// # Errors
/// [`Error::DimensionMismatch`] for inconsistent shapes; [`Error::NoConvergence`] when
/// `jωI − A` is singular.
pub fn frequency_response_norm(a: &[Vec<f64>], b: &[f64], c: &[Vec<f64>], omega: f64) -> Result<f64> {
    let n = check_shapes(a, b, c)?;
    // Gaussian elimination with partial pivoting on (jωI − A) x = b.
    let mut m: Vec<Vec<C64>> = (0..n)
        .map(|i| {
            let mut row: Vec<C64> = (0..n).map(|j| C64::new(-a[i][j], if i == j { omega } else { 0.0 })).collect();
            row.push(C64::new(b[i], 0.0));
            row
        })
        .collect();
    for col in 0..n {
        let piv = (col..n).max_by(|&x, &y| m[x][col].norm().total_cmp(&m[y][col].norm())).unwrap_or(col);
        if !(m[piv][col].norm() > 0.0) {
            return Err(Error::NoConvergence(format!("jωI − A is singular at ω = {omega}")));
        }
        m.swap(col, piv);
        for r in col + 1..n {
            let f = m[r][col] / m[col][col];
            for j in col..=n {
                let v = m[col][j];
                m[r][j] -= f * v;
            }
        }
    }
    let mut x = vec![C64::new(0.0, 0.0); n];
    for i in (0..n).rev() {
        let mut s = m[i][n];
        for j in i + 1..n {
            s -= m[i][j] * x[j];
        }
        x[i] = s / m[i][i];
    }
    let mut out = 0.0;
    for row in c {
        let mut z = C64::new(0.0, 0.0);
        for j in 0..n {
            z += x[j] * row[j];
        }
        out += z.norm_sqr();
    }
    Ok(out.sqrt())
}

fn check_shapes(a: &[Vec<f64>], b: &[f64], c: &[Vec<f64>]) -> Result<usize> {
    let n = a.len();
    let bad =
        |field: &str, expected: usize, found: usize| Error::DimensionMismatch { field: field.into(), expected, found };
    if n == 0 {
        return Err(bad("a", 1, 0));
    }
    if let Some(r) = a.iter().find(|r| r.len() != n) {
        return Err(bad("a row", n, r.len()));
    }
    if b.len() != n {
        return Err(bad("b", n, b.len()));
    }
    if let Some(r) = c.iter().find(|r| r.len() != n) {
        return Err(bad("c row", n, r.len()));
    }
    if a.iter().flatten().chain(b).chain(c.iter().flatten()).any(|v| !v.is_finite()) {
        return Err(Error::invalid("system matrices", f64::NAN, "must be finite"));
    }
    Ok(n)
}

fn eigenvalues(m: &Mat<f64>) -> Result<Vec<C64>> {
    m.eigenvalues().map_err(|e| Error::NoConvergence(format!("eigenvalue solver: {e:?}")))
}

/// `‖C (sI − A)⁻¹ b‖∞` of a stable single-input system, by the Boyd–Balakrishnan
/// iteration: `γ > ‖G‖∞` iff the Hamiltonian `[[A, bbᵀ/γ²], [−CᵀC, −Aᵀ]]` has no
/// imaginary-axis eigenvalue; its imaginary eigenvalues at a `γ` below the norm bracket the
/// frequencies where `|G| > γ`, and the midpoints raise the lower bound. Converges to a
/// relative accuracy `rel_tol`. Eigenvalues by faer.
///
/// # Errors
/// [`Error::DimensionMismatch`] for inconsistent shapes; [`Error::Unsupported`] when `A` is
/// not Hurwitz (the norm is infinite); [`Error::NoConvergence`] if the eigen-solver fails or
/// 200 iterations do not reach `rel_tol`.
pub fn hinf_norm(a: &[Vec<f64>], b: &[f64], c: &[Vec<f64>], rel_tol: f64) -> Result<f64> {
    let n = check_shapes(a, b, c)?;
    crate::error::require_positive("rel_tol", rel_tol)?;
    let am = Mat::from_fn(n, n, |i, j| a[i][j]);
    let poles = eigenvalues(&am)?;
    if poles.iter().any(|p| p.re >= 0.0) {
        return Err(Error::Unsupported("A is not Hurwitz: the H∞ norm is infinite".into()));
    }
    // Start from the response at 0 and at every pole's natural frequency / damped peak.
    let mut lower: f64 = frequency_response_norm(a, b, c, 0.0)?;
    for p in &poles {
        for w in [p.im.abs(), p.norm()] {
            lower = lower.max(frequency_response_norm(a, b, c, w)?);
        }
    }
    if lower == 0.0 {
        return Ok(0.0);
    }
    let ctc = |i: usize, j: usize| c.iter().map(|r| r[i] * r[j]).sum::<f64>();
    for _ in 0..200 {
        let g = (1.0 + 2.0 * rel_tol) * lower;
        let h = Mat::from_fn(2 * n, 2 * n, |i, j| match (i < n, j < n) {
            (true, true) => a[i][j],
            (true, false) => b[i] * b[j - n] / (g * g),
            (false, true) => -ctc(i - n, j),
            (false, false) => -a[j - n][i - n],
        });
        let scale = 1.0 + h.norm_max();
        let mut omegas: Vec<f64> =
            eigenvalues(&h)?.into_iter().filter(|z| z.re.abs() <= 1e-9 * scale && z.im >= 0.0).map(|z| z.im).collect();
        if omegas.is_empty() {
            return Ok(lower);
        }
        omegas.sort_by(f64::total_cmp);
        let mut improved = lower;
        for w in omegas.windows(2) {
            improved = improved.max(frequency_response_norm(a, b, c, 0.5 * (w[0] + w[1]))?);
        }
        for &w in &omegas {
            improved = improved.max(frequency_response_norm(a, b, c, w)?);
        }
        if improved <= g * (1.0 - 1e-15) && improved <= lower * (1.0 + 1e-15) {
            // The imaginary eigenvalues are numerical noise at the peak: converged.
            return Ok(lower);
        }
        lower = improved.max(lower);
    }
    Err(Error::NoConvergence("Boyd–Balakrishnan iteration did not converge".into()))
}

/// The stabilising solution of `PĀ + ĀᵀP + PBBᵀP + Q = 0` for a component system
/// (`Ā = A + σI`, `B = (0, b2)`, `Q = diag(q1, q2)`), from the stable invariant subspace
/// `[X1; X2]` of the Hamiltonian `[[Ā, BBᵀ], [−Q, −Āᵀ]]`: `P = X2 X1⁻¹` (faer's
/// non-symmetric eigen-decomposition). Symmetrised; the caller verifies it.
///
/// # Errors
/// [`Error::InvalidParameter`] for a non-finite input;
/// [`Error::NoConvergence`] when the eigen-solver fails, the Hamiltonian has no
/// 2-dimensional stable subspace (eigenvalues on the imaginary axis: the H∞ bound fails),
/// or `X1` is singular.
pub fn component_riccati(a0: f64, a1: f64, b2: f64, q1: f64, q2: f64, sigma: f64) -> Result<[[f64; 2]; 2]> {
    for (name, v) in [("a0", a0), ("a1", a1), ("b2", b2), ("q1", q1), ("q2", q2), ("sigma", sigma)] {
        crate::error::require_finite(name, v)?;
    }
    let abar = [[sigma, 1.0], [-a0, sigma - a1]];
    let h = Mat::from_fn(4, 4, |i, j| match (i < 2, j < 2) {
        (true, true) => abar[i][j],
        (true, false) => {
            if i == 1 && j == 3 {
                b2 * b2
            } else {
                0.0
            }
        }
        (false, true) => {
            if i - 2 == j {
                -[q1, q2][j]
            } else {
                0.0
            }
        }
        (false, false) => -abar[j - 2][i - 2],
    });
    let evd = Eigen::new_from_real(h.as_ref()).map_err(|e| Error::NoConvergence(format!("Hamiltonian EVD: {e:?}")))?;
    let s = evd.S();
    let u = evd.U();
    let scale = 1.0 + h.norm_max();
    let stable: Vec<usize> = (0..4).filter(|&k| s[k].re < -1e-12 * scale).collect();
    if stable.len() != 2 {
        return Err(Error::NoConvergence(format!(
            "the Hamiltonian has {} stable eigenvalues, expected 2 (imaginary-axis eigenvalues: H∞ bound fails)",
            stable.len()
        )));
    }
    let x1 = [[u[(0, stable[0])], u[(0, stable[1])]], [u[(1, stable[0])], u[(1, stable[1])]]];
    let x2 = [[u[(2, stable[0])], u[(2, stable[1])]], [u[(3, stable[0])], u[(3, stable[1])]]];
    let det = x1[0][0] * x1[1][1] - x1[0][1] * x1[1][0];
    let nx = x1.iter().flatten().map(|z| z.norm()).fold(0.0, f64::max);
    if !(det.norm() > 1e-14 * nx * nx) {
        return Err(Error::NoConvergence("X1 of the stable subspace is singular".into()));
    }
    let inv = [[x1[1][1] / det, -x1[0][1] / det], [-x1[1][0] / det, x1[0][0] / det]];
    let mut p = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            p[i][j] = (x2[i][0] * inv[0][j] + x2[i][1] * inv[1][j]).re;
        }
    }
    let off = 0.5 * (p[0][1] + p[1][0]);
    p[0][1] = off;
    p[1][0] = off;
    if p.iter().flatten().any(|v| !v.is_finite()) {
        return Err(Error::NoConvergence("non-finite Riccati solution".into()));
    }
    Ok(p)
}

/// Largest eigenvalue of the S-procedure matrix
/// `[[PĀ + ĀᵀP + Q, PB], [BᵀP, −1]]` ([theory §5](crate::theory#5-the-tight-certificate)): `≤ 0` means
/// `V̇ + 2σV ≤ 0` for every `w` obeying the (multiplied) sector constraints.
pub fn component_lmi_max_eigenvalue(p: &[[f64; 2]; 2], a0: f64, a1: f64, b2: f64, q1: f64, q2: f64, sigma: f64) -> f64 {
    let abar = nalgebra::Matrix2::new(sigma, 1.0, -a0, sigma - a1);
    let pm = nalgebra::Matrix2::new(p[0][0], p[0][1], p[1][0], p[1][1]);
    let top = pm * abar + abar.transpose() * pm + nalgebra::Matrix2::new(q1, 0.0, 0.0, q2);
    let pb = pm * nalgebra::Vector2::new(0.0, b2);
    let m =
        nalgebra::Matrix3::new(top[(0, 0)], top[(0, 1)], pb[0], top[(1, 0)], top[(1, 1)], pb[1], pb[0], pb[1], -1.0);
    m.symmetric_eigenvalues().max()
}

/// Eigenvalues `(λmin, λmax)` of a symmetric 2×2 matrix.
pub fn sym2_eigenvalues(p: &[[f64; 2]; 2]) -> (f64, f64) {
    let (a, b, d) = (p[0][0], 0.5 * (p[0][1] + p[1][0]), p[1][1]);
    let m = 0.5 * (a + d);
    let r = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    (m - r, m + r)
}
