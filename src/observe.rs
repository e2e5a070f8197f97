//! Observers: what a [`Simulation`](crate::Simulation) streams its output samples to.

use std::ops::ControlFlow;

use crate::error::{Error, Result};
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
    /// The samples at `times` with states `states` (one row per time, each `κ`, `κ̇` and
    /// the controller's states: at least `2·components` values) and torques `torques` (one
    /// row of `components` values per time), `components = 2N`. For testing an observer's
    /// [`on_samples`](Observer::on_samples); the simulation builds its own.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when `torques` does not hold `components` values per
    /// time, or `states` not the same whole number of values (at least `2·components`)
    /// per time.
    pub fn new(times: &'a [f64], states: &'a [f64], torques: &'a [f64], components: usize) -> Result<Self> {
        let count = times.len();
        if torques.len() != count * components {
            return Err(Error::DimensionMismatch {
                field: "torques".into(),
                expected: count * components,
                found: torques.len(),
            });
        }
        let dim = states.len().checked_div(count).unwrap_or(2 * components);
        if states.len() != count * dim || dim < 2 * components {
            return Err(Error::DimensionMismatch {
                field: "states".into(),
                expected: count * dim.max(2 * components),
                found: states.len(),
            });
        }
        Ok(Self::from_parts(times, states, torques, components))
    }

    /// [`Samples::new`] for rows the simulation laid out itself.
    pub(crate) fn from_parts(times: &'a [f64], states: &'a [f64], torques: &'a [f64], components: usize) -> Self {
        debug_assert!(torques.len() == times.len() * components && states.len() % times.len().max(1) == 0);
        Samples { times, states, torques, n2: components }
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
    pub fn dim(&self) -> usize {
        self.states.len() / self.times.len().max(1)
    }

    /// The states, one row of [`dim`](Samples::dim) values per time.
    pub fn states(&self) -> &'a [f64] {
        self.states
    }

    /// The torques, one row of [`components`](Samples::components) values per time.
    pub fn torques(&self) -> &'a [f64] {
        self.torques
    }

    /// `2N`, the number of curvature components (and of torques).
    pub fn components(&self) -> usize {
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
    /// output samples that the simulation has at once (those inside one integrator step,
    /// up to 64, fewer on a long arm). The default hands them to `on_sample` one by one; an
    /// observer that folds its samples may do them together, to the same effect. Each
    /// observer receives a batch in turn, so observers that share state see all of one
    /// observer's samples of a step before the next one's (each still in time order).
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_refused_unless_each_time_has_a_state_and_a_torque_row() {
        let (times, states, torques) = ([0.0, 0.1], [0.0; 16], [0.0; 8]);
        let ok = Samples::new(&times, &states, &torques, 4).unwrap();
        assert_eq!((ok.len(), ok.dim(), ok.components()), (2, 8, 4));
        assert_eq!(ok.get(1).kappa.len(), 4);
        let field = |r: Result<Samples<'_>>| match r {
            Err(Error::DimensionMismatch { field, .. }) => field,
            other => panic!("expected a dimension mismatch, got {other:?}"),
        };
        assert_eq!(field(Samples::new(&times, &states, &torques[..7], 4)), "torques");
        assert_eq!(field(Samples::new(&times, &states[..15], &torques, 4)), "states");
        // A row shorter than κ and κ̇.
        assert_eq!(field(Samples::new(&times, &states[..12], &torques, 4)), "states");
        assert!(Samples::new(&[], &[], &[], 4).unwrap().is_empty());
    }
}
