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

/// Receives a run's samples as they are produced (argmin's observer pattern).
pub trait Observer {
    /// Called once before the first sample.
    fn on_start(&mut self, arm: &Arm, t0: f64) {
        let _ = (arm, t0);
    }

    /// Called for every output sample, in time order.
    fn on_sample(&mut self, sample: &Sample<'_>);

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
