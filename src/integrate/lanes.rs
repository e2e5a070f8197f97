//! Four `f64` lanes with IEEE, never-fused arithmetic lane by lane: the portable SIMD
//! layer of the exponential method's kernels. Each lane's result has the bits of the same
//! expression evaluated on that lane alone; the compiler maps a [`Lanes`] onto one vector
//! register (two under the baseline SSE2, one under AVX2, chosen at run time through
//! `pulp`). Only the operations the kernels use are here.

/// How many values a [`Lanes`] holds.
pub(crate) const LANES: usize = 4;

/// One value per lane (the four lanes are written out, so that the compiler sees a
/// straight-line vector operation).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct Lanes(pub [f64; LANES]);

impl std::ops::Add for Lanes {
    type Output = Lanes;
    #[inline(always)]
    fn add(self, b: Lanes) -> Lanes {
        let (a, b) = (self.0, b.0);
        Lanes([a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]])
    }
}

impl std::ops::Mul for Lanes {
    type Output = Lanes;
    #[inline(always)]
    fn mul(self, b: Lanes) -> Lanes {
        let (a, b) = (self.0, b.0);
        Lanes([a[0] * b[0], a[1] * b[1], a[2] * b[2], a[3] * b[3]])
    }
}

impl Lanes {
    /// `v` in every lane.
    #[inline(always)]
    pub(crate) fn splat(v: f64) -> Lanes {
        Lanes([v; LANES])
    }
}
