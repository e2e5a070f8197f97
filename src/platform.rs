//! Emulation of the experimental platform of Section VI (Figs. 7–9): what a real rig adds
//! to the ideal closed loop of eq. (2) + eq. (15).
//!
//! Signal chain at each sample instant `t_k = t0 + kT` (zero-order hold in between):
//!
//! 1. **Boundary angle sensors.** Only the orientation angles at the segment ends are
//!    measured: the cumulative `Θ_i = Σ_{j≤i} l_j κ_θj` and `Q_i = Σ_{j≤i} l_j κ_qj`
//!    ([theory §6](crate::theory#6-kinematics), θ and q continuous and piecewise linear). Each reading gets Gaussian
//!    noise of standard deviation `σ` and is then quantised to the encoder step `Δ`
//!    (`Δ·round(x/Δ)`). The curvature is recovered as `κ_i^m = (Θ_i^m − Θ_{i−1}^m)/l_i`
//!    (base angle known exactly), so its quantisation error is at most `Δ/l_i`: the
//!    **curvature resolution** [`PlatformConfig::curvature_resolution`].
//! 2. **Rate estimate** `κ̇` ([`RateEstimator`]): a backward difference through a
//!    first-order low-pass, discretised exactly,
//!    `v_k = a v_{k−1} + (1 − a)(κ_k^m − κ_{k−1}^m)/T`, `a = e^{−T/T_f}`; or the true rate
//!    (an ideal rate sensor) for comparisons.
//! 3. **Control law**: any continuous [`Controller`] evaluated on the measured curvature and
//!    the estimated rate, then **saturated** per component at `±τ_max`.
//! 4. **Motor lag**: the torque the cable actually applies follows the held command through
//!    `T_m τ̇ = τ_cmd − τ` (first order), carried as extra states of the integrated system
//!    `(κ, κ̇, τ)`; with `T_m = 0` the command is applied directly.
//!
//! Steps 1–3 and the motor lag are one stateful controller, [`Rig`]: its
//! [`Controller::sample`] runs the sensors, the rate estimate, the law and the saturation,
//! and the motor torques are its continuous states ([`Controller::state_dim`]), the closed
//! loop's one extension point for extra states. A platform run is a [`Simulation`](crate::sim::Simulation) of a
//! [`Rig`], so the rig runs through the same time loop as every other run:
//!
//! ```
//! use flexarm::prelude::*;
//! use flexarm::platform::{PlatformConfig, Rig};
//! let arm = Arm::paper(1)?;
//! let law = PdFeedforward::linear(&arm, 20.0, 8.0, &[Vector2::new(-1.2, 1.8)])?;
//! let mut rig = Rig::new(&arm, &law, PlatformConfig::default())?;
//! let run = Simulation::new(&arm, &NoH, &mut rig).time_span(0.0, 2.0).run()?;
//! let k = run.trajectory.kappa(run.trajectory.len() - 1, 0);
//! assert!((k - Vector2::new(-1.2, 1.8)).norm() < 0.01);
//! // What the digital controller measured and commanded at each sample, t = 0, 2 ms, …, 1.998 s:
//! assert_eq!(rig.samples().len(), 1000);
//! # Ok::<(), flexarm::Error>(())
//! ```
//!
//! The trajectory holds the true state, with the torque the motors actually apply (after
//! the lag); the motors start at zero torque.
//! The noise comes from a seeded ChaCha8 generator: a run is reproducible from its
//! [`PlatformConfig::seed`].

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use std::borrow::Cow;

use crate::control::{Controller, LawDescription};
use crate::error::{Error, Result, require_non_negative, require_positive};
use crate::model::Arm;

/// How the controller gets `κ̇` (step 2 of the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RateEstimator {
    /// The true rate at the sample instant: an ideal rate sensor (for comparisons).
    Exact,
    /// Backward difference of the measured curvature through a first-order low-pass of
    /// time constant `time_constant` (s; 0 = the raw difference).
    FilteredDifference {
        /// Low-pass time constant `T_f` (s), ≥ 0.
        time_constant: f64,
    },
}

/// The rig's imperfections. [`Default`] is a plausible cable-driven rig: 500 Hz control,
/// 12-bit absolute encoders (`Δ = 2π/4096 rad`) with `σ = 5·10⁻⁴ rad` of noise, a 5 ms
/// rate filter, `±60 N·m` torque limit and a 10 ms motor lag.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatformConfig {
    /// Sampling period `T` (s) of the digital controller, > 0.
    pub sample_period: f64,
    /// Standard deviation `σ` of the angle-sensor noise (rad), ≥ 0.
    pub sensor_noise: f64,
    /// Quantisation step `Δ` of the angle sensors (rad), ≥ 0 (0: no quantisation).
    pub sensor_resolution: f64,
    /// How `κ̇` is obtained.
    pub rate: RateEstimator,
    /// Per-component torque limit `τ_max` (N·m), > 0, or `None` for no saturation.
    pub torque_limit: Option<f64>,
    /// Motor time constant `T_m` (s), ≥ 0 (0: no lag).
    pub motor_time_constant: f64,
    /// Seed of the sensor-noise generator.
    pub seed: u64,
}

impl Default for PlatformConfig {
    fn default() -> Self {
        PlatformConfig {
            sample_period: 2e-3,
            sensor_noise: 5e-4,
            sensor_resolution: std::f64::consts::TAU / 4096.0,
            rate: RateEstimator::FilteredDifference { time_constant: 5e-3 },
            torque_limit: Some(60.0),
            motor_time_constant: 1e-2,
            seed: 0,
        }
    }
}

impl PlatformConfig {
    /// An ideal rig sampled every `sample_period`: no noise, no quantisation, exact rate,
    /// no saturation, no lag. It reproduces the core's [`Sampled`](crate::control::Sampled)
    /// loop.
    pub fn ideal(sample_period: f64) -> Self {
        PlatformConfig {
            sample_period,
            sensor_noise: 0.0,
            sensor_resolution: 0.0,
            rate: RateEstimator::Exact,
            torque_limit: None,
            motor_time_constant: 0.0,
            seed: 0,
        }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first offending field.
    pub fn validate(&self) -> Result<()> {
        require_positive("sample_period", self.sample_period)?;
        require_non_negative("sensor_noise", self.sensor_noise)?;
        require_non_negative("sensor_resolution", self.sensor_resolution)?;
        if let RateEstimator::FilteredDifference { time_constant } = self.rate {
            require_non_negative("rate.time_constant", time_constant)?;
        }
        if let Some(limit) = self.torque_limit {
            require_positive("torque_limit", limit)?;
        }
        require_non_negative("motor_time_constant", self.motor_time_constant)?;
        Ok(())
    }

    /// The worst-case curvature error from quantisation alone on a segment of length
    /// `length`: two readings each off by at most `Δ/2`, over `l`, i.e. `Δ/l` (1/m).
    pub fn curvature_resolution(&self, length: f64) -> f64 {
        self.sensor_resolution / length
    }
}

/// What the digital controller saw and did at one sample instant.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerSample {
    /// Sample time `t_k`.
    pub t: f64,
    /// Measured curvatures `κ^m` (flat layout `[κ_θ1, κ_q1, …]`).
    pub measured: Vec<f64>,
    /// Estimated rates (flat layout).
    pub rate_estimate: Vec<f64>,
    /// Commanded torque after saturation, held until the next sample (flat layout).
    pub command: Vec<f64>,
}

/// Sensors and rate estimator: the controller's view of the arm.
struct Measurement {
    rng: ChaCha8Rng,
    angles: Vec<f64>,
    previous: Option<Vec<f64>>,
    kappa: Vec<f64>,
    rate: Vec<f64>,
}

impl Measurement {
    fn new(n2: usize, seed: u64) -> Self {
        Measurement {
            rng: ChaCha8Rng::seed_from_u64(seed),
            angles: vec![0.0; n2],
            previous: None,
            kappa: vec![0.0; n2],
            rate: vec![0.0; n2],
        }
    }

    fn update(&mut self, config: &PlatformConfig, lengths: &[f64], kappa: &[f64], dkappa: &[f64]) {
        // Cumulative boundary angles Θ_i, Q_i, then noise and quantisation per reading.
        let (mut theta, mut q) = (0.0, 0.0);
        for (i, l) in lengths.iter().enumerate() {
            theta += l * kappa[2 * i];
            q += l * kappa[2 * i + 1];
            self.angles[2 * i] = theta;
            self.angles[2 * i + 1] = q;
        }
        for a in self.angles.iter_mut() {
            if config.sensor_noise > 0.0 {
                *a += config.sensor_noise * standard_normal(&mut self.rng);
            }
            if config.sensor_resolution > 0.0 {
                *a = config.sensor_resolution * (*a / config.sensor_resolution).round();
            }
        }
        let (mut prev_theta, mut prev_q) = (0.0, 0.0);
        for (i, l) in lengths.iter().enumerate() {
            self.kappa[2 * i] = (self.angles[2 * i] - prev_theta) / l;
            self.kappa[2 * i + 1] = (self.angles[2 * i + 1] - prev_q) / l;
            prev_theta = self.angles[2 * i];
            prev_q = self.angles[2 * i + 1];
        }
        match config.rate {
            RateEstimator::Exact => self.rate.copy_from_slice(dkappa),
            RateEstimator::FilteredDifference { time_constant } => {
                let t = config.sample_period;
                let a = if time_constant > 0.0 { (-t / time_constant).exp() } else { 0.0 };
                match &mut self.previous {
                    None => self.rate.fill(0.0),
                    Some(prev) => {
                        for k in 0..self.rate.len() {
                            self.rate[k] = a * self.rate[k] + (1.0 - a) * (self.kappa[k] - prev[k]) / t;
                        }
                    }
                }
            }
        }
        match &mut self.previous {
            Some(prev) => prev.copy_from_slice(&self.kappa),
            None => self.previous = Some(self.kappa.clone()),
        }
    }
}

/// The emulated rig as a controller: at each sample it measures the arm (step 1), estimates
/// the rate (step 2), evaluates the continuous law `law` on what it measured and saturates
/// the command (step 3); the motor torques `τ` are its continuous states, following
/// `T_m τ̇ = τ_cmd − τ` (step 4), and [`Controller::torque`] is what the motors apply.
/// Without lag (`T_m = 0`) it has no states and applies the held command.
///
/// The law runs on measured values only, through its [`Controller::torque`]: a law with
/// continuous states or its own sampling period is refused, not run as its static part.
pub struct Rig<'a> {
    law: &'a dyn Controller,
    config: PlatformConfig,
    lengths: Vec<f64>,
    sensors: Measurement,
    command: Vec<f64>,
    log: Vec<ControllerSample>,
}

impl<'a> Rig<'a> {
    /// The rig `config` running the continuous law `law` digitally on `arm`.
    ///
    /// # Errors
    /// As [`PlatformConfig::validate`]; [`Error::DimensionMismatch`] if `law` does not fit
    /// `arm`; [`Error::Unsupported`] for a law with continuous states or a sampling period.
    pub fn new(arm: &Arm, law: &'a dyn Controller, config: PlatformConfig) -> Result<Self> {
        config.validate()?;
        law.check(arm)?;
        if law.state_dim() > 0 || law.sample_period().is_some() {
            return Err(Error::Unsupported(
                "the rig runs a static continuous law; a law with states or a sampling period cannot run on it".into(),
            ));
        }
        let n2 = 2 * arm.n_segments();
        Ok(Rig {
            law,
            config,
            lengths: arm.segments().iter().map(|s| s.length()).collect(),
            sensors: Measurement::new(n2, config.seed),
            command: vec![0.0; n2],
            log: Vec::new(),
        })
    }

    /// What the digital controller saw and did at every sample so far.
    pub fn samples(&self) -> &[ControllerSample] {
        &self.log
    }

    /// Takes the sample records.
    pub fn into_samples(self) -> Vec<ControllerSample> {
        self.log
    }

    fn has_lag(&self) -> bool {
        self.config.motor_time_constant > 0.0
    }
}

impl Controller for Rig<'_> {
    fn torque(&self, _t: f64, _kappa: &[f64], _dkappa: &[f64], state: &[f64], tau: &mut [f64]) {
        tau.copy_from_slice(if self.has_lag() { state } else { &self.command });
    }

    fn state_dim(&self) -> usize {
        if self.has_lag() { self.command.len() } else { 0 }
    }

    fn state_derivative(&self, _t: f64, _kappa: &[f64], _dkappa: &[f64], state: &[f64], dstate: &mut [f64]) {
        let inv_tm = 1.0 / self.config.motor_time_constant;
        for ((d, c), tau) in dstate.iter_mut().zip(&self.command).zip(state) {
            *d = (c - tau) * inv_tm;
        }
    }

    fn sample_period(&self) -> Option<f64> {
        Some(self.config.sample_period)
    }

    fn sample(&mut self, t: f64, kappa: &[f64], dkappa: &[f64], _state: &mut [f64]) {
        self.sensors.update(&self.config, &self.lengths, kappa, dkappa);
        self.law.torque(t, &self.sensors.kappa, &self.sensors.rate, &[], &mut self.command);
        if let Some(limit) = self.config.torque_limit {
            for c in self.command.iter_mut() {
                *c = c.clamp(-limit, limit);
            }
        }
        self.log.push(ControllerSample {
            t,
            measured: self.sensors.kappa.clone(),
            rate_estimate: self.sensors.rate.clone(),
            command: self.command.clone(),
        });
    }

    /// Refused by the certificates: quantised, noisy sensors, the rate filter and the motor
    /// lag are a stateful chain around the law, which no certificate here covers (a sampled
    /// PD loop without them is certified: [`crate::control::Sampled`]).
    fn describe(&self) -> LawDescription<'_> {
        LawDescription::Unsupported(Cow::Borrowed(
            "the emulated rig: its sensors, rate filter and motor lag are a stateful chain the certificates do not cover",
        ))
    }

    fn check(&self, arm: &Arm) -> Result<()> {
        arm.check_len("rig segments", self.lengths.len())?;
        self.law.check(arm)
    }
}

/// A standard normal variate by the Box–Muller transform (no extra dependency).
fn standard_normal(rng: &mut impl Rng) -> f64 {
    // u1 ∈ (0, 1] keeps the logarithm finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
