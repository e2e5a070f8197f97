//! The φ-functions of 2×2 matrices, `φ_0(X) = e^X`, `φ_{k+1}(X) = X⁻¹(φ_k(X) − I/k!)`
//! (defined by their series `φ_k(X) = Σ_j X^j/(j + k)!`, so also for singular `X`), by
//! scaling and squaring.
//!
//! `X` is scaled by `2^−s` until `‖X‖∞ ≤ 1/2`; there `φ_3` is its Taylor series to
//! round-off (the term `X^j/(j+3)!` is below `2^−j/(j+3)!`, under `10⁻¹⁷` relative for
//! `j ≥ 14`) and `φ_2, φ_1, φ_0` follow from `φ_k = X φ_{k+1} + I/k!`, where no
//! cancellation can occur at that size. Then `s` doublings
//! `φ_k(2X) = 2^−k [φ_0(X) φ_k(X) + Σ_{j=1..k} φ_j(X)/(k − j)!]` (the functions of one
//! matrix commute) return to `X`. Unlike closed forms through the eigenvalues, nothing
//! here divides by an eigenvalue or an eigenvalue gap, so a repeated, complex or zero
//! eigenvalue needs no special case.

/// A 2×2 matrix, row major.
pub(crate) type M2 = crate::integrate::Block;

const IDENTITY: M2 = [[1.0, 0.0], [0.0, 1.0]];

/// `φ_0 … φ_3` of one matrix.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Phi(pub [M2; 4]);

/// Taylor terms of `φ_3` at `‖X‖∞ ≤ 1/2`.
const TERMS: usize = 15;

#[inline]
fn mul(a: &M2, b: &M2) -> M2 {
    [
        [a[0][0] * b[0][0] + a[0][1] * b[1][0], a[0][0] * b[0][1] + a[0][1] * b[1][1]],
        [a[1][0] * b[0][0] + a[1][1] * b[1][0], a[1][0] * b[0][1] + a[1][1] * b[1][1]],
    ]
}

#[inline]
fn axpy(alpha: f64, x: &M2, y: &M2) -> M2 {
    [[alpha * x[0][0] + y[0][0], alpha * x[0][1] + y[0][1]], [alpha * x[1][0] + y[1][0], alpha * x[1][1] + y[1][1]]]
}

#[inline]
fn scale(alpha: f64, x: &M2) -> M2 {
    [[alpha * x[0][0], alpha * x[0][1]], [alpha * x[1][0], alpha * x[1][1]]]
}

/// `X + c·I`.
#[inline]
fn plus_identity(x: &M2, c: f64) -> M2 {
    [[x[0][0] + c, x[0][1]], [x[1][0], x[1][1] + c]]
}

/// `M·v` for a pair `v`.
#[inline(always)]
pub(crate) fn apply(m: &M2, v: [f64; 2]) -> [f64; 2] {
    [m[0][0] * v[0] + m[0][1] * v[1], m[1][0] * v[0] + m[1][1] * v[1]]
}

/// `1/k!` for `k < TERMS + 3`, each the reciprocal of the product `1·2·…·k` rounded step
/// by step.
const INVERSE_FACTORIALS: [f64; TERMS + 3] = {
    let mut factorial = 1.0;
    let mut inverse = [1.0; TERMS + 3];
    let mut k = 1;
    while k < TERMS + 3 {
        factorial *= k as f64;
        inverse[k] = 1.0 / factorial;
        k += 1;
    }
    inverse
};

/// `φ_0 … φ_3` at `X` with `‖X‖∞ ≤ 1/2`.
fn series(x: &M2) -> Phi {
    // Horner on φ_3 = Σ_j X^j/(j+3)!: p ← I/(j+3)! + X p, from the highest term down.
    let mut p = scale(INVERSE_FACTORIALS[TERMS + 2], &IDENTITY);
    for j in (0..TERMS - 1).rev() {
        p = plus_identity(&mul(x, &p), INVERSE_FACTORIALS[j + 3]);
    }
    let phi3 = p;
    let phi2 = plus_identity(&mul(x, &phi3), 0.5);
    let phi1 = plus_identity(&mul(x, &phi2), 1.0);
    let phi0 = plus_identity(&mul(x, &phi1), 1.0);
    Phi([phi0, phi1, phi2, phi3])
}

/// `φ_k(2X)` from `φ_k(X)`.
fn double(p: &Phi) -> Phi {
    let [p0, p1, p2, p3] = &p.0;
    let d0 = mul(p0, p0);
    let d1 = scale(0.5, &axpy(1.0, &mul(p0, p1), p1));
    let d2 = scale(0.25, &axpy(1.0, &axpy(1.0, &mul(p0, p2), p1), p2));
    let d3 = scale(0.125, &axpy(1.0, &axpy(1.0, &axpy(0.5, p1, &mul(p0, p3)), p2), p3));
    Phi([d0, d1, d2, d3])
}

fn inf_norm(x: &M2) -> f64 {
    (x[0][0].abs() + x[0][1].abs()).max(x[1][0].abs() + x[1][1].abs())
}

/// `(φ(X/2), φ(X))`: the half step's functions come free as the last doubling's input.
pub(crate) fn phi_half_and_full(x: &M2) -> (Phi, Phi) {
    let norm = inf_norm(x);
    // At least one doubling, so that X/2 is on the way; more until ‖X/2^s‖ ≤ 1/2.
    // `bound = 2^(s−1)`, doubled exactly.
    let (mut s, mut bound) = (1, 1.0);
    while norm > bound && s < 1000 {
        s += 1;
        bound *= 2.0;
    }
    let mut p = series(&scale(0.5 / bound, x));
    for _ in 1..s {
        p = double(&p);
    }
    (p, double(&p))
}

/// `φ(X)`.
pub(crate) fn phi(x: &M2) -> Phi {
    phi_half_and_full(x).1
}

#[cfg(test)]
mod tests {
    use super::*;

    /// φ_k of a scalar z by its definition, for |z| large enough to avoid cancellation.
    fn scalar(z: f64) -> [f64; 4] {
        let e = z.exp();
        let p1 = (e - 1.0) / z;
        let p2 = (p1 - 1.0) / z;
        let p3 = (p2 - 0.5) / z;
        [e, p1, p2, p3]
    }

    #[test]
    fn diagonal_matrix_matches_the_scalar_definitions() {
        for (a, b) in [(-3.0, 2.0), (-40.0, -0.7), (-400.0, 5.0)] {
            let p = phi(&[[a, 0.0], [0.0, b]]);
            let (sa, sb) = (scalar(a), scalar(b));
            for k in 0..4 {
                assert!((p.0[k][0][0] - sa[k]).abs() <= 1e-13 * sa[k].abs().max(1e-300), "{a} {k}");
                assert!((p.0[k][1][1] - sb[k]).abs() <= 1e-13 * sb[k].abs(), "{b} {k}");
                assert_eq!(p.0[k][0][1], 0.0);
            }
        }
    }

    #[test]
    fn zero_matrix_gives_the_inverse_factorials() {
        let p = phi(&[[0.0; 2]; 2]);
        for (k, f) in [1.0, 1.0, 0.5, 1.0 / 6.0].iter().enumerate() {
            assert_eq!(p.0[k], scale(*f, &IDENTITY));
        }
    }

    #[test]
    fn jordan_block_matches_the_derivative_formula() {
        // φ_k([[λ, 1], [0, λ]]) = [[φ_k(λ), φ_k'(λ)], [0, φ_k(λ)]]; φ_k' by central
        // differences of the scalar functions at λ = −2 (smooth, well conditioned).
        let l = -2.0;
        let p = phi(&[[l, 1.0], [0.0, l]]);
        let d = 1e-5;
        let (up, dn) = (scalar(l + d), scalar(l - d));
        for k in 0..4 {
            let deriv = (up[k] - dn[k]) / (2.0 * d);
            assert!((p.0[k][0][1] - deriv).abs() < 1e-9, "{k}");
        }
    }
}
