//! Monte Carlo uncertainty studies: many closed-loop runs with randomly perturbed plant
//! parameters and gains, serial or (with the `parallel` feature) on all cores via rayon.
//!
//! Every run `i` draws its parameters from its own ChaCha8 stream (`seed`, stream `i`),
//! so a study is reproducible and the serial and parallel drivers return identical
//! results in the same order, whatever the thread count.
//!
//! ```
//! use flexarm::montecarlo::MonteCarlo;
//! let study = MonteCarlo::fig5_bench(20, 7);
//! let summary = study.run_serial()?;
//! assert_eq!(summary.outcomes().len(), 20);
//! assert_eq!(summary.failures(), 0);
//! # Ok::<(), flexarm::Error>(())
//! ```

use nalgebra::Vector2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::control::PdFeedforward;
use crate::error::{Error, IntegrationError, Result, require_positive};
use crate::integrate::{ExplicitRk, Exponential, Integrator, Stats, Tolerance};
use crate::model::{Arm, Segment, SegmentParams, SineViscous};
use crate::paper::{Fig5Bench, PAPER_K1, PAPER_K2};
use crate::sim::ClosedLoop;

/// A Monte Carlo study around a nominal closed loop: `N` segments of the nominal plant,
/// PD with linear feedforward (gains `k1`, `k2`, one target per segment), the plant's
/// nonlinear term a [`SineViscous`], from rest over `[0, t_end]`, adaptive Dormand–Prince.
///
/// In run `i` every plant parameter of every segment (`I_p`, `b`, `c`, `EI`, `l`) and both
/// gains are multiplied by independent factors uniform in `[1 − spread, 1 + spread]`. The
/// feedforward `τ_d` is designed on the *nominal* arm, as a real controller would be, so a
/// perturbed plant settles with a small residual offset: the study measures it.
#[derive(Debug, Clone, PartialEq)]
pub struct MonteCarlo {
    nominal: SegmentParams,
    target: Vec<Vector2<f64>>,
    k1: f64,
    k2: f64,
    h: SineViscous,
    spread: f64,
    runs: usize,
    seed: u64,
    tolerance: Tolerance,
    t_end: f64,
    method: StudyMethod,
}

/// The integrator every run of a study uses, at the study's tolerances.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum StudyMethod {
    /// Adaptive Dormand–Prince 5(4) ([`ExplicitRk::dopri5`]).
    #[default]
    Dopri5,
    /// The adaptive exponential method ([`Exponential`]), which treats the loop's linear
    /// part exactly.
    Exponential,
}

/// The perturbed parameters of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct Draw {
    /// Parameters of each segment, base first.
    pub segments: Vec<SegmentParams>,
    /// The proportional gain `k1`.
    pub k1: f64,
    /// The derivative gain `k2`.
    pub k2: f64,
}

/// The result of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOutcome {
    /// Index of the run (its random stream).
    pub index: usize,
    /// `κ_i(t_end)` of each segment (the state reached, if the run failed).
    pub final_kappa: Vec<Vector2<f64>>,
    /// `‖κ(t_end) − κ_d‖` over the whole arm (Euclidean norm of the stacked vector).
    pub final_error: f64,
    /// The integrator's work counters.
    pub stats: Stats,
    /// Why the run stopped early, if it did.
    pub failure: Option<IntegrationError>,
}

/// All outcomes of a study, in run order.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    outcomes: Vec<RunOutcome>,
}

impl Summary {
    /// Every run's outcome, in run order.
    pub fn outcomes(&self) -> &[RunOutcome] {
        &self.outcomes
    }

    /// Number of runs that stopped early.
    pub fn failures(&self) -> usize {
        self.outcomes.iter().filter(|o| o.failure.is_some()).count()
    }

    /// Largest final error over the runs that completed (`0` if none did).
    pub fn max_final_error(&self) -> f64 {
        self.completed().map(|o| o.final_error).fold(0.0, f64::max)
    }

    /// Mean final error over the runs that completed (`NaN` if none did).
    pub fn mean_final_error(&self) -> f64 {
        let (sum, count) = self.completed().fold((0.0, 0usize), |(s, c), o| (s + o.final_error, c + 1));
        sum / count as f64
    }

    /// The work counters summed over all runs.
    pub fn total_stats(&self) -> Stats {
        let mut total = Stats::default();
        for o in &self.outcomes {
            total += o.stats;
        }
        total
    }

    fn completed(&self) -> impl Iterator<Item = &RunOutcome> {
        self.outcomes.iter().filter(|o| o.failure.is_none())
    }
}

impl MonteCarlo {
    /// The benchmark study of the `montecarlo` criterion group: `runs` perturbations
    /// (±20 %) of [`Fig5Bench`] with two segments, integrated at [`Fig5Bench::tolerance`].
    pub fn fig5_bench(runs: usize, seed: u64) -> Self {
        MonteCarlo {
            nominal: SegmentParams::default(),
            target: Fig5Bench::target(2),
            k1: PAPER_K1,
            k2: PAPER_K2,
            h: Fig5Bench::h(),
            spread: 0.2,
            runs,
            seed,
            tolerance: Fig5Bench::tolerance(),
            t_end: Fig5Bench::T_END,
            method: StudyMethod::Dopri5,
        }
    }

    /// A study around `nominal` segments, one per entry of `target`, with gains `k1`, `k2`
    /// and plant nonlinearity `h`; other settings as in [`MonteCarlo::fig5_bench`].
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for invalid nominal parameters, negative or non-finite
    /// gains or a non-finite target; [`Error::NoSegments`] for an empty target.
    pub fn new(
        nominal: SegmentParams,
        target: &[Vector2<f64>],
        k1: f64,
        k2: f64,
        h: SineViscous,
        runs: usize,
        seed: u64,
    ) -> Result<Self> {
        let arm = Arm::uniform(target.len(), Segment::new(nominal)?)?;
        // Validates gains and target.
        PdFeedforward::linear(&arm, k1, k2, target)?;
        Ok(MonteCarlo { nominal, target: target.to_vec(), k1, k2, h, ..Self::fig5_bench(runs, seed) })
    }

    /// The relative spread of every factor, in `[0, 1)`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] outside `[0, 1)` (a factor must stay positive).
    pub fn with_spread(mut self, spread: f64) -> Result<Self> {
        if !(0.0..1.0).contains(&spread) {
            return Err(Error::invalid("spread", spread, "must be in [0, 1)"));
        }
        self.spread = spread;
        Ok(self)
    }

    /// The integrator tolerances.
    pub fn with_tolerance(mut self, tolerance: Tolerance) -> Self {
        self.tolerance = tolerance;
        self
    }

    /// The integrator of every run.
    pub fn with_method(mut self, method: StudyMethod) -> Self {
        self.method = method;
        self
    }

    /// The end time of every run.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `t_end` is finite and > 0.
    pub fn with_t_end(mut self, t_end: f64) -> Result<Self> {
        self.t_end = require_positive("t_end", t_end)?;
        Ok(self)
    }

    /// Number of runs.
    pub fn runs(&self) -> usize {
        self.runs
    }

    /// The parameters of run `i`, from random stream `i` of the study's seed.
    pub fn draw(&self, i: usize) -> Draw {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(i as u64);
        let s = self.spread;
        let mut factor = || if s == 0.0 { 1.0 } else { 1.0 + rng.random_range(-s..=s) };
        let p = self.nominal;
        let segments = (0..self.target.len())
            .map(|_| SegmentParams {
                inertia_density: p.inertia_density * factor(),
                damping: p.damping * factor(),
                elastic: p.elastic * factor(),
                stiffness: p.stiffness * factor(),
                length: p.length * factor(),
            })
            .collect();
        Draw { segments, k1: self.k1 * factor(), k2: self.k2 * factor() }
    }

    /// Run `i` alone.
    ///
    /// # Errors
    /// Only for inputs that cannot occur in a validated study (kept typed rather than
    /// panicking); an integration failure is reported in [`RunOutcome::failure`].
    pub fn run_one(&self, i: usize) -> Result<RunOutcome> {
        let draw = self.draw(i);
        let segments = draw.segments.iter().map(|&p| Segment::new(p)).collect::<Result<Vec<_>>>()?;
        let plant = Arm::new(segments)?;
        let nominal = Arm::uniform(self.target.len(), Segment::new(self.nominal)?)?;
        let controller = PdFeedforward::linear(&nominal, draw.k1, draw.k2, &self.target)?;
        let mut sys = ClosedLoop::new(&plant, &self.h, &controller)?;
        let (rtol, atol) = (self.tolerance.rtol(), self.tolerance.atol());
        match self.method {
            StudyMethod::Dopri5 => Ok(self.finish(i, ExplicitRk::dopri5(rtol, atol)?, &mut sys, &plant)),
            StudyMethod::Exponential => Ok(self.finish(i, Exponential::new(rtol, atol)?, &mut sys, &plant)),
        }
    }

    /// Runs `integrator` on `sys` from rest to the end time: the outcome of run `i`.
    fn finish(&self, i: usize, mut integrator: impl Integrator, sys: &mut ClosedLoop<'_>, plant: &Arm) -> RunOutcome {
        let mut failure = integrator.init(&mut *sys, 0.0, &vec![0.0; plant.state_dim()]).err();
        while failure.is_none() && integrator.t() < self.t_end {
            failure = integrator.step(&mut *sys, self.t_end).err();
        }
        let y = integrator.y();
        let n = self.target.len();
        let mut final_kappa = Vec::with_capacity(n);
        let mut err2 = 0.0;
        for (i, goal) in self.target.iter().enumerate() {
            let k =
                Vector2::new(y.get(2 * i).copied().unwrap_or(f64::NAN), y.get(2 * i + 1).copied().unwrap_or(f64::NAN));
            err2 += (k - goal).norm_squared();
            final_kappa.push(k);
        }
        RunOutcome { index: i, final_kappa, final_error: err2.sqrt(), stats: integrator.stats(), failure }
    }

    /// Every run, one after the other on the calling thread.
    ///
    /// # Errors
    /// As [`MonteCarlo::run_one`].
    pub fn run_serial(&self) -> Result<Summary> {
        let outcomes = (0..self.runs).map(|i| self.run_one(i)).collect::<Result<Vec<_>>>()?;
        Ok(Summary { outcomes })
    }

    /// Every run, spread over rayon's global thread pool (feature `parallel`). The result
    /// equals [`MonteCarlo::run_serial`]'s exactly.
    ///
    /// # Errors
    /// As [`MonteCarlo::run_one`].
    #[cfg(feature = "parallel")]
    pub fn run_parallel(&self) -> Result<Summary> {
        use rayon::prelude::*;
        let outcomes = (0..self.runs).into_par_iter().map(|i| self.run_one(i)).collect::<Result<Vec<_>>>()?;
        Ok(Summary { outcomes })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_reproducible_and_within_the_spread() {
        let study = MonteCarlo::fig5_bench(10, 42);
        assert_eq!(study.draw(3), study.draw(3));
        assert_ne!(study.draw(3), study.draw(4));
        for i in 0..10 {
            let d = study.draw(i);
            for p in &d.segments {
                let q = SegmentParams::default();
                for (v, n) in [
                    (p.inertia_density, q.inertia_density),
                    (p.damping, q.damping),
                    (p.elastic, q.elastic),
                    (p.stiffness, q.stiffness),
                    (p.length, q.length),
                ] {
                    assert!((v / n - 1.0).abs() <= 0.2 + 1e-12);
                }
            }
            assert!((d.k1 / 20.0 - 1.0).abs() <= 0.2 + 1e-12);
            assert!((d.k2 / 8.0 - 1.0).abs() <= 0.2 + 1e-12);
        }
    }

    #[test]
    fn zero_spread_reproduces_fig5_bench_reference() {
        let study = MonteCarlo::fig5_bench(1, 0).with_spread(0.0).unwrap();
        let out = study.run_one(0).unwrap();
        assert!(out.failure.is_none());
        // The fig5-bench reference final κ of segment 1 (theory §7.4), reached to 1e-6 at rtol 1e-6.
        assert!((out.final_kappa[0] - Vector2::new(-0.208397863149, -0.121555060172)).norm() < 1e-6);
    }

    #[cfg(feature = "parallel")]
    #[test]
    fn parallel_equals_serial() {
        let study = MonteCarlo::fig5_bench(16, 1);
        assert_eq!(study.run_serial().unwrap(), study.run_parallel().unwrap());
    }
}
