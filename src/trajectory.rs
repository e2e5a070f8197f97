//! [`Trajectory`]: the samples a run recorded.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::integrate::Stats;
use crate::model::ArmState;

/// Sampled output of a run: times, states and the torques applied.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    n_segments: usize,
    times: Vec<f64>,
    states: Vec<Vec<f64>>,
    torques: Vec<Vec<f64>>,
    stats: Stats,
}

impl Trajectory {
    pub(crate) fn empty(n_segments: usize) -> Self {
        Trajectory { n_segments, ..Default::default() }
    }

    pub(crate) fn push(&mut self, t: f64, kappa: &[f64], dkappa: &[f64], torque: &[f64]) {
        self.times.push(t);
        let mut y = Vec::with_capacity(kappa.len() + dkappa.len());
        y.extend_from_slice(kappa);
        y.extend_from_slice(dkappa);
        self.states.push(y);
        self.torques.push(torque.to_vec());
    }

    pub(crate) fn set_stats(&mut self, stats: Stats) {
        self.stats = stats;
    }

    /// Number of segments `N`.
    pub fn n_segments(&self) -> usize {
        self.n_segments
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// `true` when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Sample times.
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// State `k` as a flat vector (layout of [`Arm`](crate::model::Arm)).
    pub fn state(&self, k: usize) -> &[f64] {
        &self.states[k]
    }

    /// Torques of sample `k`, `[τ_θ1, τ_q1, …]`.
    pub fn torques(&self, k: usize) -> &[f64] {
        &self.torques[k]
    }

    /// `κ_i` at sample `k`.
    pub fn kappa(&self, k: usize, i: usize) -> Vector2<f64> {
        Vector2::new(self.states[k][2 * i], self.states[k][2 * i + 1])
    }

    /// `κ̇_i` at sample `k`.
    pub fn dkappa(&self, k: usize, i: usize) -> Vector2<f64> {
        let o = 2 * self.n_segments;
        Vector2::new(self.states[k][o + 2 * i], self.states[k][o + 2 * i + 1])
    }

    /// `τ_i` at sample `k`.
    pub fn torque(&self, k: usize, i: usize) -> Vector2<f64> {
        Vector2::new(self.torques[k][2 * i], self.torques[k][2 * i + 1])
    }

    /// The last recorded state, if any.
    pub fn final_state(&self) -> Option<ArmState> {
        self.states.last().and_then(|y| ArmState::from_vec(y.clone()).ok())
    }

    /// The integrator's work counters for the run.
    pub fn stats(&self) -> Stats {
        self.stats
    }
}
