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

use crate::integrate::lanes::Lanes;

/// A 2×2 matrix, row major.
pub(crate) type M2 = crate::integrate::Block;

/// `φ_0 … φ_3` of one matrix.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Phi(pub [M2; 4]);

/// Taylor terms of `φ_3` at `‖X‖∞ ≤ 1/2`.
const TERMS: usize = 15;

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

/// A 2×2 matrix in one [`Lanes`], its entries `m00, m01, m10, m11`.
#[inline(always)]
fn pack(m: &M2) -> Lanes {
    Lanes([m[0][0], m[0][1], m[1][0], m[1][1]])
}

#[inline(always)]
fn unpack(m: Lanes) -> M2 {
    let [m00, m01, m10, m11] = m.0;
    [[m00, m01], [m10, m11]]
}

/// `A·B`: each entry `a_i0 b_0j + a_i1 b_1j`, in that order, from two products of
/// permuted copies of `A` and `B`.
#[inline(always)]
fn mul(a: Lanes, b: Lanes) -> Lanes {
    let ([a00, a01, a10, a11], [b00, b01, b10, b11]) = (a.0, b.0);
    Lanes([a00, a00, a10, a10]) * Lanes([b00, b01, b00, b01])
        + Lanes([a01, a01, a11, a11]) * Lanes([b10, b11, b10, b11])
}

/// `X + c·I`. The off-diagonal entries get `−0`, which leaves every value (a zero's sign
/// included) as it is.
#[inline(always)]
fn plus_identity(x: Lanes, c: f64) -> Lanes {
    x + Lanes([c, -0.0, -0.0, c])
}

/// `α·X`.
#[inline(always)]
fn scale(alpha: f64, x: Lanes) -> Lanes {
    Lanes::splat(alpha) * x
}

/// `φ_0 … φ_3` of one matrix, packed.
type Packed = [Lanes; 4];

/// `φ_0 … φ_3` at `X` with `‖X‖∞ ≤ 1/2`.
#[inline(always)]
fn series(x: Lanes) -> Packed {
    // Horner on φ_3 = Σ_j X^j/(j+3)!: p ← I/(j+3)! + X p, from the highest term down.
    let top = INVERSE_FACTORIALS[TERMS + 2];
    let mut p = Lanes([top, 0.0, 0.0, top]);
    for j in (0..TERMS - 1).rev() {
        p = plus_identity(mul(x, p), INVERSE_FACTORIALS[j + 3]);
    }
    let phi3 = p;
    let phi2 = plus_identity(mul(x, phi3), 0.5);
    let phi1 = plus_identity(mul(x, phi2), 1.0);
    let phi0 = plus_identity(mul(x, phi1), 1.0);
    [phi0, phi1, phi2, phi3]
}

/// `φ_k(2X)` from `φ_k(X)`: `φ_k(2X) = 2^−k [φ_0 φ_k + Σ_{j=1..k} φ_j/(k − j)!]` at `X`.
#[inline(always)]
fn double([p0, p1, p2, p3]: Packed) -> Packed {
    let d0 = mul(p0, p0);
    let d1 = scale(0.5, mul(p0, p1) + p1);
    let d2 = scale(0.25, (mul(p0, p2) + p1) + p2);
    let d3 = scale(0.125, ((scale(0.5, p1) + mul(p0, p3)) + p2) + p3);
    [d0, d1, d2, d3]
}

fn inf_norm(x: &M2) -> f64 {
    (x[0][0].abs() + x[0][1].abs()).max(x[1][0].abs() + x[1][1].abs())
}

/// `(φ(X/2), φ(X))`: the half step's functions come free as the last doubling's input.
#[inline(always)]
fn half_and_full(x: &M2) -> (Phi, Phi) {
    let norm = inf_norm(x);
    // At least one doubling, so that X/2 is on the way; more until ‖X/2^s‖ ≤ 1/2.
    // `bound = 2^(s−1)`, doubled exactly.
    let (mut s, mut bound) = (1, 1.0);
    while norm > bound && s < 1000 {
        s += 1;
        bound *= 2.0;
    }
    let mut p = series(scale(0.5 / bound, pack(x)));
    for _ in 1..s {
        p = double(p);
    }
    (Phi(p.map(unpack)), Phi(double(p).map(unpack)))
}

/// The arguments of [`phis_of_scaled`], to run under the widest instruction set the CPU has.
struct Scaled<'a, Put> {
    c: f64,
    blocks: &'a [M2],
    put: Put,
}

impl<Put: FnMut(usize, &Phi, &Phi)> pulp::WithSimd for Scaled<'_, Put> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let Scaled { c, blocks, mut put } = self;
        for (b, m) in blocks.iter().enumerate() {
            let (half, full) = half_and_full(&[[c * m[0][0], c * m[0][1]], [c * m[1][0], c * m[1][1]]]);
            put(b, &half, &full);
        }
    }
}

/// `(φ(cM/2), φ(cM))` of every block `M` of `blocks`, handed to `put` with the block's
/// index, under `simd` (the CPU's widest instruction set).
///
/// Each matrix sits in one [`Lanes`] (its four entries), so that a product is two vector
/// multiplications of permuted copies and one addition, and a block's φ-functions stay in
/// four registers through the doublings. The arithmetic is IEEE and never fused, in the
/// order of the entry-by-entry formulas, so the bits are those of the same scaling and
/// squaring written entry by entry.
pub(crate) fn phis_of_scaled(simd: pulp::Arch, c: f64, blocks: &[M2], put: impl FnMut(usize, &Phi, &Phi)) {
    simd.dispatch(Scaled { c, blocks, put });
}

/// `φ(X)` of one matrix.
#[cfg(test)]
pub(crate) fn phi(x: &M2) -> Phi {
    let mut out = Phi::default();
    phis_of_scaled(pulp::Arch::new(), 1.0, std::slice::from_ref(x), |_, _, full| out = *full);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The one-matrix scaling and squaring, matrix by matrix: the reference the lanes must
    /// reproduce bit for bit.
    mod one_matrix {
        use super::super::{INVERSE_FACTORIALS, M2, Phi, TERMS, inf_norm};

        pub(super) const IDENTITY: M2 = [[1.0, 0.0], [0.0, 1.0]];

        fn mul(a: &M2, b: &M2) -> M2 {
            [
                [a[0][0] * b[0][0] + a[0][1] * b[1][0], a[0][0] * b[0][1] + a[0][1] * b[1][1]],
                [a[1][0] * b[0][0] + a[1][1] * b[1][0], a[1][0] * b[0][1] + a[1][1] * b[1][1]],
            ]
        }

        fn axpy(alpha: f64, x: &M2, y: &M2) -> M2 {
            [
                [alpha * x[0][0] + y[0][0], alpha * x[0][1] + y[0][1]],
                [alpha * x[1][0] + y[1][0], alpha * x[1][1] + y[1][1]],
            ]
        }

        pub(super) fn scale(alpha: f64, x: &M2) -> M2 {
            [[alpha * x[0][0], alpha * x[0][1]], [alpha * x[1][0], alpha * x[1][1]]]
        }

        fn plus_identity(x: &M2, c: f64) -> M2 {
            [[x[0][0] + c, x[0][1]], [x[1][0], x[1][1] + c]]
        }

        fn series(x: &M2) -> Phi {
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

        fn double(p: &Phi) -> Phi {
            let [p0, p1, p2, p3] = &p.0;
            let d0 = mul(p0, p0);
            let d1 = scale(0.5, &axpy(1.0, &mul(p0, p1), p1));
            let d2 = scale(0.25, &axpy(1.0, &axpy(1.0, &mul(p0, p2), p1), p2));
            let d3 = scale(0.125, &axpy(1.0, &axpy(1.0, &axpy(0.5, p1, &mul(p0, p3)), p2), p3));
            Phi([d0, d1, d2, d3])
        }

        pub(super) fn half_and_full(x: &M2) -> (Phi, Phi) {
            let norm = inf_norm(x);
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
    }

    use one_matrix::IDENTITY;

    fn bits(p: &Phi) -> Vec<u64> {
        p.0.iter().flatten().flatten().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn packed_matrices_give_the_bits_of_the_entry_by_entry_scaling_and_squaring() {
        // Norms from 0 to 10⁴ (1 to 15 doublings), closed-loop-like blocks, a Jordan
        // block, signed zeros, a non-finite entry.
        let c = 1.7;
        let mats: Vec<M2> = vec![
            [[0.0, 1.0], [-156.0, -42.0]],
            [[0.0; 2]; 2],
            [[-2.0, 1.0], [0.0, -2.0]],
            [[1e-3, -4e-4], [2e-4, 3e-3]],
            [[0.0, 1.0], [-9000.0, -300.0]],
            [[0.3, f64::NAN], [0.0, 1.0]],
            [[-40.0, 0.0], [0.0, -0.7]],
            [[-0.0, 0.0], [-1.0, -0.0]],
        ];
        let mut got = vec![(Phi::default(), Phi::default()); mats.len()];
        phis_of_scaled(pulp::Arch::new(), c, &mats, |i, h, f| got[i] = (*h, *f));
        for (m, (h, f)) in mats.iter().zip(&got) {
            let (rh, rf) = one_matrix::half_and_full(&one_matrix::scale(c, m));
            assert_eq!((bits(h), bits(f)), (bits(&rh), bits(&rf)), "{m:?}");
        }
        // The baseline instruction set gives the same bits as the widest.
        let mut scalar = vec![Phi::default(); mats.len()];
        let put = |i: usize, _: &Phi, f: &Phi| scalar[i] = *f;
        pulp::WithSimd::with_simd(Scaled { c, blocks: &mats, put }, pulp::Scalar::new());
        for (m, f) in mats.iter().zip(&scalar) {
            assert_eq!(bits(f), bits(&one_matrix::half_and_full(&one_matrix::scale(c, m)).1), "{m:?}");
        }
    }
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
            assert_eq!(p.0[k], one_matrix::scale(*f, &IDENTITY));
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
