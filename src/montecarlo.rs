//! Monte Carlo uncertainty studies: many closed-loop runs of one [`Scenario`] with randomly
//! perturbed plant parameters and gains, each summarised as one [`Row`] of step-response
//! figures, serial or (feature `parallel`) on all cores via rayon.
//!
//! Run `i` draws its parameters from a ChaCha8 stream seeded with
//! [`item_seed`]`(seed, i)`, so a run depends on the master seed and its own index only:
//! the serial, parallel and sharded drivers ([`crate::study`]) give the same rows, bit for
//! bit, whatever the thread or shard count.
//!
//! ```
//! use flexarm::montecarlo::{MonteCarlo, Summary};
//! let study = MonteCarlo::fig5_bench(20, 7);
//! let rows = study.run_serial()?;
//! assert_eq!(rows.len(), 20);
//! assert_eq!(Summary::of(&rows).failures(), 0);
//! # Ok::<(), flexarm::study::StudyError>(())
//! ```

use std::io::Write;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::control::Controller;
use crate::error::Error;
use crate::model::SegmentParams;
use crate::observe::{Observer, Sample, Samples};
use crate::paper::{Fig5Bench, StepResponse, largest_abs};
use crate::scenario::{Prepared, Scenario, ScenarioError};
use crate::sim::Simulation;
use crate::study::{self, Shard, StudyError, item_seed};

/// A Monte Carlo study around a nominal [`Scenario`].
///
/// In run `i` each plant parameter (`I_p`, `b`, `c`, `EI`, `l`) and both gains are
/// multiplied by independent factors uniform in `[1 − spread, 1 + spread]`, drawn in that
/// order. One factor per parameter scales it in every segment (the `[plant]` table and any
/// `[[segment]]` override alike), so the row's parameters are the perturbed `[plant]` table. The controller's
/// feedforward `τ_d` is designed on the *nominal* plant, as a real controller would be, so a
/// perturbed plant settles with a small residual offset: the study measures it.
///
/// The spread alone sets the draws. The scenario's `[uncertainty]` table (what its
/// certificates assume of the nominal plant, its parameter box included) does not enter a
/// run: a draw outside the box is run like any other.
#[derive(Debug, Clone, PartialEq)]
pub struct MonteCarlo {
    scenario: Scenario,
    spread: f64,
    runs: usize,
    seed: u64,
}

/// The perturbed parameters of one run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draw {
    /// The run's seed, [`item_seed`]`(master seed, index)`.
    pub seed: u64,
    /// The perturbed `[plant]` table.
    pub plant: SegmentParams,
    /// The proportional gain `k1` (eq. 15).
    pub k1: f64,
    /// The derivative gain `k2` (eq. 15).
    pub k2: f64,
}

impl Draw {
    /// Run `seed`'s draw as `perturbed` (its scenario) holds it.
    fn of(seed: u64, perturbed: &Scenario) -> Draw {
        let c = &perturbed.controller;
        // `MonteCarlo::new` admits only scalar gains.
        let (k1, k2) = (c.k1.uniform().unwrap_or(f64::NAN), c.k2.uniform().unwrap_or(f64::NAN));
        Draw { seed, plant: perturbed.plant, k1, k2 }
    }
}

/// One run's CSV row: its draw and its step-response figures ([`StepMetrics`](crate::paper::StepMetrics) of every
/// component of every segment, the worst one), over the scenario's output samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// The run's global index.
    pub index: usize,
    /// What was drawn.
    pub draw: Draw,
    /// `max_i,c |κ_ic − κ_d,ic|` at the last sample (`t_end` unless the run diverged).
    pub final_error: f64,
    /// The latest settling time (2 % band); `None` if some component never settles.
    pub settling_time: Option<f64>,
    /// The largest overshoot, as a fraction of the step.
    pub overshoot: f64,
    /// The largest `|τ|` over the samples and components, N·m.
    pub peak_torque: f64,
    /// Whether the integration failed part-way (the figures cover the samples up to then).
    pub diverged: bool,
    /// Accepted integrator steps.
    pub steps: u64,
}

impl Row {
    /// The CSV header, without the newline (a contract: tools read the columns by name).
    pub const CSV_HEADER: &'static str = "index,seed,inertia,damping,elastic,stiffness,length,k1,k2,final_error,\
                                          settling_time,overshoot,peak_torque,diverged,steps";

    /// The row as one CSV line with its newline. Numbers are in Rust's shortest round-trip
    /// form (read back, they give the same `f64` bits); an unsettled run has an empty
    /// `settling_time`.
    pub fn to_csv(&self) -> String {
        let (d, p) = (&self.draw, &self.draw.plant);
        let settling = self.settling_time.map_or(String::new(), |t| t.to_string());
        format!(
            "{},{},{},{},{},{},{},{},{},{},{settling},{},{},{},{}\n",
            self.index,
            d.seed,
            p.inertia_density,
            p.damping,
            p.elastic,
            p.stiffness,
            p.length,
            d.k1,
            d.k2,
            self.final_error,
            self.overshoot,
            self.peak_torque,
            self.diverged,
            self.steps
        )
    }

    /// Reads a line written by [`Row::to_csv`] (without its newline).
    ///
    /// # Errors
    /// A message naming the column for a wrong field count or an unreadable value.
    pub fn from_csv(line: &str) -> Result<Row, String> {
        let fields: Vec<&str> = line.split(',').collect();
        let names: Vec<&str> = Row::CSV_HEADER.split(',').collect();
        if fields.len() != names.len() {
            return Err(format!("expected {} fields, found {}", names.len(), fields.len()));
        }
        let bad = |c: usize| format!("column `{}`: cannot read `{}`", names[c], fields[c]);
        let real = |c: usize| fields[c].parse::<f64>().map_err(|_| bad(c));
        let whole = |c: usize| fields[c].parse::<u64>().map_err(|_| bad(c));
        Ok(Row {
            index: whole(0)? as usize,
            draw: Draw {
                seed: whole(1)?,
                plant: SegmentParams {
                    inertia_density: real(2)?,
                    damping: real(3)?,
                    elastic: real(4)?,
                    stiffness: real(5)?,
                    length: real(6)?,
                },
                k1: real(7)?,
                k2: real(8)?,
            },
            final_error: real(9)?,
            settling_time: if fields[10].is_empty() { None } else { Some(real(10)?) },
            overshoot: real(11)?,
            peak_torque: real(12)?,
            diverged: fields[13].parse::<bool>().map_err(|_| bad(13))?,
            steps: whole(14)?,
        })
    }

    /// The row of a (possibly partial) run from the figures its samples gave.
    fn measure(index: usize, draw: Draw, figures: &RowFigures<'_>, steps: u64, diverged: bool) -> Row {
        let mut row = Row {
            index,
            draw,
            final_error: f64::NAN,
            settling_time: None,
            overshoot: f64::NAN,
            peak_torque: f64::NAN,
            diverged,
            steps,
        };
        let Some(Ok(response)) = &figures.response else { return row };
        let metrics = response.metrics();
        let all = metrics.iter().flatten();
        row.final_error = all.clone().map(|m| m.final_error).fold(0.0, f64::max);
        row.overshoot = all.clone().map(|m| m.overshoot).fold(0.0, f64::max);
        row.settling_time = all.map(|m| m.settling_time).try_fold(0.0, |worst: f64, t| t.map(|t| worst.max(t)));
        row.peak_torque = figures.peak_torque;
        row
    }
}

/// What a [`Row`] needs of a run, folded in as its samples stream by (the run records
/// nothing): the step response of every component ([`StepMetrics`](crate::paper::StepMetrics), as
/// [`StepMetrics::of_trajectory`](crate::paper::StepMetrics::of_trajectory) gives it) and the largest `|τ|`.
struct RowFigures<'t> {
    target: &'t [nalgebra::Vector2<f64>],
    /// `None` before the first sample; an error if the first sample did not fit `target`.
    response: Option<Result<StepResponse, Error>>,
    /// The largest `|τ|` over the samples so far, sample by sample, component by component.
    peak_torque: f64,
}

impl Observer for RowFigures<'_> {
    fn on_sample(&mut self, s: &Sample<'_>) {
        match &mut self.response {
            None => self.response = Some(StepResponse::new(self.target, s.t, s.kappa)),
            Some(Ok(response)) => response.push(s.t, s.kappa),
            Some(Err(_)) => {}
        }
        self.peak_torque = largest_abs(self.peak_torque, s.torque);
    }

    /// The samples of a step together: the same figures as [`on_sample`](Observer::on_sample)
    /// on each in turn (each component's response takes its samples in time order; the
    /// largest `|τ|`, folded four values side by side by `largest_abs`, does not depend on
    /// the order).
    fn on_samples(&mut self, samples: &Samples<'_>) {
        let from = match self.response {
            None if !samples.is_empty() => {
                self.on_sample(&samples.get(0));
                1
            }
            _ => 0,
        };
        let times = &samples.times()[from..];
        if let Some(Ok(response)) = &mut self.response {
            response.push_rows(times, &samples.states()[from * samples.dim()..]);
        }
        let torques = &samples.torques()[from * samples.components()..];
        self.peak_torque = largest_abs(self.peak_torque, torques);
    }
}

impl MonteCarlo {
    /// The benchmark study of the `montecarlo` criterion group: `runs` perturbations
    /// (±20 %) of the built-in `fig5-bench` ([`Fig5Bench`] with two segments) at
    /// [`Fig5Bench::tolerance`].
    pub fn fig5_bench(runs: usize, seed: u64) -> Self {
        // The built-in exists and is valid (tests/it/scenario.rs runs every built-in).
        let mut scenario = Scenario::built_in("fig5-bench").expect("fig5-bench is built in");
        let tolerance = Fig5Bench::tolerance();
        scenario.integrator.rtol = tolerance.rtol();
        scenario.integrator.atol = tolerance.atol();
        MonteCarlo { scenario, spread: 0.2, runs, seed }
    }

    /// A study of `runs` perturbations of `scenario` (±20 % by default, see
    /// [`MonteCarlo::with_spread`]) with master seed `seed`.
    ///
    /// # Errors
    /// [`ScenarioError`] for a scenario that does not validate.
    pub fn new(scenario: Scenario, runs: usize, seed: u64) -> Result<Self, ScenarioError> {
        scenario.prepare()?;
        scenario.scalar_gains("montecarlo perturbs one scalar gain; write it as a number, not rows")?;
        Ok(MonteCarlo { scenario, spread: 0.2, runs, seed })
    }

    /// The relative spread of every factor, in `[0, 1)`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] outside `[0, 1)` (a factor must stay positive).
    pub fn with_spread(mut self, spread: f64) -> Result<Self, Error> {
        if !(0.0..1.0).contains(&spread) {
            return Err(Error::invalid("spread", spread, "must be in [0, 1)"));
        }
        self.spread = spread;
        Ok(self)
    }

    /// The nominal scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Number of runs.
    pub fn runs(&self) -> usize {
        self.runs
    }

    /// The master seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The relative spread.
    pub fn spread(&self) -> f64 {
        self.spread
    }

    /// The parameters of run `i`, from the ChaCha8 stream seeded with
    /// [`item_seed`]`(seed, i)`.
    pub fn draw(&self, i: usize) -> Draw {
        let (seed, factors) = self.factors(i);
        Draw::of(seed, &self.perturbed(&factors))
    }

    /// Run `i`'s seed and its factors for `I_p`, `b`, `c`, `EI`, `l`, `k1`, `k2`.
    fn factors(&self, i: usize) -> (u64, [f64; 7]) {
        let seed = item_seed(self.seed, i as u64);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let s = self.spread;
        (seed, std::array::from_fn(|_| if s == 0.0 { 1.0 } else { 1.0 + rng.random_range(-s..=s) }))
    }

    /// Run `i` alone. A run whose integration fails part-way is a row with
    /// `diverged = true`, not an error.
    ///
    /// # Errors
    /// [`StudyError::Item`] if the drawn plant or gains do not validate (a factor in
    /// `[1 − spread, 1 + spread]` keeps every valid parameter valid, so only in a study
    /// whose scenario sits on a validation edge).
    pub fn run_one(&self, i: usize) -> Result<Row, StudyError> {
        let item = |message: String| StudyError::Item { index: i, message };
        let (draw, plant, mut controller) = self.set_up(i)?;
        let mut figures = RowFigures { target: &plant.target, response: None, peak_torque: 0.0 };
        let result = Simulation::new(&plant.arm, &*plant.h, &mut *controller)
            .boxed_integrator(plant.integrator)
            .time_span(0.0, plant.t_end)
            .output_interval(plant.output_dt)
            .initial_state(plant.initial)
            .observe(&mut figures)
            .without_recording()
            .run();
        let run = result.map_err(|e| item(e.to_string()))?;
        // No observer can interrupt this run: anything but completion is a divergence.
        let (steps, diverged) = (run.trajectory.stats().accepted_steps, !run.outcome.is_completed());
        Ok(Row::measure(i, draw, &figures, steps, diverged))
    }

    /// Run `i`'s draw, its perturbed plant and its controller (designed on the nominal
    /// plant with the drawn gains).
    fn set_up(&self, i: usize) -> Result<(Draw, Prepared, Box<dyn Controller>), StudyError> {
        let item = |message: String| StudyError::Item { index: i, message };
        let (seed, factors) = self.factors(i);
        let perturbed = self.perturbed(&factors);
        let draw = Draw::of(seed, &perturbed);
        // The controller is designed on the nominal plant with the drawn gains.
        let mut designed = self.scenario.clone();
        designed.controller.k1 = perturbed.controller.k1.clone();
        designed.controller.k2 = perturbed.controller.k2.clone();
        let plant = perturbed.prepare().map_err(|e| item(e.to_string()))?;
        let controller = designed.prepare_controller().map_err(|e| item(e.to_string()))?;
        Ok((draw, plant, controller))
    }

    /// The nominal scenario with `I_p`, `b`, `c`, `EI`, `l` (in the `[plant]` table and
    /// every `[[segment]]` override) and both gains times `factors`, in that order, and
    /// without its `[uncertainty]` table: that table states what the certificates assume
    /// of the nominal plant, and a run whose draw leaves its parameter box is still a run
    /// of the study (the spread, not the box, sets the draws).
    fn perturbed(&self, factors: &[f64; 7]) -> Scenario {
        let mut perturbed = self.scenario.clone();
        perturbed.uncertainty = None;
        perturbed.plant = scaled(self.scenario.plant, [factors[0], factors[1], factors[2], factors[3], factors[4]]);
        for seg in &mut perturbed.segment {
            for (v, f) in [&mut seg.inertia, &mut seg.damping, &mut seg.elastic, &mut seg.stiffness, &mut seg.length]
                .into_iter()
                .zip(factors)
            {
                *v = v.map(|x| x * f);
            }
        }
        let c = &self.scenario.controller;
        // `new` admits only scalar gains.
        let (k1, k2) = (c.k1.uniform().unwrap_or(f64::NAN), c.k2.uniform().unwrap_or(f64::NAN));
        perturbed.controller.k1 = (k1 * factors[5]).into();
        perturbed.controller.k2 = (k2 * factors[6]).into();
        perturbed
    }

    /// Why the configured fixed step cannot follow the flow of some run of the study, or
    /// `None`: the loop certificate's check of a fixed step
    /// ([`LoopCertifier::fixed_step_leaves_the_flow`](crate::stability::LoopCertifier::fixed_step_leaves_the_flow))
    /// on the nominal loop and at the 128 corners of the spread box (each of `I_p`, `b`,
    /// `c`, `EI`, `l`, `k1`, `k2` times `1 ± spread`). The reason is the nominal loop's, or
    /// the first failing corner's, with how many corners fail. `None` also for an adaptive
    /// method, whose error control keeps it on the flow. Such a run's row can be finite and
    /// `diverged = false` while it shows the method's growth, not the loop's response.
    ///
    /// What it does not see, as the certificate's check: a non-componentwise h's coupling
    /// (gravity), which can carry runs off where it passes; and points of the box between
    /// the corners, which can fail where every corner passes. The `[uncertainty]` table's
    /// parameter box does not enter (runs are drawn arbitrarily close to a corner outside
    /// it); a corner that fails validation otherwise is not checked.
    pub fn fixed_step_leaves_the_flow(&self) -> Option<String> {
        if !self.scenario.integrator.method.is_fixed_step() {
            return None;
        }
        let check = |factors: &[f64; 7]| {
            let prepared = self.perturbed(factors).prepare().ok()?;
            prepared.loop_certifier().ok()?.fixed_step_leaves_the_flow()
        };
        let s = self.spread;
        let corner = |bits: u32| std::array::from_fn(|k| if bits >> k & 1 == 1 { 1.0 + s } else { 1.0 - s });
        let failing: Vec<([f64; 7], String)> =
            (0..1u32 << 7).map(corner).filter_map(|f| check(&f).map(|reason| (f, reason))).collect();
        let count = failing.len();
        match (check(&[1.0; 7]), failing.first()) {
            (Some(reason), _) => Some(format!("{reason} (the nominal loop, and {count} of the study's 128 corners)")),
            (None, Some((factors, reason))) => {
                let named = ["I_p", "b", "c", "EI", "l", "k1", "k2"].iter().zip(factors);
                let at: Vec<String> = named.map(|(name, f)| format!("{name} × {f}")).collect();
                Some(format!("{reason} (at {count} of the study's 128 corners, the first {})", at.join(", ")))
            }
            (None, None) => None,
        }
    }

    /// Whether the study integrates with a fixed step under an h-model whose coupling
    /// between segments (gravity) [`MonteCarlo::fixed_step_leaves_the_flow`] does not see:
    /// its passing then says nothing of that coupling, and the command and the bindings
    /// say so.
    pub fn fixed_step_check_misses_the_coupling(&self) -> bool {
        self.scenario.integrator.method.is_fixed_step()
            && self.scenario.prepare().is_ok_and(|p| p.h.componentwise().is_none())
    }

    /// What the command and the bindings say of the study's fixed step before its runs:
    /// [`MonteCarlo::fixed_step_leaves_the_flow`]'s reason as a warning, else, when
    /// [`MonteCarlo::fixed_step_check_misses_the_coupling`], a note; `None` otherwise.
    pub fn fixed_step_notice(&self) -> Option<FixedStepNotice> {
        if let Some(reason) = self.fixed_step_leaves_the_flow() {
            let message = format!("{reason}; such a run's row shows the method's instability, not the loop's response");
            return Some(FixedStepNotice { warning: true, message });
        }
        self.fixed_step_check_misses_the_coupling().then(|| FixedStepNotice {
            warning: false,
            message: "the fixed-step check passed on the loop's linear part without the h-model's coupling between \
                      segments, which it does not see; a run can still leave the flow"
                .into(),
        })
    }

    /// Every run, one after the other on the calling thread.
    ///
    /// # Errors
    /// As [`MonteCarlo::run_one`].
    pub fn run_serial(&self) -> Result<Vec<Row>, StudyError> {
        (0..self.runs).map(|i| self.run_one(i)).collect()
    }

    /// Every run, spread over rayon's global thread pool (feature `parallel`). The result
    /// equals [`MonteCarlo::run_serial`]'s exactly.
    ///
    /// # Errors
    /// As [`MonteCarlo::run_one`].
    #[cfg(feature = "parallel")]
    pub fn run_parallel(&self) -> Result<Vec<Row>, StudyError> {
        use rayon::prelude::*;
        (0..self.runs).into_par_iter().map(|i| self.run_one(i)).collect()
    }

    /// The runs of `shard` as CSV to `out` (header, then one row per run in global order),
    /// on `threads` threads (rayon's global pool for `None`), calling `on_run` after each
    /// run, through [`study::write_csv`]; returns their summary. The bytes do not depend on
    /// `threads`, and the shards `0/N … N−1/N`, merged (`study::merge`), give the bytes of
    /// shard `0/1`.
    ///
    /// # Errors
    /// As [`MonteCarlo::run_one`]; [`StudyError::Io`] (path `output`) if `out` fails.
    pub fn write_csv(
        &self,
        shard: Shard,
        threads: Option<usize>,
        out: &mut dyn Write,
        output: &str,
        on_run: impl Fn() + Sync,
    ) -> Result<Summary, StudyError> {
        let mut summary = Summary::default();
        study::write_csv(
            shard,
            self.runs,
            threads,
            Row::CSV_HEADER,
            |i| self.run_one(i),
            on_run,
            |row| {
                summary.add(&row);
                row.to_csv()
            },
            out,
            output,
        )?;
        Ok(summary)
    }
}

/// What a study says of its fixed step ([`MonteCarlo::fixed_step_notice`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FixedStepNotice {
    /// A warning (the step leaves the flow somewhere in the box), not a note (the check
    /// cannot see the h-model's coupling).
    pub warning: bool,
    /// One line, without a prefix.
    pub message: String,
}

/// `p` with each parameter (`I_p`, `b`, `c`, `EI`, `l`) times its factor.
fn scaled(p: SegmentParams, f: [f64; 5]) -> SegmentParams {
    SegmentParams {
        inertia_density: p.inertia_density * f[0],
        damping: p.damping * f[1],
        elastic: p.elastic * f[2],
        stiffness: p.stiffness * f[3],
        length: p.length * f[4],
    }
}

/// The figures a [`Summary`] gives quantiles of, in CSV column order.
pub const SUMMARY_METRICS: [&str; 5] = ["final_error", "settling_time", "overshoot", "peak_torque", "steps"];

/// The probabilities of the quantiles a [`Summary`] reports, with their names.
pub const QUANTILES: [(&str, f64); 7] =
    [("min", 0.0), ("p05", 0.05), ("p25", 0.25), ("median", 0.5), ("p75", 0.75), ("p95", 0.95), ("max", 1.0)];

/// Quantiles of each figure over the runs that did not diverge (and, for
/// `settling_time`, that settled), and the number of failures. Built row by row, so it is
/// the same from a live study and from its merged CSV.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Summary {
    runs: usize,
    failures: usize,
    values: [Vec<f64>; 5],
}

/// The quantiles of one figure.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricSummary {
    /// How many runs the quantiles are over.
    pub count: usize,
    /// `(name, value)` for each of [`QUANTILES`]; empty when `count` is 0.
    pub quantiles: Vec<(String, f64)>,
}

impl Summary {
    /// The summary of `rows`.
    pub fn of<'a>(rows: impl IntoIterator<Item = &'a Row>) -> Summary {
        let mut s = Summary::default();
        for r in rows {
            s.add(r);
        }
        s
    }

    /// Adds one run.
    pub fn add(&mut self, row: &Row) {
        self.runs += 1;
        if row.diverged {
            self.failures += 1;
            return;
        }
        let figures =
            [row.final_error, row.settling_time.unwrap_or(f64::NAN), row.overshoot, row.peak_torque, row.steps as f64];
        for (v, x) in self.values.iter_mut().zip(figures) {
            if x.is_finite() {
                v.push(x);
            }
        }
    }

    /// Number of runs.
    pub fn runs(&self) -> usize {
        self.runs
    }

    /// Number of runs that diverged.
    pub fn failures(&self) -> usize {
        self.failures
    }

    /// The quantiles of `metric` (one of [`SUMMARY_METRICS`]) by linear interpolation
    /// between order statistics (`x_(⌊h⌋) + (h − ⌊h⌋)(x_(⌊h⌋+1) − x_(⌊h⌋))`, `h = (n − 1)p`:
    /// R's and NumPy's default); `None` for an unknown name.
    pub fn metric(&self, metric: &str) -> Option<MetricSummary> {
        let k = SUMMARY_METRICS.iter().position(|m| *m == metric)?;
        let mut v = self.values[k].clone();
        v.sort_by(f64::total_cmp);
        let quantile = |p: f64| {
            let h = (v.len() - 1) as f64 * p;
            let lo = h.floor() as usize;
            let hi = (lo + 1).min(v.len() - 1);
            v[lo] + (h - lo as f64) * (v[hi] - v[lo])
        };
        let quantiles = if v.is_empty() {
            Vec::new()
        } else {
            QUANTILES.iter().map(|(n, p)| (n.to_string(), quantile(*p))).collect()
        };
        Some(MetricSummary { count: v.len(), quantiles })
    }

    /// The summary as a JSON-ready value: `runs`, `failures`, and per metric `count` and
    /// the quantiles by name.
    pub fn report(&self) -> SummaryReport {
        SummaryReport {
            runs: self.runs,
            failures: self.failures,
            metrics: SUMMARY_METRICS
                .iter()
                .filter_map(|m| {
                    let s = self.metric(m)?;
                    let mut q: std::collections::BTreeMap<String, f64> = s.quantiles.into_iter().collect();
                    q.insert("count".into(), s.count as f64);
                    Some((m.to_string(), q))
                })
                .collect(),
        }
    }

    /// The summary as text, one line per metric.
    pub fn to_text(&self) -> String {
        let mut s = format!("{} runs, {} diverged\n", self.runs, self.failures);
        s.push_str(&format!("{:<14}{:>7}", "metric", "count"));
        for (n, _) in QUANTILES {
            s.push_str(&format!(" {n:>12}"));
        }
        s.push('\n');
        for m in SUMMARY_METRICS {
            let Some(q) = self.metric(m) else { continue };
            s.push_str(&format!("{m:<14}{:>7}", q.count));
            for (_, v) in &q.quantiles {
                s.push_str(&format!(" {v:>12.6e}"));
            }
            s.push('\n');
        }
        s
    }
}

/// [`Summary::report`]: what `--summary FILE` holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SummaryReport {
    /// Number of runs.
    pub runs: usize,
    /// Runs that diverged.
    pub failures: usize,
    /// Per metric, `count` and the quantiles by name (`min`, `p05`, …, `max`).
    pub metrics: std::collections::BTreeMap<String, std::collections::BTreeMap<String, f64>>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_reproducible_and_within_the_spread() {
        let study = MonteCarlo::fig5_bench(10, 42);
        assert_eq!(study.draw(3), study.draw(3));
        assert_ne!(study.draw(3), study.draw(4));
        let nominal = SegmentParams::default();
        for i in 0..10 {
            let d = study.draw(i);
            assert_eq!(d.seed, item_seed(42, i as u64));
            let p = d.plant;
            for (v, n) in [
                (p.inertia_density, nominal.inertia_density),
                (p.damping, nominal.damping),
                (p.elastic, nominal.elastic),
                (p.stiffness, nominal.stiffness),
                (p.length, nominal.length),
            ] {
                assert!((v / n - 1.0).abs() <= 0.2 + 1e-12);
            }
            assert!((d.k1 / 20.0 - 1.0).abs() <= 0.2 + 1e-12);
            assert!((d.k2 / 8.0 - 1.0).abs() <= 0.2 + 1e-12);
        }
    }

    #[test]
    fn zero_spread_reproduces_the_fig5_bench_reference() {
        let study = MonteCarlo::fig5_bench(1, 0).with_spread(0.0).unwrap();
        let row = study.run_one(0).unwrap();
        assert!(!row.diverged);
        // The reference final κ_1 of fig5-bench (theory §7.4), reached to 1e-6 at rtol 1e-6;
        // both segments settle alike, so the max-norm error is the θ-component's.
        let reference = (Fig5Bench::REFERENCE_FINAL_KAPPA[0] + std::f64::consts::PI / 14.0).abs();
        assert!((row.final_error - reference).abs() < 1e-6, "{} vs {reference}", row.final_error);
        assert!(row.settling_time.is_none(), "the offset is outside the 2 % band");
    }

    #[test]
    fn rows_equal_the_figures_of_the_recorded_run_bit_for_bit() {
        // The row folds the samples as they stream and records nothing; recompute its
        // figures from the recorded trajectory with the textbook definitions (last sample
        // outside the 2 % band, largest excursion past the target, largest |τ|).
        let study = MonteCarlo::fig5_bench(4, 5);
        for i in 0..4 {
            let row = study.run_one(i).unwrap();
            let (_, plant, mut controller) = study.set_up(i).unwrap();
            let traj = Simulation::new(&plant.arm, &*plant.h, &mut *controller)
                .boxed_integrator(plant.integrator)
                .time_span(0.0, plant.t_end)
                .output_interval(plant.output_dt)
                .initial_state(plant.initial)
                .run()
                .unwrap()
                .completed()
                .unwrap();
            let n2 = 2 * traj.n_segments();
            let goal = |c: usize| plant.target[c / 2][c % 2];
            let x = |k: usize, c: usize| traj.state(k)[c];
            let last = traj.len() - 1;
            let largest = (0..n2).map(|c| (goal(c) - x(0, c)).abs()).fold(0.0, f64::max);
            let (mut final_error, mut overshoot, mut settling) = (0.0f64, 0.0f64, Some(0.0f64));
            for c in 0..n2 {
                let step = (goal(c) - x(0, c)).abs();
                let reference = if step > 0.0 { step } else { largest };
                let direction = (goal(c) - x(0, c)).signum();
                let beyond = (0..=last)
                    .map(|k| if step > 0.0 { (x(k, c) - goal(c)) * direction } else { (x(k, c) - goal(c)).abs() });
                overshoot = overshoot.max(beyond.fold(0.0, f64::max) / reference);
                final_error = final_error.max((x(last, c) - goal(c)).abs());
                let outside = (0..=last).rev().find(|&k| (x(k, c) - goal(c)).abs() > 0.02 * reference);
                let settled = match outside {
                    None => Some(traj.times()[0]),
                    Some(k) if k < last => Some(traj.times()[k + 1]),
                    Some(_) => None,
                };
                settling = settling.zip(settled).map(|(a, b)| a.max(b));
            }
            let peak = (0..=last).flat_map(|k| traj.torques(k).iter().map(|t| t.abs())).fold(0.0, f64::max);
            assert_eq!(row.final_error.to_bits(), final_error.to_bits(), "run {i}");
            assert_eq!(row.overshoot.to_bits(), overshoot.to_bits(), "run {i}");
            assert_eq!(row.settling_time.map(f64::to_bits), settling.map(f64::to_bits), "run {i}");
            assert_eq!(row.peak_torque.to_bits(), peak.to_bits(), "run {i}");
            assert_eq!(row.steps, traj.stats().accepted_steps, "run {i}");
        }
    }

    #[test]
    fn csv_rows_read_back_bit_for_bit() {
        let study = MonteCarlo::fig5_bench(3, 9);
        for i in 0..3 {
            let row = study.run_one(i).unwrap();
            let line = row.to_csv();
            assert_eq!(Row::from_csv(line.trim_end()).unwrap(), row);
        }
        assert!(Row::from_csv("1,2,3").unwrap_err().contains("expected 15 fields"));
    }

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        let mut s = Summary::default();
        let base = MonteCarlo::fig5_bench(1, 0).draw(0);
        for (i, x) in [4.0, 1.0, 3.0, 2.0, 5.0].into_iter().enumerate() {
            s.add(&Row {
                index: i,
                draw: base,
                final_error: x,
                settling_time: (i != 0).then_some(x),
                overshoot: 0.0,
                peak_torque: 0.0,
                diverged: false,
                steps: 1,
            });
        }
        s.add(&Row {
            index: 5,
            draw: base,
            final_error: 100.0,
            settling_time: None,
            overshoot: 0.0,
            peak_torque: 0.0,
            diverged: true,
            steps: 1,
        });
        assert_eq!((s.runs(), s.failures()), (6, 1));
        let q = s.metric("final_error").unwrap();
        assert_eq!(q.count, 5);
        // Sorted 1..5: h = 4p, so p05 = 1.2, p25 = 2, median = 3, p95 = 4.8.
        let get = |name: &str| q.quantiles.iter().find(|(n, _)| n == name).unwrap().1;
        assert_eq!((get("min"), get("p25"), get("median"), get("p75"), get("max")), (1.0, 2.0, 3.0, 4.0, 5.0));
        assert!((get("p05") - 1.2).abs() < 1e-15 && (get("p95") - 4.8).abs() < 1e-15);
        // The unsettled run is left out of settling_time: 1, 2, 3, 5 minus the 4 of run 0.
        assert_eq!(s.metric("settling_time").unwrap().count, 4);
    }
}
