//! Dense LU with partial pivoting on faer's allocation-free low-level API: the work space
//! is sized once, so factorising and solving inside a step allocates nothing.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::lu::partial_pivoting::{factor, solve};
use faer::{Mat, MatMut, Par};

pub(crate) struct DenseLu {
    lu: Mat<f64>,
    perm: Vec<usize>,
    perm_inv: Vec<usize>,
    work: MemBuffer,
}

impl std::fmt::Debug for DenseLu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DenseLu").field("dim", &self.dim()).finish_non_exhaustive()
    }
}

impl Clone for DenseLu {
    fn clone(&self) -> Self {
        let mut c = DenseLu::new(self.lu.nrows());
        c.lu.copy_from(&self.lu);
        c.perm.clone_from(&self.perm);
        c.perm_inv.clone_from(&self.perm_inv);
        c
    }
}

impl DenseLu {
    pub fn new(n: usize) -> Self {
        let req = StackReq::any_of(&[
            factor::lu_in_place_scratch::<usize, f64>(n, n, Par::Seq, Default::default()),
            solve::solve_in_place_scratch::<usize, f64>(n, 1, Par::Seq),
        ]);
        DenseLu { lu: Mat::zeros(n, n), perm: vec![0; n], perm_inv: vec![0; n], work: MemBuffer::new(req) }
    }

    pub fn dim(&self) -> usize {
        self.lu.nrows()
    }

    /// The matrix to factorise; fill it, then call [`DenseLu::factor`].
    pub fn matrix_mut(&mut self) -> MatMut<'_, f64> {
        self.lu.as_mut()
    }

    /// Factorises the matrix in place. Returns `false` if a pivot is zero or not finite.
    pub fn factor(&mut self) -> bool {
        let _ = factor::lu_in_place(
            self.lu.as_mut(),
            &mut self.perm,
            &mut self.perm_inv,
            Par::Seq,
            MemStack::new(&mut self.work),
            Default::default(),
        );
        (0..self.dim()).all(|i| {
            let p = self.lu[(i, i)];
            p != 0.0 && p.is_finite()
        })
    }

    /// Overwrites `rhs` with the solution of `A x = rhs`.
    pub fn solve(&mut self, rhs: &mut [f64]) {
        let n = self.dim();
        let perm = faer::perm::PermRef::new_checked(&self.perm, &self.perm_inv, n);
        solve::solve_in_place(
            self.lu.as_ref(),
            self.lu.as_ref(),
            perm,
            MatMut::from_column_major_slice_mut(rhs, n, 1),
            Par::Seq,
            MemStack::new(&mut self.work),
        );
    }
}
