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
//! The plant between samples is integrated with any [`Integrator`], restarted at every
//! sample because the right-hand side jumps there. The noise comes from a seeded ChaCha8
//! generator: a run is reproducible from its [`PlatformConfig::seed`].

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::control::Controller;
use crate::error::{Error, IntegrationError, Result, require_finite, require_non_negative, require_positive};
use crate::integrate::{ExplicitRk, Integrator, OdeSystem};
use crate::model::{Arm, ArmState, HModel};
use crate::sim::{Grid, Outcome, SampleClock};
use crate::trajectory::Trajectory;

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

/// The result of a platform run.
#[derive(Debug, Clone, PartialEq)]
pub struct PlatformRun {
    /// The true state at the output times, with the torque the motors actually apply
    /// (after the lag).
    pub trajectory: Trajectory,
    /// One record per controller sample.
    pub samples: Vec<ControllerSample>,
    /// How the run ended; a diverged run keeps the samples recorded before it.
    pub outcome: Outcome,
}

/// The plant `I_p κ̈ + b κ̇ + EI* κ − (2/l) h = c* τ` (eq. 2) driven by motors with lag: state
/// `(κ, κ̇, τ)` of length `6N` (or `(κ, κ̇)` of length `4N` without lag).
struct LaggedPlant<'a> {
    arm: &'a Arm,
    h: &'a dyn HModel,
    command: Vec<f64>,
    h_buf: Vec<f64>,
    motor_time_constant: f64,
}

impl LaggedPlant<'_> {
    fn n2(&self) -> usize {
        self.command.len()
    }

    fn has_lag(&self) -> bool {
        self.motor_time_constant > 0.0
    }

    /// The torque the cables apply in state `y`.
    fn applied<'y>(&'y self, y: &'y [f64]) -> &'y [f64] {
        let n2 = self.n2();
        if self.has_lag() { &y[2 * n2..3 * n2] } else { &self.command }
    }
}

impl OdeSystem for LaggedPlant<'_> {
    fn dim(&self) -> usize {
        if self.has_lag() { 3 * self.n2() } else { 2 * self.n2() }
    }

    fn rhs(&mut self, _t: f64, y: &[f64], dy: &mut [f64]) {
        let n2 = self.n2();
        let (kappa, rest) = y.split_at(n2);
        let dkappa = &rest[..n2];
        self.h_buf.fill(0.0);
        self.h.accumulate(self.arm, kappa, dkappa, &mut self.h_buf);
        let (dpos, rest) = dy.split_at_mut(n2);
        dpos.copy_from_slice(dkappa);
        let (dvel, dtau) = rest.split_at_mut(n2);
        let has_lag = self.has_lag();
        let tau = if has_lag { &y[2 * n2..3 * n2] } else { &self.command[..] };
        for (i, s) in self.arm.segments().iter().enumerate() {
            for k in 2 * i..2 * i + 2 {
                dvel[k] = s.acceleration(kappa[k], dkappa[k], self.h_buf[k], tau[k]);
            }
        }
        if has_lag {
            let inv_tm = 1.0 / self.motor_time_constant;
            for k in 0..n2 {
                dtau[k] = (self.command[k] - tau[k]) * inv_tm;
            }
        }
    }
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

    fn update(&mut self, config: &PlatformConfig, arm: &Arm, kappa: &[f64], dkappa: &[f64]) {
        // Cumulative boundary angles Θ_i, Q_i, then noise and quantisation per reading.
        let (mut theta, mut q) = (0.0, 0.0);
        for (i, s) in arm.segments().iter().enumerate() {
            theta += s.length() * kappa[2 * i];
            q += s.length() * kappa[2 * i + 1];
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
        for (i, s) in arm.segments().iter().enumerate() {
            self.kappa[2 * i] = (self.angles[2 * i] - prev_theta) / s.length();
            self.kappa[2 * i + 1] = (self.angles[2 * i + 1] - prev_q) / s.length();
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

/// A run of the emulated platform: arm, h-model, control law, rig configuration,
/// integrator, time span and output sampling. Mirrors [`Simulation`](crate::Simulation).
///
/// Defaults: Dormand–Prince at [`Tolerance::DEFAULT`](crate::integrate::Tolerance::DEFAULT); `t ∈ [0, 10]`; output every
/// 0.01 s; the vertical arm at rest with zero motor torque.
///
/// ```
/// use flexarm::prelude::*;
/// use flexarm::platform::{PlatformConfig, PlatformSimulation};
/// let arm = Arm::paper(1)?;
/// let mut law = PdFeedforward::linear(&arm, 20.0, 8.0, &[Vector2::new(-1.2, 1.8)])?;
/// let run = PlatformSimulation::new(&arm, &NoH, &mut law, PlatformConfig::default())?
///     .time_span(0.0, 2.0)
///     .run()?;
/// let k = run.trajectory.kappa(run.trajectory.len() - 1, 0);
/// assert!((k - Vector2::new(-1.2, 1.8)).norm() < 0.01);
/// # Ok::<(), flexarm::Error>(())
/// ```
pub struct PlatformSimulation<'a> {
    arm: &'a Arm,
    h: &'a dyn HModel,
    law: &'a mut dyn Controller,
    config: PlatformConfig,
    integrator: Box<dyn Integrator + 'a>,
    t0: f64,
    t_end: f64,
    output_interval: f64,
    initial: Option<ArmState>,
}

impl<'a> PlatformSimulation<'a> {
    /// The rig `config` running the continuous law `law` digitally on `arm` with
    /// nonlinear term `h`.
    ///
    /// # Errors
    /// As [`PlatformConfig::validate`]; [`Error::DimensionMismatch`] if `h` or `law` do
    /// not fit `arm`.
    pub fn new(arm: &'a Arm, h: &'a dyn HModel, law: &'a mut dyn Controller, config: PlatformConfig) -> Result<Self> {
        config.validate()?;
        h.check(arm)?;
        law.check(arm)?;
        Ok(PlatformSimulation {
            arm,
            h,
            law,
            config,
            integrator: Box::new(ExplicitRk::default()),
            t0: 0.0,
            t_end: 10.0,
            output_interval: 0.01,
            initial: None,
        })
    }

    /// The integrator for the plant between samples.
    pub fn integrator(mut self, integrator: impl Integrator + 'a) -> Self {
        self.integrator = Box::new(integrator);
        self
    }

    /// Integrate over `[t0, t_end]`.
    pub fn time_span(mut self, t0: f64, t_end: f64) -> Self {
        self.t0 = t0;
        self.t_end = t_end;
        self
    }

    /// Spacing of output samples.
    pub fn output_interval(mut self, dt: f64) -> Self {
        self.output_interval = dt;
        self
    }

    /// Initial state (default: vertical, at rest); the motors start at zero torque.
    pub fn initial_state(mut self, state: ArmState) -> Self {
        self.initial = Some(state);
        self
    }

    /// Runs the emulation.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a bad time span, output interval or initial state;
    /// [`Error::DimensionMismatch`] if the initial state does not fit the arm;
    /// A run that fails part-way is not an error: see [`PlatformRun::outcome`].
    pub fn run(self) -> Result<PlatformRun> {
        let PlatformSimulation { arm, h, law, config, mut integrator, t0, t_end, output_interval, initial } = self;
        require_finite("t0", t0)?;
        if !(t_end.is_finite() && t_end > t0) {
            return Err(Error::invalid("t_end", t_end, format!("must be finite and > t0 = {t0}")));
        }
        require_positive("output_interval", output_interval)?;
        let span = t_end - t0;
        if span / output_interval > crate::sim::MAX_SAMPLES || span / config.sample_period > crate::sim::MAX_SAMPLES {
            return Err(Error::invalid("output_interval", output_interval, "too many samples for the time span"));
        }
        let n2 = 2 * arm.n_segments();
        let state = initial.unwrap_or_else(|| ArmState::at_rest(arm.n_segments()));
        if state.as_slice().len() != arm.state_dim() {
            return Err(Error::DimensionMismatch {
                field: "initial".into(),
                expected: arm.state_dim(),
                found: state.as_slice().len(),
            });
        }
        if let Some(i) = state.as_slice().iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(format!("initial[{i}]"), state.as_slice()[i], "must be finite"));
        }
        let mut sys = LaggedPlant {
            arm,
            h,
            command: vec![0.0; n2],
            h_buf: vec![0.0; n2],
            motor_time_constant: config.motor_time_constant,
        };
        let mut y = state.into_vec();
        y.resize(sys.dim(), 0.0);
        let mut looped = Loop {
            trajectory: Trajectory::empty(arm.n_segments()),
            samples: Vec::with_capacity((span / config.sample_period).ceil() as usize + 1),
            integrator: &mut *integrator,
            out: Grid::new(t0, t_end, output_interval),
            next_out: 0,
        };
        let outcome = looped.run(&mut sys, law, &config, &mut y, t0, t_end);
        let stats = looped.integrator.stats();
        let Loop { mut trajectory, samples, .. } = looped;
        trajectory.set_stats(stats);
        let outcome = outcome.map_or_else(Outcome::Diverged, |()| Outcome::Completed);
        Ok(PlatformRun { trajectory, samples, outcome })
    }
}

struct Loop<'r, 'a> {
    trajectory: Trajectory,
    samples: Vec<ControllerSample>,
    integrator: &'r mut (dyn Integrator + 'a),
    out: Grid,
    next_out: usize,
}

impl Loop<'_, '_> {
    /// Records every output time `≤ t_limit` reached so far.
    fn emit_until(&mut self, sys: &LaggedPlant<'_>, t_limit: f64, buf: &mut [f64]) {
        let n2 = sys.n2();
        let t_now = self.integrator.t();
        while let Some(t) = self.out.time(self.next_out) {
            if t > t_limit || t > t_now {
                break;
            }
            if t == t_now {
                buf.copy_from_slice(self.integrator.y());
            } else {
                self.integrator.interpolate(t, buf);
            }
            self.trajectory.push(t, &buf[..n2], &buf[n2..2 * n2], sys.applied(buf));
            self.next_out += 1;
        }
    }

    fn run(
        &mut self,
        sys: &mut LaggedPlant<'_>,
        law: &mut dyn Controller,
        config: &PlatformConfig,
        y: &mut [f64],
        t0: f64,
        t_end: f64,
    ) -> Result<(), IntegrationError> {
        let n2 = sys.n2();
        let arm = sys.arm;
        let mut sensors = Measurement::new(n2, config.seed);
        let mut buf = vec![0.0; y.len()];
        let clock = SampleClock::new(t0, config.sample_period, t_end);
        let mut k = 0u64;
        loop {
            let t_sample = clock.instant(k);
            sensors.update(config, arm, &y[..n2], &y[n2..2 * n2]);
            law.torque(t_sample, &sensors.kappa, &sensors.rate, &mut sys.command);
            if let Some(limit) = config.torque_limit {
                for c in sys.command.iter_mut() {
                    *c = c.clamp(-limit, limit);
                }
            }
            self.samples.push(ControllerSample {
                t: t_sample,
                measured: sensors.kappa.clone(),
                rate_estimate: sensors.rate.clone(),
                command: sys.command.clone(),
            });
            // The command jumps at a sample: restart the integrator there.
            self.integrator.init(sys, t_sample, y)?;
            self.emit_until(sys, t_sample, &mut buf);
            k += 1;
            let t_next = clock.interval_end(k);
            while self.integrator.t() < t_next {
                let stop = if self.integrator.has_dense_output() {
                    t_next
                } else {
                    self.out.step_end(self.next_out, t_next, clock.eps)
                };
                self.integrator.step(sys, stop)?;
                self.emit_until(sys, clock.emit_limit(self.integrator.t(), t_next), &mut buf);
            }
            if t_next >= t_end {
                return Ok(());
            }
            y.copy_from_slice(self.integrator.y());
        }
    }
}

/// A standard normal variate by the Box–Muller transform (no extra dependency).
fn standard_normal(rng: &mut impl Rng) -> f64 {
    // u1 ∈ (0, 1] keeps the logarithm finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
