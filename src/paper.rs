//! The paper's scenarios as constructors (Section V, Figs. 5–6; Section VI, Figs. 8–9;
//! [theory §7](crate::theory#7-scenarios)), and the step-response summary the examples print.
//!
//! Each [`PaperScenario`] bundles the arm, the per-segment targets `κ_d`, the PD gains
//! `k1`, `k2` (eq. 15), the initial state and the time span, so the examples, the tests and
//! any front end run exactly the same set-up.
//!
//! The paper prints two values of `κ_qd` for Figs. 5–6: `−π/24` in the text and `−π/64` in
//! the captions. Both are kept ([`KappaQ`]); the text's is the default.

use nalgebra::Vector2;
use std::f64::consts::PI;

use crate::control::{Pd, PdFeedforward};
use crate::error::{Error, Result, require_positive};
use crate::integrate::{ExplicitRk, Tolerance};
use crate::model::{Arm, ArmState, NoH, Segment, SegmentParams, SineViscous};
use crate::sim::{ClosedLoop, Simulation};
use crate::trajectory::Trajectory;

/// Which printed value of the azimuth-curvature target `κ_qd` to use in Figs. 5–6.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum KappaQ {
    /// `κ_qd = −π/24`, printed in the text of Section V (the default).
    #[default]
    Text,
    /// `κ_qd = −π/64`, printed in the captions of Figs. 5 and 6.
    Caption,
}

impl KappaQ {
    /// The target value in 1/m.
    pub fn value(self) -> f64 {
        match self {
            KappaQ::Text => -PI / 24.0,
            KappaQ::Caption => -PI / 64.0,
        }
    }

    /// `"text"` or `"caption"`.
    pub fn label(self) -> &'static str {
        match self {
            KappaQ::Text => "text",
            KappaQ::Caption => "caption",
        }
    }
}

/// The bending-curvature target of Figs. 5–6, `|κ_θd| = π/14` 1/m.
pub const FIG56_KAPPA_THETA: f64 = PI / 14.0;
/// The proportional gain of Section V, `k1 = 20` (eq. 15).
pub const PAPER_K1: f64 = 20.0;
/// The derivative gain of Section V, `k2 = 8` (eq. 15).
pub const PAPER_K2: f64 = 8.0;
/// The platform target of Section VI for segment 3: `κ_3θ = −1.2`, `κ_3q = 1.8` 1/m.
pub const PLATFORM_TARGET: Vector2<f64> = Vector2::new(-1.2, 1.8);

/// One of the paper's runs: arm, targets, gains, initial state and time span.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperScenario {
    name: String,
    arm: Arm,
    target: Vec<Vector2<f64>>,
    k1: f64,
    k2: f64,
    initial: ArmState,
    t_end: f64,
}

impl PaperScenario {
    /// A custom scenario from `t = 0` to `t_end`.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when `target` or `initial` do not fit `arm`;
    /// [`Error::InvalidParameter`] for a negative or non-finite gain, a non-finite target,
    /// or `t_end` not finite and > 0.
    pub fn new(
        name: impl Into<String>,
        arm: Arm,
        target: Vec<Vector2<f64>>,
        gains: (f64, f64),
        initial: ArmState,
        t_end: f64,
    ) -> Result<Self> {
        // Pd::new validates the gains and the target entries.
        Pd::new(gains.0, gains.1, &target)?;
        if target.len() != arm.n_segments() {
            return Err(Error::DimensionMismatch {
                field: "target".into(),
                expected: arm.n_segments(),
                found: target.len(),
            });
        }
        if initial.n_segments() != arm.n_segments() {
            return Err(Error::DimensionMismatch {
                field: "initial".into(),
                expected: arm.state_dim(),
                found: initial.as_slice().len(),
            });
        }
        require_positive("t_end", t_end)?;
        Ok(PaperScenario { name: name.into(), arm, target, k1: gains.0, k2: gains.1, initial, t_end })
    }

    /// Fig. 5: two default segments, both driven to `(−π/14, κ_qd)` with `k1 = 20`,
    /// `k2 = 8`, from the vertical arm at rest, over 10 s. "Both segments bend with the
    /// same curvature."
    ///
    /// # Errors
    /// None in practice (the set-up is valid); the signature matches the other constructors.
    pub fn fig5(kappa_q: KappaQ) -> Result<Self> {
        let target = vec![Vector2::new(-FIG56_KAPPA_THETA, kappa_q.value()); 2];
        PaperScenario::new(
            format!("fig5-{}", kappa_q.label()),
            Arm::paper(2)?,
            target,
            (PAPER_K1, PAPER_K2),
            ArmState::at_rest(2),
            10.0,
        )
    }

    /// Fig. 6: as Fig. 5 but segment 2 bends the other way, `κ_2θd = +π/14`.
    ///
    /// # Errors
    /// None in practice.
    pub fn fig6(kappa_q: KappaQ) -> Result<Self> {
        let q = kappa_q.value();
        let target = vec![Vector2::new(-FIG56_KAPPA_THETA, q), Vector2::new(FIG56_KAPPA_THETA, q)];
        PaperScenario::new(
            format!("fig6-{}", kappa_q.label()),
            Arm::paper(2)?,
            target,
            (PAPER_K1, PAPER_K2),
            ArmState::at_rest(2),
            10.0,
        )
    }

    /// Figs. 8–9 (Section VI): a three-segment arm with the platform's backbone `EI = 2`,
    /// `c = k_el = 0.8` (other parameters the crate defaults), segment 3 driven to
    /// [`PLATFORM_TARGET`] from the vertical while segments 1–2 are held straight, with
    /// the gains of Section V, over 4 s.
    ///
    /// # Errors
    /// None in practice.
    pub fn platform() -> Result<Self> {
        let segment = Segment::new(SegmentParams { stiffness: 2.0, elastic: 0.8, ..SegmentParams::default() })?;
        let target = vec![Vector2::zeros(), Vector2::zeros(), PLATFORM_TARGET];
        PaperScenario::new(
            "platform",
            Arm::uniform(3, segment)?,
            target,
            (PAPER_K1, PAPER_K2),
            ArmState::at_rest(3),
            4.0,
        )
    }

    /// A short name (`fig5-text`, `fig6-caption`, `platform`, …), used for output folders.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The arm.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// The targets `κ_d`, one per segment.
    pub fn target(&self) -> &[Vector2<f64>] {
        &self.target
    }

    /// The gains `(k1, k2)` of eq. (15).
    pub fn gains(&self) -> (f64, f64) {
        (self.k1, self.k2)
    }

    /// The initial state.
    pub fn initial(&self) -> &ArmState {
        &self.initial
    }

    /// End of the time span (starts at 0).
    pub fn t_end(&self) -> f64 {
        self.t_end
    }

    /// PD with the feedforward of eq. (11) for `h = 0`: the law the proof of Theorem 1 is
    /// about, which reaches `κ_d` exactly on the linear plant.
    ///
    /// # Errors
    /// As [`PdFeedforward::linear`].
    pub fn controller(&self) -> Result<PdFeedforward> {
        PdFeedforward::linear(&self.arm, self.k1, self.k2, &self.target)
    }

    /// The literal PD law of eq. (15), which settles off target.
    ///
    /// # Errors
    /// As [`Pd::new`].
    pub fn literal_controller(&self) -> Result<Pd> {
        Pd::new(self.k1, self.k2, &self.target)
    }

    /// Runs the ideal continuous closed loop (PD with feedforward, `h = 0`, Dormand–Prince
    /// at [`Tolerance::DEFAULT`]), sampled every `output_interval` seconds.
    ///
    /// # Errors
    /// As [`Simulation::run`] and [`Run::completed`](crate::Run::completed).
    pub fn simulate(&self, output_interval: f64) -> Result<Trajectory> {
        let mut law = self.controller()?;
        Simulation::new(&self.arm, &NoH, &mut law)
            .integrator(ExplicitRk::default())
            .time_span(0.0, self.t_end)
            .output_interval(output_interval)
            .initial_state(self.initial.clone())
            .run()?
            .completed()
    }
}

/// "fig5-bench" ([theory §7.4](crate::theory#74-the-benchmark-problem)), the crate's
/// reference problem for integrators and studies: `N` default segments
/// ([theory §1](crate::theory#1-plant)), every one driven to
/// `κ_d = (−π/14, −π/24)` by PD with the linear feedforward of eq. (11) (`k1 = 20`,
/// `k2 = 8`, eq. 15), under the nonlinear `h = SineViscous(−0.3, −0.1)`, from the vertical
/// arm at rest over `t ∈ [0, 10]` s. Fig. 5's set-up with an h-term, so that the loop is
/// not linear.
///
/// With two segments its final `κ_1` is [`Fig5Bench::REFERENCE_FINAL_KAPPA`].
#[derive(Debug, Clone, PartialEq)]
pub struct Fig5Bench {
    arm: Arm,
    target: Vec<Vector2<f64>>,
    controller: PdFeedforward,
    h: SineViscous,
}

impl Fig5Bench {
    /// End of the time span, 10 s (the run starts at 0).
    pub const T_END: f64 = 10.0;
    /// The h-term's amplitude `a` (`h = a·sin(lκ) + μκ̇`).
    pub const H_AMPLITUDE: f64 = -0.3;
    /// The h-term's viscous coefficient `μ`.
    pub const H_VISCOSITY: f64 = -0.1;
    /// `κ_1(10 s)` of the two-segment problem, `(κ_θ1, κ_q1)` in 1/m: the loop's rest point
    /// (the root of the static balance), which the run has reached to double precision by
    /// `t = 10` s.
    pub const REFERENCE_FINAL_KAPPA: [f64; 2] = [-0.208397863149, -0.121555060172];

    /// The problem with `n_segments` identical segments.
    ///
    /// # Errors
    /// [`Error::NoSegments`] when `n_segments = 0`.
    pub fn new(n_segments: usize) -> Result<Self> {
        let arm = Arm::paper(n_segments)?;
        let target = Self::target(n_segments);
        let controller = PdFeedforward::linear(&arm, PAPER_K1, PAPER_K2, &target)?;
        Ok(Fig5Bench { arm, target, controller, h: Self::h() })
    }

    /// The targets, `(−π/14, −π/24)` for each of `n_segments` segments.
    pub fn target(n_segments: usize) -> Vec<Vector2<f64>> {
        vec![Vector2::new(-FIG56_KAPPA_THETA, KappaQ::Text.value()); n_segments]
    }

    /// The h-term `SineViscous(−0.3, −0.1)`.
    pub fn h() -> SineViscous {
        // Finite constants: valid by construction.
        SineViscous::new(Self::H_AMPLITUDE, Self::H_VISCOSITY).expect("finite constants")
    }

    /// The tolerances the benchmarks and studies run at, `rtol = 1e-6`, `atol = 1e-9`.
    pub fn tolerance() -> Tolerance {
        Tolerance::new(1e-6, 1e-9).expect("positive tolerances")
    }

    /// The arm.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// The targets `κ_d`, one per segment.
    pub fn targets(&self) -> &[Vector2<f64>] {
        &self.target
    }

    /// The control law, PD with linear feedforward.
    pub fn controller(&self) -> &PdFeedforward {
        &self.controller
    }

    /// The h-term.
    pub fn h_model(&self) -> &SineViscous {
        &self.h
    }

    /// The closed loop as an ODE, for driving an integrator directly.
    pub fn closed_loop(&self) -> ClosedLoop<'_> {
        // The controller and h were built for this arm.
        ClosedLoop::new(&self.arm, &self.h, &self.controller).expect("dimensions fit by construction")
    }

    /// The initial state: the vertical arm at rest.
    pub fn initial(&self) -> ArmState {
        ArmState::at_rest(self.arm.n_segments())
    }
}

/// Step-response figures of one curvature component.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMetrics {
    /// The target value.
    pub target: f64,
    /// The first sample.
    pub initial: f64,
    /// The last sample.
    pub final_value: f64,
    /// Half-width of the settling band (2% of the reference step).
    pub band: f64,
    /// First time after which every sample stays within `band` of the target; `None` if
    /// the last sample is outside it.
    pub settling_time: Option<f64>,
    /// Largest excursion beyond the target in the direction of travel, as a fraction of
    /// the reference step (for a component whose target equals its start: the largest
    /// `|x − target|` over the reference step). Never negative.
    pub overshoot: f64,
    /// `|final − target|`.
    pub final_error: f64,
}

impl StepMetrics {
    /// Metrics of samples `values` at `times` towards `target`, with the 2% band and the
    /// overshoot taken relative to `reference` (the size of the step; pass the largest step
    /// of the scenario for a component that does not move).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when the slices differ in length or are empty;
    /// [`Error::InvalidParameter`] unless `reference` is finite and > 0.
    pub fn new(times: &[f64], values: &[f64], target: f64, reference: f64) -> Result<Self> {
        if times.len() != values.len() || times.is_empty() {
            return Err(Error::DimensionMismatch {
                field: "values".into(),
                expected: times.len().max(1),
                found: values.len(),
            });
        }
        require_positive("reference", reference)?;
        let mut tracker = StepTracker::new(target, values[0], reference, times[0]);
        for (&t, &x) in times.iter().zip(values).skip(1) {
            tracker.push(t, x);
        }
        Ok(tracker.metrics())
    }

    /// Metrics of every component of every segment of `trajectory` towards `target`
    /// (`[κ_θ, κ_q]` per segment). The reference step of a component is its own step, or
    /// the largest step of the run for a component that does not move.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when `target` does not fit the trajectory or it is
    /// empty.
    pub fn of_trajectory(trajectory: &Trajectory, target: &[Vector2<f64>]) -> Result<Vec<[StepMetrics; 2]>> {
        let n = trajectory.n_segments();
        if target.len() != n {
            return Err(Error::DimensionMismatch { field: "target".into(), expected: n, found: target.len() });
        }
        if trajectory.is_empty() {
            return Err(Error::DimensionMismatch { field: "trajectory".into(), expected: 1, found: 0 });
        }
        let times = trajectory.times();
        let mut response = StepResponse::new(target, times[0], &trajectory.state(0)[..2 * n])?;
        for (k, &t) in times.iter().enumerate().skip(1) {
            response.push(t, &trajectory.state(k)[..2 * n]);
        }
        Ok(response.metrics())
    }
}

/// `b` if it exceeds `a`, else `a`: the value of `a.max(b)` for an `a` that is not NaN (a
/// NaN `b` leaves `a`), as one compare-and-select where `f64::max` also tests `a` for NaN.
/// The running maxima of the step-response figures start at +0 and are replaced only by a
/// larger value, so they never hold a NaN or −0. On a tie of zeros (`+0` against `−0`),
/// where `f64::max` may return either, this keeps `a`.
#[inline(always)]
pub(crate) fn larger(a: f64, b: f64) -> f64 {
    if b > a { b } else { a }
}

/// The largest of `start` and every `|v|` of `values` (NaNs skipped): the fold
/// `values.iter().map(|v| v.abs()).fold(start, larger)`, for a `start` that is a number
/// and not −0, four values side by side under the widest instruction set the CPU has (a
/// Monte Carlo row folds a step's torques at once). The result is the maximum of a set of
/// numbers none of which is −0 or NaN, whatever order it is taken in, so the lanes give
/// the bits of the sequential fold.
pub(crate) fn largest_abs(start: f64, values: &[f64]) -> f64 {
    pulp::Arch::new().dispatch(LargestAbs { start, values })
}

/// The arguments of [`largest_abs`].
struct LargestAbs<'a> {
    start: f64,
    values: &'a [f64],
}

impl pulp::WithSimd for LargestAbs<'_> {
    type Output = f64;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) -> f64 {
        const WIDTH: usize = 4;
        let LargestAbs { start, values } = self;
        let mut lanes = [start; WIDTH];
        let mut chunks = values.chunks_exact(WIDTH);
        for c in &mut chunks {
            for (lane, v) in lanes.iter_mut().zip(c) {
                *lane = larger(*lane, v.abs());
            }
        }
        let tail = chunks.remainder().iter().map(|v| v.abs()).fold(start, larger);
        lanes.into_iter().fold(tail, larger)
    }
}

/// [`StepMetrics`] of one component, built sample by sample in time order (the one
/// definition of the figures: [`StepMetrics::new`] and the streaming [`StepResponse`]
/// both fold their samples through it; [`PushRows`] does the same operations four
/// components at a time, its branches written as selects, and a test holds the two to
/// the same bits).
#[derive(Debug, Clone, Copy)]
struct StepTracker {
    target: f64,
    initial: f64,
    reference: f64,
    band: f64,
    /// `sign(target − initial)`, or 0 for a component that does not move.
    direction: f64,
    /// The largest excursion beyond the target so far (before dividing by `reference`).
    excursion: f64,
    last: f64,
    /// The time of the first sample after the latest one outside the band; `None` while
    /// the latest sample is outside it.
    inside_since: Option<f64>,
}

impl StepTracker {
    /// A tracker whose first sample is `x0` at `t0`.
    fn new(target: f64, x0: f64, reference: f64, t0: f64) -> Self {
        let direction = if target != x0 { (target - x0).signum() } else { 0.0 };
        let mut tracker = StepTracker {
            target,
            initial: x0,
            reference,
            band: 0.02 * reference,
            direction,
            excursion: 0.0,
            last: x0,
            inside_since: None,
        };
        tracker.push(t0, x0);
        tracker
    }

    fn push(&mut self, t: f64, x: f64) {
        let beyond = if self.direction != 0.0 { (x - self.target) * self.direction } else { (x - self.target).abs() };
        self.excursion = larger(self.excursion, beyond);
        if (x - self.target).abs() > self.band {
            self.inside_since = None;
        } else if self.inside_since.is_none() {
            self.inside_since = Some(t);
        }
        self.last = x;
    }

    fn metrics(&self) -> StepMetrics {
        StepMetrics {
            target: self.target,
            initial: self.initial,
            final_value: self.last,
            band: self.band,
            settling_time: self.inside_since,
            overshoot: self.excursion / self.reference,
            final_error: (self.last - self.target).abs(),
        }
    }
}

/// The [`StepMetrics`] of every component of a run, folded in as its samples stream by,
/// so a caller that needs only the figures (a Monte Carlo row) need not record the run.
/// Equal, bit for bit, to [`StepMetrics::of_trajectory`] of the recorded samples.
#[derive(Debug, Clone)]
pub(crate) struct StepResponse {
    components: Vec<StepTracker>,
}

impl StepResponse {
    /// The response towards `target` (per segment) whose first sample is `kappa0` (flat
    /// layout `[κ_θ1, κ_q1, …]`) at `t0`. A component's reference step is its own step, or
    /// the largest step of the run for one that does not move (1 if none moves).
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when `kappa0` does not have two entries per target;
    /// [`Error::InvalidParameter`] for a reference step that is not finite.
    pub(crate) fn new(target: &[Vector2<f64>], t0: f64, kappa0: &[f64]) -> Result<Self> {
        if kappa0.len() != 2 * target.len() {
            return Err(Error::DimensionMismatch {
                field: "kappa".into(),
                expected: 2 * target.len(),
                found: kappa0.len(),
            });
        }
        let goal = |k: usize| target[k / 2][k % 2];
        let step = |k: usize| (goal(k) - kappa0[k]).abs();
        let largest = (0..kappa0.len()).map(step).fold(0.0f64, f64::max);
        let components = (0..kappa0.len())
            .map(|k| {
                let reference = if step(k) > 0.0 {
                    step(k)
                } else if largest > 0.0 {
                    largest
                } else {
                    1.0
                };
                require_positive("reference", reference)?;
                Ok(StepTracker::new(goal(k), kappa0[k], reference, t0))
            })
            .collect::<Result<_>>()?;
        Ok(StepResponse { components })
    }

    /// The next sample, `kappa` at `t`.
    pub(crate) fn push(&mut self, t: f64, kappa: &[f64]) {
        for (c, &x) in self.components.iter_mut().zip(kappa) {
            c.push(t, x);
        }
    }

    /// The next samples: `κ` at `times[j]` is the first entries of row `j` of `states`
    /// (rows of `states.len() / times.len()` values). Each component takes its samples
    /// in time order, as from [`push`](StepResponse::push) one by one, so the same bits.
    pub(crate) fn push_rows(&mut self, times: &[f64], states: &[f64]) {
        let Some(dim) = states.len().checked_div(times.len()) else { return };
        let n = self.components.len().min(dim);
        pulp::Arch::new().dispatch(PushRows { components: &mut self.components[..n], times, states, dim });
    }

    /// `[κ_θ, κ_q]` metrics per segment, over the samples so far.
    pub(crate) fn metrics(&self) -> Vec<[StepMetrics; 2]> {
        self.components.chunks_exact(2).map(|c| [c[0].metrics(), c[1].metrics()]).collect()
    }
}

/// How many components [`PushRows`] folds side by side.
const GROUP: usize = 4;

/// The arguments of [`StepResponse::push_rows`], to run it under the widest instruction set
/// the CPU has: whole groups of [`GROUP`] components side by side (each lane the same
/// operations as [`StepTracker::push`] on its component, with its branches as selects:
/// the same bits), the rest one by one.
struct PushRows<'a> {
    components: &'a mut [StepTracker],
    times: &'a [f64],
    states: &'a [f64],
    dim: usize,
}

impl pulp::WithSimd for PushRows<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let PushRows { components, times, states, dim } = self;
        let rows = || times.iter().zip(states.chunks_exact(dim));
        let whole = components.len() / GROUP * GROUP;
        let (grouped, rest) = components.split_at_mut(whole);
        for (g, trackers) in grouped.chunks_exact_mut(GROUP).enumerate() {
            let c0 = g * GROUP;
            let field = |f: fn(&StepTracker) -> f64| -> [f64; GROUP] { std::array::from_fn(|i| f(&trackers[i])) };
            let (target, direction, band) = (field(|s| s.target), field(|s| s.direction), field(|s| s.band));
            let (mut excursion, mut last) = (field(|s| s.excursion), field(|s| s.last));
            // `None` as NaN (a sample time is finite).
            let mut inside = field(|s| s.inside_since.unwrap_or(f64::NAN));
            for (&t, y) in rows() {
                let x: &[f64; GROUP] = y[c0..c0 + GROUP].try_into().expect("a whole group");
                for i in 0..GROUP {
                    let deviation = x[i] - target[i];
                    let magnitude = deviation.abs();
                    let beyond = if direction[i] != 0.0 { deviation * direction[i] } else { magnitude };
                    excursion[i] = larger(excursion[i], beyond);
                    let entered = if inside[i].is_nan() { t } else { inside[i] };
                    inside[i] = if magnitude > band[i] { f64::NAN } else { entered };
                }
                last = *x;
            }
            for (i, s) in trackers.iter_mut().enumerate() {
                (s.excursion, s.last) = (excursion[i], last[i]);
                s.inside_since = (!inside[i].is_nan()).then_some(inside[i]);
            }
        }
        for (c, tracker) in rest.iter_mut().enumerate() {
            // The tracker stays in registers over the rows.
            let mut local = *tracker;
            for (&t, y) in rows() {
                local.push(t, y[whole + c]);
            }
            *tracker = local;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{larger, largest_abs};
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

    #[test]
    fn larger_equals_f64_max_whenever_the_first_operand_is_a_number() {
        // Every kind of b (numbers, both zeros, infinities, NaN) against numbers a, bit for
        // bit; on a tie of zeros, where f64::max may return either, larger must keep a.
        let special = prop_oneof![Just(0.0), Just(-0.0), Just(f64::INFINITY), Just(f64::NEG_INFINITY), Just(f64::NAN)];
        let b = prop_oneof![any::<f64>(), special.clone(), -10.0..10.0f64];
        let a = prop_oneof![-10.0..10.0f64, special.prop_filter("a number", |x: &f64| !x.is_nan())];
        let config = Config { cases: 2000, failure_persistence: None, ..Config::default() };
        let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[11; 32]));
        runner
            .run(&(a, b), |(a, b)| {
                let (ours, max) = (larger(a, b), a.max(b));
                if a == 0.0 && b == 0.0 {
                    prop_assert_eq!(ours.to_bits(), a.to_bits(), "a tie of zeros keeps a");
                } else {
                    prop_assert_eq!(ours.to_bits(), max.to_bits(), "a = {}, b = {}", a, b);
                }
                Ok(())
            })
            .unwrap();
        assert_eq!(larger(0.0, -0.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(larger(1.0, f64::NAN), 1.0);
    }

    #[test]
    fn largest_abs_in_lanes_gives_the_bits_of_the_sequential_fold() {
        // Lengths 0 to 13 (whole groups of four and every tail), values drawn from numbers,
        // both zeros, infinities and NaN, and a start of +0 or a number.
        let special = prop_oneof![Just(0.0), Just(-0.0), Just(f64::INFINITY), Just(f64::NEG_INFINITY), Just(f64::NAN)];
        let value = prop_oneof![any::<f64>(), special, -10.0..10.0f64];
        let start = prop_oneof![Just(0.0), 0.0..10.0f64, Just(f64::INFINITY)];
        let config = Config { cases: 2000, failure_persistence: None, ..Config::default() };
        let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[12; 32]));
        runner
            .run(&(start, prop::collection::vec(value, 0..14)), |(start, values)| {
                let sequential = values.iter().map(|v| v.abs()).fold(start, larger);
                prop_assert_eq!(largest_abs(start, &values).to_bits(), sequential.to_bits(), "{:?}", values);
                Ok(())
            })
            .unwrap();
    }

    #[test]
    fn rows_folded_in_lanes_give_the_bits_of_samples_pushed_one_by_one() {
        // `push_rows` (whole groups of four components as selects, the rest one by one)
        // against `push` sample by sample: 1 to 5 segments (2 to 10 components: whole groups
        // and a tail of two),
        // components that move and that do not, chunks of random length, and values that
        // exercise each branch: NaN, infinities, both zeros, the band's edge and one ulp
        // either side of it.
        use super::{StepMetrics, StepResponse};
        use nalgebra::Vector2;
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
        let bits = |m: &StepMetrics| {
            let f = [m.target, m.initial, m.final_value, m.band, m.overshoot, m.final_error];
            (f.map(f64::to_bits), m.settling_time.map(f64::to_bits))
        };
        for case in 0..400 {
            let segments = 1 + case % 5;
            let target: Vec<Vector2<f64>> =
                (0..segments).map(|_| Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))).collect();
            let goal = |c: usize| target[c / 2][c % 2];
            // About one component in three starts on its target (does not move).
            let first: Vec<f64> = (0..2 * segments)
                .map(|c| if rng.random_range(0..3) == 0 { goal(c) } else { rng.random_range(-1.0..1.0) })
                .collect();
            let mut one = StepResponse::new(&target, 0.0, &first).unwrap();
            let mut rows = one.clone();
            let band = |c: usize| one.components[c].band;
            let value = |rng: &mut rand_chacha::ChaCha8Rng, c: usize| match rng.random_range(0..8) {
                0 => [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.0, -0.0][rng.random_range(0..5)],
                1 => goal(c) + band(c),
                2 => f64::from_bits((goal(c) + band(c)).to_bits() + 1),
                3 => f64::from_bits((goal(c) - band(c)).to_bits() - 1),
                4 => goal(c),
                _ => goal(c) + rng.random_range(-3.0..3.0) * band(c),
            };
            let (count, dim) = (rng.random_range(1..40), 2 * segments + rng.random_range(0..3));
            let times: Vec<f64> = (1..=count).map(|j| 0.01 * j as f64).collect();
            let states: Vec<f64> = (0..count * dim).map(|i| value(&mut rng, (i % dim) % (2 * segments))).collect();
            for (&t, y) in times.iter().zip(states.chunks_exact(dim)) {
                one.push(t, &y[..2 * segments]);
            }
            let mut j = 0;
            while j < count {
                let m = rng.random_range(1..=count - j);
                rows.push_rows(&times[j..j + m], &states[j * dim..(j + m) * dim]);
                j += m;
            }
            for (a, b) in one.metrics().iter().flatten().zip(rows.metrics().iter().flatten()) {
                assert_eq!(bits(a), bits(b), "case {case}: {a:?} vs {b:?}");
            }
        }
    }
}
