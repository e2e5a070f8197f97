//! Observers: what a [`Simulation`](crate::Simulation) streams its output samples to.

use std::ops::ControlFlow;

use crate::integrate::Stats;
use crate::model::Arm;
use crate::trajectory::Trajectory;

/// One output sample: the state and the torque applied at time `t`. Slices use the flat
/// per-segment layout `[x_θ1, x_q1, x_θ2, …]` (length `2N` each).
#[derive(Debug, Clone, Copy)]
pub struct Sample<'a> {
    /// Time.
    pub t: f64,
    /// Curvatures `κ`.
    pub kappa: &'a [f64],
    /// Curvature rates `κ̇`.
    pub dkappa: &'a [f64],
    /// The controller's continuous states `z` (empty for a law without states; see
    /// [`Controller::state_dim`](crate::control::Controller::state_dim)).
    pub controller_state: &'a [f64],
    /// Torques `τ` (for a sampled controller, the value held at `t`).
    pub torque: &'a [f64],
}

/// Consecutive output samples, in time order: what [`Observer::on_samples`] receives. The
/// simulation delivers the output times that fall inside one integrator step this way.
#[derive(Debug, Clone, Copy)]
pub struct Samples<'a> {
    times: &'a [f64],
    /// One state `(κ, κ̇, z)` per time, back to back.
    states: &'a [f64],
    /// One torque (`2N` values) per time, back to back.
    torques: &'a [f64],
    /// `2N`.
    n2: usize,
}

impl<'a> Samples<'a> {
    /// The samples at `times` with states `states` and torques `torques` (rows of the
    /// state's and of `n2` values, one per time).
    pub(crate) fn new(times: &'a [f64], states: &'a [f64], torques: &'a [f64], n2: usize) -> Self {
        debug_assert!(torques.len() == times.len() * n2 && states.len() % times.len().max(1) == 0);
        Samples { times, states, torques, n2 }
    }

    /// How many samples there are.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// The sample times.
    pub fn times(&self) -> &'a [f64] {
        self.times
    }

    /// Sample `j`.
    ///
    /// # Panics
    /// For `j ≥ len()`.
    pub fn get(&self, j: usize) -> Sample<'a> {
        let (n2, dim) = (self.n2, self.dim());
        let y = &self.states[j * dim..(j + 1) * dim];
        Sample {
            t: self.times[j],
            kappa: &y[..n2],
            dkappa: &y[n2..2 * n2],
            controller_state: &y[2 * n2..],
            torque: &self.torques[j * n2..(j + 1) * n2],
        }
    }

    /// The samples one by one.
    pub fn iter(&self) -> impl Iterator<Item = Sample<'a>> + '_ {
        (0..self.len()).map(|j| self.get(j))
    }

    /// The state's length, `2N + m` (`m` controller states).
    pub(crate) fn dim(&self) -> usize {
        self.states.len() / self.times.len().max(1)
    }

    /// The states, one row of [`dim`](Samples::dim) values per time.
    pub(crate) fn states(&self) -> &'a [f64] {
        self.states
    }

    /// The torques, one row of [`components`](Samples::components) values per time.
    pub(crate) fn torques(&self) -> &'a [f64] {
        self.torques
    }

    /// `2N`, the number of curvature components (and of torques).
    pub(crate) fn components(&self) -> usize {
        self.n2
    }
}

/// Receives a run's samples as they are produced (argmin's observer pattern).
pub trait Observer {
    /// Called once before the first sample.
    fn on_start(&mut self, arm: &Arm, t0: f64) {
        let _ = (arm, t0);
    }

    /// Called for every output sample, in time order.
    fn on_sample(&mut self, sample: &Sample<'_>);

    /// Called, instead of [`on_sample`](Observer::on_sample) for each, with consecutive
    /// output samples that the simulation has at once (those inside one integrator step).
    /// The default hands them to `on_sample` one by one; an observer that folds its
    /// samples may do them together, to the same effect.
    fn on_samples(&mut self, samples: &Samples<'_>) {
        for s in samples.iter() {
            self.on_sample(&s);
        }
    }

    /// Called after every integrator step, which reached time `t` (every output sample
    /// before `t` has been delivered). Returning [`ControlFlow::Break`] stops the run there: it
    /// ends with [`Outcome::Interrupted`](crate::Outcome::Interrupted), keeping its samples.
    /// This is how a caller stops a run from outside (a Ctrl-C flag, a time budget). The
    /// default goes on.
    fn on_step(&mut self, t: f64) -> ControlFlow<()> {
        let _ = t;
        ControlFlow::Continue(())
    }

    /// Called once when the run ends, successfully or not, with the time reached.
    fn on_finish(&mut self, t: f64, stats: &Stats) {
        let _ = (t, stats);
    }
}

/// Records every sample into a [`Trajectory`]; the simulation always runs one.
#[derive(Debug, Clone, Default)]
pub struct TrajectoryRecorder {
    trajectory: Trajectory,
}

impl TrajectoryRecorder {
    /// An empty recorder.
    pub fn new() -> Self {
        Self::default()
    }

    /// The samples recorded so far.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// Takes the recorded trajectory.
    pub fn into_trajectory(self) -> Trajectory {
        self.trajectory
    }
}

impl Observer for TrajectoryRecorder {
    fn on_start(&mut self, arm: &Arm, _t0: f64) {
        self.trajectory = Trajectory::empty(arm.n_segments());
    }

    fn on_sample(&mut self, s: &Sample<'_>) {
        self.trajectory.push(s.t, s.kappa, s.dkappa, s.torque);
    }

    fn on_finish(&mut self, _t: f64, stats: &Stats) {
        self.trajectory.set_stats(*stats);
    }
}
