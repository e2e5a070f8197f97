//! One explicit Runge–Kutta engine, driven by a [`Tableau`], fixed-step or adaptive.

use crate::error::{IntegrationError, Result};
use crate::integrate::stepper::{Mode, Stages, StepState, Stepper, forward_to_stepper};
use crate::integrate::{HermiteStep, Integrator, OdeSystem, StepControl, Tableau, Tolerance};

/// Most stages a tableau with a continuous extension may have.
const MAX_STAGES: usize = 16;

/// An explicit Runge–Kutta integrator: one engine for every [`Tableau`], so RK4, fixed and
/// adaptive Dormand–Prince share the same, tested loop.
///
/// Evaluation count: `1` at [`init`](Integrator::init) (`f(t0, y0)`), `+1` for the
/// automatic first step of an adaptive run, then per attempted step `s − 1` stages, plus
/// one evaluation of `f(t + h, y_new)` per accepted step for a non-FSAL tableau (it is the
/// next step's first stage and feeds the dense output).
#[derive(Debug, Clone)]
pub struct ExplicitRk {
    core: Stepper,
    rk: RkStages,
    /// The tableau's continuous extension, laid out for [`Integrator::interpolate`]
    /// (`None`: cubic Hermite).
    dense: Option<DenseRows>,
}

/// Most polynomial degree a tableau's continuous extension may have.
const MAX_DEGREE: usize = 8;

/// The rows of a continuous extension that are not all zero (an all-zero row has weight
/// `+0` at every θ and is skipped, so leaving it out changes no bit), laid out by power
/// and each with where its stage lives after a step: a dense output sample then touches
/// only what it adds.
#[derive(Debug, Clone)]
struct DenseRows {
    degree: usize,
    /// `coef[m][r]`: row `r`'s coefficient of `θ^(m+1)`, zero-padded (never read beyond
    /// `degree` and the row count).
    coef: [[f64; MAX_STAGES]; MAX_DEGREE],
    /// Row `r`'s stage.
    stage: Vec<StageSlot>,
}

/// Where stage `k_j` of the last accepted step is kept.
#[derive(Debug, Clone, Copy)]
enum StageSlot {
    /// `k_0`: the step's start slope, `dense.f0`.
    Start,
    /// The FSAL stage `k_{s−1}`, moved to `dense.f1` on acceptance.
    End,
    /// `stages[j]`.
    Stage(usize),
}

impl DenseRows {
    fn of(tableau: &Tableau) -> Option<Self> {
        let p = tableau.dense?;
        let s = tableau.stages();
        let degree = p.first().map_or(0, |row| row.len());
        let mut coef = [[0.0; MAX_STAGES]; MAX_DEGREE];
        let mut stage = Vec::new();
        for (j, row) in p.iter().enumerate().filter(|(_, row)| row.iter().any(|&c| c != 0.0)) {
            for (m, &c) in row.iter().enumerate() {
                coef[m][stage.len()] = c;
            }
            stage.push(if j == 0 {
                StageSlot::Start
            } else if tableau.fsal && j == s - 1 {
                StageSlot::End
            } else {
                StageSlot::Stage(j)
            });
        }
        Some(DenseRows { degree, coef, stage })
    }

    /// `b_r(θ) = Σ_m p_rm θ^m` for the first `R` rows, each summed in the order of the
    /// textbook loop (`θ^m` by repeated multiplication, terms by rising power): the rows
    /// side by side, so the loop over rows vectorises without changing any row's bits.
    #[inline(always)]
    fn weights<const R: usize>(&self, theta: f64) -> [f64; R] {
        let mut weight = [0.0; R];
        let mut power = 1.0;
        for coef in &self.coef[..self.degree] {
            power *= theta;
            for r in 0..R {
                weight[r] += coef[r] * power;
            }
        }
        weight
    }
}

/// Dense output samples of [`ExplicitRk`] with `R` rows, at each of `times` in turn into
/// the rows of `out`, under [`simd`]'s instruction set.
struct DenseSample<'a, const R: usize> {
    rk: &'a ExplicitRk,
    dense: &'a DenseRows,
    times: &'a [f64],
    out: &'a mut [f64],
}

impl<const R: usize> pulp::WithSimd for DenseSample<'_, R> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let d = &self.rk.core.state.dense;
        let h = d.t1 - d.t0;
        // The last accepted step's stages: k_0 = f0 and, for FSAL, k_{s-1} = f1 (moved
        // there on acceptance); the others are still in place.
        let stage = |r: usize| -> &[f64] {
            match self.dense.stage[r] {
                StageSlot::Start => &d.f0,
                StageSlot::End => &d.f1,
                StageSlot::Stage(j) => &self.rk.rk.stages[j],
            }
        };
        // The stages do not depend on the output time: looked up once for all of `times`
        // (when the tableau has `R` dense rows; the branch for a zero weight looks up the
        // ones it uses at each time).
        let every: Option<[&[f64]; R]> = (self.dense.stage.len() >= R).then(|| std::array::from_fn(stage));
        for (&t, out) in self.times.iter().zip(self.out.chunks_exact_mut(d.y1.len())) {
            if h == 0.0 {
                out.copy_from_slice(&d.y1);
                continue;
            }
            let weight = self.dense.weights::<R>((t - d.t0) / h);
            if let Some(ks) = every.as_ref().filter(|_| weight.iter().all(|&w| w != 0.0)) {
                let hw: [f64; R] = std::array::from_fn(|r| h * weight[r]);
                add_scaled_k(simd, out, &d.y0, &hw, ks);
            } else {
                // A weight that is exactly zero (θ = 0, or a root of b_r) is skipped.
                let mut ks: [&[f64]; R] = [&[]; R];
                let mut hw = [0.0; R];
                let mut used = 0;
                for r in (0..R.min(self.dense.stage.len())).filter(|&r| weight[r] != 0.0) {
                    (ks[used], hw[used]) = (stage(r), h * weight[r]);
                    used += 1;
                }
                add_scaled_plain(out, &d.y0, &hw[..used], &ks[..used]);
            }
        }
    }
}

/// The stages of an explicit tableau.
#[derive(Debug, Clone)]
struct RkStages {
    tableau: Tableau,
    /// `k_1 … k_{s−1}`; slot 0 is unused (`k_0` is the step's start slope, `dense.f1`).
    stages: Vec<Vec<f64>>,
    y_stage: Vec<f64>,
    err: Vec<f64>,
    err3: Vec<f64>,
}

impl ExplicitRk {
    /// `tableau` with a fixed step `dt`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) unless `dt` is finite and
    /// > 0; [`Error::Unsupported`](crate::Error::Unsupported) for an inconsistent tableau.
    pub fn fixed(tableau: Tableau, dt: f64) -> Result<Self> {
        Self::check_tableau(&tableau)?;
        crate::error::require_positive("dt", dt)?;
        Ok(Self::with_mode(tableau, Mode::Fixed { dt }))
    }

    /// `tableau` with adaptive steps under `control`.
    ///
    /// # Errors
    /// [`Error::Unsupported`](crate::Error::Unsupported) if the tableau has no error
    /// estimate or is inconsistent; [`Error::InvalidParameter`](crate::Error::InvalidParameter)
    /// for bad safeguards.
    pub fn adaptive(tableau: Tableau, control: StepControl) -> Result<Self> {
        Self::check_tableau(&tableau)?;
        control.validate()?;
        if tableau.e.is_none() {
            return Err(crate::Error::Unsupported(format!("tableau {} has no error estimate", tableau.name)));
        }
        Ok(Self::with_mode(tableau, Mode::Adaptive(control)))
    }

    /// Classical RK4 with fixed step `dt`.
    ///
    /// # Errors
    /// As [`ExplicitRk::fixed`].
    pub fn rk4(dt: f64) -> Result<Self> {
        Self::fixed(Tableau::RK4, dt)
    }

    /// Adaptive Dormand–Prince 5(4) with tolerances `rtol`, `atol` and default safeguards.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) for non-positive tolerances.
    pub fn dopri5(rtol: f64, atol: f64) -> Result<Self> {
        Self::adaptive(Tableau::DOPRI5, StepControl::new(Tolerance::new(rtol, atol)?))
    }

    /// Adaptive Dormand–Prince 8(5,3) with tolerances `rtol`, `atol`: fewer steps than
    /// Dopri5 at tight tolerances.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) for non-positive tolerances.
    pub fn dop853(rtol: f64, atol: f64) -> Result<Self> {
        Self::adaptive(Tableau::DOP853, StepControl::new(Tolerance::new(rtol, atol)?))
    }

    /// Dormand–Prince 8 with a fixed step `dt` (no error control; for order studies).
    ///
    /// # Errors
    /// As [`ExplicitRk::fixed`].
    pub fn dop853_fixed(dt: f64) -> Result<Self> {
        Self::fixed(Tableau::DOP853, dt)
    }

    /// Dormand–Prince 5 with a fixed step `dt` (no error control; for order studies).
    ///
    /// # Errors
    /// As [`ExplicitRk::fixed`].
    pub fn dopri5_fixed(dt: f64) -> Result<Self> {
        Self::fixed(Tableau::DOPRI5, dt)
    }

    fn check_tableau(tableau: &Tableau) -> Result<()> {
        tableau.validate()?;
        if let Some(p) = tableau.dense {
            if tableau.stages() > MAX_STAGES || p.first().is_some_and(|row| row.len() > MAX_DEGREE) {
                return Err(crate::Error::Unsupported(format!(
                    "tableau {}: dense output supports at most {MAX_STAGES} stages and degree {MAX_DEGREE}",
                    tableau.name
                )));
            }
        }
        Ok(())
    }

    fn with_mode(tableau: Tableau, mode: Mode) -> Self {
        ExplicitRk {
            core: Stepper::new(mode),
            dense: DenseRows::of(&tableau),
            rk: RkStages { tableau, stages: Vec::new(), y_stage: Vec::new(), err: Vec::new(), err3: Vec::new() },
        }
    }

    /// The tableau.
    pub fn tableau(&self) -> &Tableau {
        &self.rk.tableau
    }

    /// The step size the next step will try.
    pub fn next_step_size(&self) -> f64 {
        self.core.sizer.h
    }
}

impl Default for ExplicitRk {
    /// Adaptive Dormand–Prince 5(4) at [`Tolerance::DEFAULT`], the crate's default
    /// integrator.
    fn default() -> Self {
        Self::with_mode(Tableau::DOPRI5, Mode::Adaptive(StepControl::new(Tolerance::DEFAULT)))
    }
}

impl RkStages {
    /// Stages `1 … s−1`, then the solution and (with `estimate`) the error estimates, over
    /// one block of pairs: the component ranges `halves` (the block's `x` and `v` parts),
    /// `rhs` evaluating exactly those pairs. The same kernels as whole-vector stages, on
    /// the block's slices, so every component gets the same operations in the same order.
    fn block_step(
        &mut self,
        state: &mut StepState,
        h: f64,
        halves: &[std::ops::Range<usize>; 2],
        estimate: bool,
        mut rhs: impl FnMut(f64, &[f64], &mut [f64]),
    ) {
        let s = self.tableau.stages();
        let d = &state.dense;
        // The block's part of stages 1 … s−1 (at most MAX_STAGES − 1 of them).
        fn cut<'a>(stages: &'a [Vec<f64>], r: &std::ops::Range<usize>) -> [&'a [f64]; MAX_STAGES] {
            let mut parts: [&[f64]; MAX_STAGES] = [&[]; MAX_STAGES];
            for (p, k) in parts.iter_mut().zip(stages) {
                *p = &k[r.clone()];
            }
            parts
        }
        for i in 1..s {
            for r in halves {
                let rest = cut(&self.stages[1..i], r);
                let a = self.tableau.a[i];
                combine(&mut self.y_stage[r.clone()], &d.y1[r.clone()], h, a, &d.f1[r.clone()], &rest[..i - 1]);
            }
            rhs(d.t1 + self.tableau.c[i] * h, &self.y_stage, &mut self.stages[i]);
        }
        for r in halves {
            let rest = cut(&self.stages[1..s], r);
            let (y_new, err, err3) = (&mut state.y_new, &mut self.err, &mut self.err3);
            solution(&self.tableau, d, [y_new, err, err3], h, r.clone(), &rest[..s - 1], estimate);
        }
    }

    /// The scaled error of the attempted step from `y0` to `y1`.
    fn error_norm(&self, tolerance: &Tolerance, y0: &[f64], y1: &[f64]) -> f64 {
        match self.tableau.e3 {
            None => tolerance.error_norm(&self.err, y0, y1),
            Some(_) => {
                let e5 = tolerance.error_norm(&self.err, y0, y1);
                let e3 = tolerance.error_norm(&self.err3, y0, y1);
                if e5 == 0.0 { 0.0 } else { e5 * e5 / (e5 * e5 + 0.01 * e3 * e3).sqrt() }
            }
        }
    }
}

/// The step's solution `y + h Σ b_j k_j` over components `r` into `y_new` and, for an
/// adaptive step (`estimate`), its error estimates into `err` (and `err3` for a tableau that
/// has one). `rest` holds the stages `k_1 … k_{s−1}` over `r` (whole stage vectors when `r`
/// is everything); `out` is `[y_new, err, err3]` as whole vectors.
fn solution<R: std::ops::Deref<Target = [f64]>>(
    tableau: &Tableau,
    d: &HermiteStep,
    out: [&mut Vec<f64>; 3],
    h: f64,
    r: std::ops::Range<usize>,
    rest: &[R],
    estimate: bool,
) {
    let [y_new, err, err3] = out;
    let (y, f1, y_new, b) = (&d.y1[r.clone()], &d.f1[r.clone()], &mut y_new[r.clone()], tableau.b);
    match tableau.e.filter(|_| estimate) {
        Some(e) => combine_with_error(y_new, &mut err[r.clone()], y, h, b, e, f1, rest),
        None => combine(y_new, y, h, b, f1, rest),
    }
    if let Some(e3) = tableau.e3.filter(|_| estimate) {
        scaled_sum(&mut err3[r], h, e3, f1, rest);
    }
}

impl Stages for RkStages {
    fn error_order(&self) -> u32 {
        self.tableau.error_order
    }

    fn prepare(&mut self, _sys: &mut dyn OdeSystem, _t0: f64, n: usize) -> Result<(), IntegrationError> {
        self.stages.resize_with(self.tableau.stages(), Vec::new);
        for v in self.stages.iter_mut().chain([&mut self.y_stage, &mut self.err, &mut self.err3]) {
            v.resize(n, 0.0);
        }
        Ok(())
    }

    /// Computes stages 1.. and `y_new` for step `h`; stage 0 is `dense.f1`. With a
    /// tolerance it also computes the error estimates (`err`, and `err3` for a tableau that
    /// has one); fixed steps need none.
    fn attempt(
        &mut self,
        sys: &mut dyn OdeSystem,
        state: &mut StepState,
        h: f64,
        tolerance: Option<&Tolerance>,
    ) -> Option<f64> {
        let s = self.tableau.stages();
        let n = state.dense.y1.len();
        if let Some(local) = sys.pair_local().filter(|l| n % 2 == 0 && l.block() < n / 2 && s <= MAX_STAGES) {
            // Block by block through all stages (see `PairLocal`); the error norm below is
            // over the whole step, as for whole-vector stages.
            let (pairs, block) = (n / 2, local.block().max(1));
            for start in (0..pairs).step_by(block) {
                let end = (start + block).min(pairs);
                let halves = [start..end, pairs + start..pairs + end];
                self.block_step(state, h, &halves, tolerance.is_some(), |t, y, dy| {
                    local.rhs_pairs(t, y, dy, start..end)
                });
            }
        } else {
            let d = &state.dense;
            for i in 1..s {
                combine(&mut self.y_stage, &d.y1, h, self.tableau.a[i], &d.f1, &self.stages[1..i]);
                sys.rhs(d.t1 + self.tableau.c[i] * h, &self.y_stage, &mut self.stages[i]);
            }
            let (y_new, err, err3) = (&mut state.y_new, &mut self.err, &mut self.err3);
            solution(&self.tableau, d, [y_new, err, err3], h, 0..n, &self.stages[1..s], tolerance.is_some());
        }
        state.stats.rhs_evals += s as u64 - 1;
        let Some(tolerance) = tolerance else { return Some(0.0) };
        Some(self.error_norm(tolerance, &state.dense.y1, &state.y_new))
    }

    fn end_slope(&mut self, sys: &mut dyn OdeSystem, state: &mut StepState) {
        let d = &mut state.dense;
        if self.tableau.fsal {
            let s = self.tableau.stages();
            std::mem::swap(&mut d.f1, &mut self.stages[s - 1]);
        } else {
            sys.rhs(d.t1, &d.y1, &mut d.f1);
            state.stats.rhs_evals += 1;
        }
    }
}

impl Integrator for ExplicitRk {
    fn name(&self) -> &str {
        let tableau = &self.rk.tableau;
        match self.core.mode {
            Mode::Fixed { .. } if tableau.e.is_some() => match tableau.name {
                "dopri5" => "dopri5-fixed",
                "dop853" => "dop853-fixed",
                other => other,
            },
            _ => tableau.name,
        }
    }

    forward_to_stepper!(rk);

    fn interpolate(&self, t: f64, out: &mut [f64]) {
        self.interpolate_many(std::slice::from_ref(&t), out);
    }

    /// All of `times` under one dispatch to the stage kernels' instruction set.
    fn interpolate_many(&self, times: &[f64], out: &mut [f64]) {
        let d = &self.core.state.dense;
        let Some(dense) = &self.dense else {
            for (&t, out) in times.iter().zip(out.chunks_exact_mut(d.y1.len())) {
                d.eval(t, out);
            }
            return;
        };
        // y(t0 + θh) = y0 + Σ_j (h·b_j(θ)) k_j with b_j(θ) = Σ_m p_jm θ^m, the terms added
        // to y0 in stage order and a zero weight skipped (not added as ±0): the rows'
        // count is dispatched to an unrolled kernel (Dormand–Prince 5 has six).
        let simd = simd();
        match dense.stage.len() {
            1 => simd.dispatch(DenseSample::<1> { rk: self, dense, times, out }),
            2 => simd.dispatch(DenseSample::<2> { rk: self, dense, times, out }),
            3 => simd.dispatch(DenseSample::<3> { rk: self, dense, times, out }),
            4 => simd.dispatch(DenseSample::<4> { rk: self, dense, times, out }),
            5 => simd.dispatch(DenseSample::<5> { rk: self, dense, times, out }),
            6 => simd.dispatch(DenseSample::<6> { rk: self, dense, times, out }),
            7 => simd.dispatch(DenseSample::<7> { rk: self, dense, times, out }),
            _ => simd.dispatch(DenseSample::<MAX_STAGES> { rk: self, dense, times, out }),
        }
    }

    fn has_dense_output(&self) -> bool {
        // Cubic Hermite (global interpolation error O(h⁴)) matches methods up to order 4
        // only. Without its own continuous extension, a higher-order method (DOP853, fixed
        // or adaptive) steps onto every output time instead: cubic Hermite between
        // fixed DOP853 steps of 1e-2 was off by 1e-4 against a step error of 1e-11.
        let tableau = &self.rk.tableau;
        tableau.dense.is_some() || (matches!(self.core.mode, Mode::Fixed { .. }) && tableau.order <= 4)
    }
}

/// The instruction set of the stage kernels, detected at run time: AVX2 (x86-64-v3) where
/// the CPU has it, the baseline (SSE2) otherwise. The kernels are the same Rust code
/// compiled for both; the wider vectors evaluate the same operations in the same order
/// (Rust never contracts `a·b + c` into an FMA), so every path gives the same bits
/// (`stage_kernels_give_the_same_bits_on_every_instruction_set`).
#[inline(always)]
fn simd() -> pulp::Arch {
    pulp::Arch::new()
}

/// The arguments of [`combine_k`], to run it under [`simd`]'s instruction set: pulp compiles
/// an inlined `with_simd` inside a function with those target features (a closure would
/// stay a separate function compiled for the baseline). The stages `R` are whole stage
/// vectors (`Vec<f64>`) or one block's slices of them (`&[f64]`, [`PairLocal`](crate::integrate::PairLocal)).
struct Combine<'a, R, const K: usize> {
    out: &'a mut [f64],
    y: &'a [f64],
    h: f64,
    coef: &'a [f64],
    first: &'a [f64],
    rest: &'a [R],
}

impl<R: std::ops::Deref<Target = [f64]>, const K: usize> pulp::WithSimd for Combine<'_, R, K> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        combine_k::<R, K>(self.out, self.y, self.h, self.coef, self.first, self.rest)
    }
}

/// The arguments of [`combine_with_error_k`], as [`Combine`].
struct CombineWithError<'a, R, const K: usize> {
    y_new: &'a mut [f64],
    err: &'a mut [f64],
    y: &'a [f64],
    h: f64,
    b: &'a [f64],
    e: &'a [f64],
    first: &'a [f64],
    rest: &'a [R],
}

impl<R: std::ops::Deref<Target = [f64]>, const K: usize> pulp::WithSimd for CombineWithError<'_, R, K> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        combine_with_error_k::<R, K>(self.y_new, self.err, self.y, self.h, self.b, self.e, self.first, self.rest)
    }
}

/// The arguments of [`scaled_sum_k`], as [`Combine`].
struct ScaledSum<'a, R, const K: usize> {
    out: &'a mut [f64],
    h: f64,
    coef: &'a [f64],
    first: &'a [f64],
    rest: &'a [R],
}

impl<R: std::ops::Deref<Target = [f64]>, const K: usize> pulp::WithSimd for ScaledSum<'_, R, K> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        scaled_sum_k::<R, K>(self.out, self.h, self.coef, self.first, self.rest)
    }
}

/// `out = y + h·Σ_j coef_j k_j` with `k_0 = first` and `k_j = rest[j − 1]`, summed in the
/// order `j = 0, 1, …` exactly as the plain loop would, so results are bit-for-bit those of
/// the textbook formula.
///
/// Hot path of every explicit step (one call per stage). The stage count (up to 13, enough
/// for DOP853) is dispatched to a const-generic kernel so the sum over `j` is unrolled, every slice is cut to `out.len()`
/// once (no bounds checks inside the loop) and the loop over components vectorises, as
/// wide as [`simd`] allows;
/// with the other changes this more than halves the instruction count of a fig5-bench
/// step against the generic `stages[j][m]` loop.
fn combine<R: std::ops::Deref<Target = [f64]>>(
    out: &mut [f64],
    y: &[f64],
    h: f64,
    coef: &[f64],
    first: &[f64],
    rest: &[R],
) {
    let simd = simd();
    match coef.len() {
        1 => simd.dispatch(Combine::<R, 1> { out, y, h, coef, first, rest }),
        2 => simd.dispatch(Combine::<R, 2> { out, y, h, coef, first, rest }),
        3 => simd.dispatch(Combine::<R, 3> { out, y, h, coef, first, rest }),
        4 => simd.dispatch(Combine::<R, 4> { out, y, h, coef, first, rest }),
        5 => simd.dispatch(Combine::<R, 5> { out, y, h, coef, first, rest }),
        6 => simd.dispatch(Combine::<R, 6> { out, y, h, coef, first, rest }),
        7 => simd.dispatch(Combine::<R, 7> { out, y, h, coef, first, rest }),
        8 => simd.dispatch(Combine::<R, 8> { out, y, h, coef, first, rest }),
        9 => simd.dispatch(Combine::<R, 9> { out, y, h, coef, first, rest }),
        10 => simd.dispatch(Combine::<R, 10> { out, y, h, coef, first, rest }),
        11 => simd.dispatch(Combine::<R, 11> { out, y, h, coef, first, rest }),
        12 => simd.dispatch(Combine::<R, 12> { out, y, h, coef, first, rest }),
        13 => simd.dispatch(Combine::<R, 13> { out, y, h, coef, first, rest }),
        _ => {
            // Tableaus with more stages than the kernels cover: the generic loop.
            for m in 0..out.len() {
                out[m] = y[m] + h * dot(coef, first, rest, m);
            }
        }
    }
}

/// `out = h·Σ_j coef_j k_j` (a second error estimate, DOP853's `err3`), through the same
/// unrolled kernels as [`combine`].
fn scaled_sum<R: std::ops::Deref<Target = [f64]>>(out: &mut [f64], h: f64, coef: &[f64], first: &[f64], rest: &[R]) {
    let simd = simd();
    match coef.len() {
        12 => simd.dispatch(ScaledSum::<R, 12> { out, h, coef, first, rest }),
        13 => simd.dispatch(ScaledSum::<R, 13> { out, h, coef, first, rest }),
        _ => {
            for m in 0..out.len() {
                out[m] = h * dot(coef, first, rest, m);
            }
        }
    }
}

#[inline(always)]
fn scaled_sum_k<R: std::ops::Deref<Target = [f64]>, const K: usize>(
    out: &mut [f64],
    h: f64,
    coef: &[f64],
    first: &[f64],
    rest: &[R],
) {
    let n = out.len();
    let ks: [&[f64]; K] = std::array::from_fn(|j| if j == 0 { &first[..n] } else { &rest[j - 1][..n] });
    let c: [f64; K] = std::array::from_fn(|j| coef[j]);
    for m in 0..n {
        let mut acc = c[0] * ks[0][m];
        for j in 1..K {
            acc += c[j] * ks[j][m];
        }
        out[m] = h * acc;
    }
}

/// `Σ_j coef_j k_j[m]` in order, for the generic fallbacks.
fn dot<R: std::ops::Deref<Target = [f64]>>(coef: &[f64], first: &[f64], rest: &[R], m: usize) -> f64 {
    let mut acc = coef[0] * first[m];
    for (j, &a) in coef.iter().enumerate().skip(1) {
        acc += a * rest[j - 1][m];
    }
    acc
}

#[inline(always)]
fn combine_k<R: std::ops::Deref<Target = [f64]>, const K: usize>(
    out: &mut [f64],
    y: &[f64],
    h: f64,
    coef: &[f64],
    first: &[f64],
    rest: &[R],
) {
    let n = out.len();
    let y = &y[..n];
    // Built here, not by a shared helper returning the array: that cost ≈ 95 instructions
    // more per call on 8-component vectors.
    let ks: [&[f64]; K] = std::array::from_fn(|j| if j == 0 { &first[..n] } else { &rest[j - 1][..n] });
    let c: [f64; K] = std::array::from_fn(|j| coef[j]);
    for m in 0..n {
        let mut acc = c[0] * ks[0][m];
        for j in 1..K {
            acc += c[j] * ks[j][m];
        }
        out[m] = y[m] + h * acc;
    }
}

/// `out = y + Σ_j w_j k_j`, added to `y` one term at a time in the order `j = 0, 1, …`:
/// the dense output's sum (the weights already carry `h`), for any count.
fn add_scaled_plain(out: &mut [f64], y: &[f64], w: &[f64], ks: &[&[f64]]) {
    out.copy_from_slice(y);
    for (&wj, k) in w.iter().zip(ks) {
        for (o, kj) in out.iter_mut().zip(k.iter()) {
            *o += wj * kj;
        }
    }
}

/// [`add_scaled_plain`] for `K` terms in one pass over the components (not one per term),
/// in `simd`'s vectors: the same lane-wise multiplications and additions in the same order,
/// so the same bits. Written with explicit vectors because the compiler left the plain loop
/// scalar once inlined into [`DenseSample`]. With [`DenseRows`], a fig5-bench dense output
/// sample (8 components) costs about 300 instructions, against 760 for one pass per stage.
#[inline(always)]
fn add_scaled_k<S: pulp::Simd, const K: usize>(simd: S, out: &mut [f64], y: &[f64], w: &[f64; K], ks: &[&[f64]; K]) {
    let n = out.len();
    let (y_head, y_tail) = S::as_simd_f64s(&y[..n]);
    let k_split: [(&[S::f64s], &[f64]); K] = std::array::from_fn(|j| S::as_simd_f64s(&ks[j][..n]));
    let wv: [S::f64s; K] = std::array::from_fn(|j| simd.splat_f64s(w[j]));
    let (out_head, out_tail) = S::as_mut_simd_f64s(out);
    for (i, (o, &y)) in out_head.iter_mut().zip(y_head).enumerate() {
        let mut acc = y;
        for j in 0..K {
            acc = simd.add_f64s(acc, simd.mul_f64s(wv[j], k_split[j].0[i]));
        }
        *o = acc;
    }
    for (i, (o, &y)) in out_tail.iter_mut().zip(y_tail).enumerate() {
        let mut acc = y;
        for j in 0..K {
            acc += w[j] * k_split[j].1[i];
        }
        *o = acc;
    }
}

/// `y_new = y + h·Σ b_j k_j` and `err = h·Σ e_j k_j` in one pass over the stages (same
/// operations and order as two [`combine`]-style passes): at large N a step is
/// memory-bound, and this saves reading every stage vector a second time.
#[allow(clippy::too_many_arguments)]
fn combine_with_error<R: std::ops::Deref<Target = [f64]>>(
    y_new: &mut [f64],
    err: &mut [f64],
    y: &[f64],
    h: f64,
    b: &[f64],
    e: &[f64],
    first: &[f64],
    rest: &[R],
) {
    let simd = simd();
    match b.len().max(e.len()) {
        4 => simd.dispatch(CombineWithError::<R, 4> { y_new, err, y, h, b, e, first, rest }),
        5 => simd.dispatch(CombineWithError::<R, 5> { y_new, err, y, h, b, e, first, rest }),
        6 => simd.dispatch(CombineWithError::<R, 6> { y_new, err, y, h, b, e, first, rest }),
        7 => simd.dispatch(CombineWithError::<R, 7> { y_new, err, y, h, b, e, first, rest }),
        8 => simd.dispatch(CombineWithError::<R, 8> { y_new, err, y, h, b, e, first, rest }),
        9 => simd.dispatch(CombineWithError::<R, 9> { y_new, err, y, h, b, e, first, rest }),
        10 => simd.dispatch(CombineWithError::<R, 10> { y_new, err, y, h, b, e, first, rest }),
        11 => simd.dispatch(CombineWithError::<R, 11> { y_new, err, y, h, b, e, first, rest }),
        12 => simd.dispatch(CombineWithError::<R, 12> { y_new, err, y, h, b, e, first, rest }),
        13 => simd.dispatch(CombineWithError::<R, 13> { y_new, err, y, h, b, e, first, rest }),
        _ => {
            for m in 0..y_new.len() {
                y_new[m] = y[m] + h * dot(b, first, rest, m);
                err[m] = h * dot(e, first, rest, m);
            }
        }
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn combine_with_error_k<R: std::ops::Deref<Target = [f64]>, const K: usize>(
    y_new: &mut [f64],
    err: &mut [f64],
    y: &[f64],
    h: f64,
    b: &[f64],
    e: &[f64],
    first: &[f64],
    rest: &[R],
) {
    let n = y_new.len();
    let (y, err) = (&y[..n], &mut err[..n]);
    let ks: [&[f64]; K] = std::array::from_fn(|j| if j == 0 { &first[..n] } else { &rest[j - 1][..n] });
    let (cb, ce): ([f64; K], [f64; K]) = (std::array::from_fn(|j| b[j]), std::array::from_fn(|j| e[j]));
    for m in 0..n {
        let (mut acc, mut er) = (cb[0] * ks[0][m], ce[0] * ks[0][m]);
        for j in 1..K {
            acc += cb[j] * ks[j][m];
            er += ce[j] * ks[j][m];
        }
        y_new[m] = y[m] + h * acc;
        err[m] = h * er;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Values over many binades and both signs, so that any change in the order or the
    /// rounding of the operations shows in the bits.
    fn random_vec(rng: &mut impl Rng, n: usize) -> Vec<f64> {
        (0..n).map(|_| rng.random_range(-1.0..1.0) * 2f64.powi(rng.random_range(-20..20))).collect()
    }

    /// A pendulum chain of `n / 2` uncoupled pendulums with damping: non-linear, so every
    /// stage differs.
    struct Pendulums(usize);

    impl OdeSystem for Pendulums {
        fn dim(&self) -> usize {
            self.0
        }
        fn rhs(&mut self, _t: f64, y: &[f64], dy: &mut [f64]) {
            let m = self.0 / 2;
            for i in 0..m {
                dy[i] = y[m + i];
                dy[m + i] = -(1.0 + i as f64).sin() * y[i].sin() - 0.1 * y[m + i];
            }
        }
    }

    #[test]
    fn dense_output_gives_the_bits_of_the_textbook_sum_in_stage_order() {
        // The reference is the plain formula y0 + Σ_j (h·b_j(θ)) k_j with b_j(θ) summed by
        // rising power and the terms added in stage order (a zero weight skipped), over the
        // tableau's own rows: the row layout and the unrolled kernels must not change a bit.
        for n in [2, 8, 18] {
            let mut sys = Pendulums(n);
            let y0: Vec<f64> = (0..n).map(|i| 0.3 + 0.1 * i as f64).collect();
            let mut rk = ExplicitRk::dopri5(1e-6, 1e-9).unwrap();
            rk.init(&mut sys, 0.0, &y0).unwrap();
            for _ in 0..5 {
                rk.step(&mut sys, 10.0).unwrap();
                let d = &rk.core.state.dense;
                let (h, p, s) = (d.t1 - d.t0, rk.rk.tableau.dense.unwrap(), rk.rk.tableau.stages());
                for theta in [0.0, 1e-9, 0.125, 0.3, 0.5, 0.77, 1.0] {
                    let t = d.t0 + theta * h;
                    let theta = (t - d.t0) / h;
                    let mut reference = d.y0.clone();
                    for (j, row) in p.iter().enumerate() {
                        let (mut w, mut power) = (0.0, 1.0);
                        for &c in row.iter() {
                            power *= theta;
                            w += c * power;
                        }
                        if w == 0.0 {
                            continue;
                        }
                        let k = if j == 0 {
                            &d.f0
                        } else if j == s - 1 {
                            &d.f1
                        } else {
                            &rk.rk.stages[j]
                        };
                        for (o, kj) in reference.iter_mut().zip(k) {
                            *o += h * w * kj;
                        }
                    }
                    let mut out = vec![0.0; n];
                    rk.interpolate(t, &mut out);
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&out), bits(&reference), "n = {n}, θ = {theta}");
                }
            }
        }
    }

    #[test]
    fn stage_kernels_give_the_same_bits_on_every_instruction_set() {
        // Against the plain scalar loops (`dot`, the order of the textbook formula),
        // compiled for the baseline target: the dispatched kernels (AVX2 on a CPU that has
        // it) must agree to the bit for every stage count and for lengths that leave
        // every possible remainder after the vector width.
        eprintln!("stage kernels dispatched to {:?}", simd());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        for stages in 1..=13 {
            for n in (0..40).chain([97, 1000]) {
                let y = random_vec(&mut rng, n);
                let first = random_vec(&mut rng, n);
                let rest: Vec<Vec<f64>> = (1..stages).map(|_| random_vec(&mut rng, n)).collect();
                let (b, e) = (random_vec(&mut rng, stages), random_vec(&mut rng, stages));
                let h = rng.random_range(1e-3..1.0);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                let plain = |c: &[f64]| (0..n).map(|m| y[m] + h * dot(c, &first, &rest, m)).collect::<Vec<_>>();
                let plain_sum = |c: &[f64]| (0..n).map(|m| h * dot(c, &first, &rest, m)).collect::<Vec<_>>();

                let mut out = vec![0.0; n];
                combine(&mut out, &y, h, &b, &first, &rest);
                assert_eq!(bits(&out), bits(&plain(&b)), "combine, {stages} stages, n = {n}");

                let (mut y_new, mut err) = (vec![0.0; n], vec![0.0; n]);
                combine_with_error(&mut y_new, &mut err, &y, h, &b, &e, &first, &rest);
                assert_eq!(bits(&y_new), bits(&plain(&b)), "combine_with_error y, {stages} stages, n = {n}");
                assert_eq!(bits(&err), bits(&plain_sum(&e)), "combine_with_error err, {stages} stages, n = {n}");

                scaled_sum(&mut out, h, &e, &first, &rest);
                assert_eq!(bits(&out), bits(&plain_sum(&e)), "scaled_sum, {stages} stages, n = {n}");
            }
        }
    }
}
