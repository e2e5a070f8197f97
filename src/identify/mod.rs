//! Identification of the per-segment coefficients of eq. (2) from a measured run, with a
//! simultaneous confidence box and an uncertainty bound for the rest
//! ([theory §11](crate::theory#11-identification)).
//!
//! # What is identified
//!
//! Divided by `I_p`, eq. (2) reads, per curvature component,
//!
//! ```text
//! κ̈ = p1·τ − p2·κ̇ − p3·κ + (2/(l·I_p))·h,    p1 = c*/I_p,  p2 = b/I_p,  p3 = EI*/I_p.
//! ```
//!
//! `p1, p2, p3` are identifiable from `κ` and `τ` alone, per segment (θ and q share them); a
//! linear part of `h` is absorbed into `p2` and `p3`. The five physical parameters are not:
//! one scale stays free. Given `I_p` and `l` ([`Known`]) the result also holds
//! `c* = p1·I_p`, `b = p2·I_p`, `EI* = p3·I_p` and, from eqs. (4)–(5),
//! `EI = 2l·EI*/(2 − l·c*)`, `c = 2c*·EI*/(2 − l·c*)`.
//!
//! # The estimator
//!
//! Each component's record is cut into windows of [`Options::window`] seconds, overlapping
//! by half. On a window `[a, a + W]` eq. (2) is multiplied by the modulating function
//! `φ(t) = u⁴(1 − u)⁴`, `u = (t − a)/W`, and integrated; `φ` and `φ̇` vanish at both ends,
//! so integrating by parts moves every derivative onto `φ`:
//!
//! ```text
//! ∫φ̈κ = p1·∫φτ + p2·∫φ̇κ − p3·∫φκ + ∫φ·(2/(l I_p))h.
//! ```
//!
//! One linear equation per window and component in `(p1, p2, p3)`, built from the measured
//! `κ` and the applied `τ` only: no numerical derivative of noisy, quantised data, and no
//! use of a rate estimate (a filtered difference lags, which biases). The integrals are
//! trapezoidal sums; because `φ`'s first derivatives vanish at the window ends the sums
//! converge as `O(Δt⁴)` on smooth data (Euler–Maclaurin), which is what makes noise-free
//! data give the exact coefficients. The torque, too, is integrated as linear between
//! samples. A torque that jumps (a PRBS applied without motor lag) is not: held between
//! samples, the trapezoid shifts it by half a sample, and between them it misses the
//! instant of the jump. The log says neither whether nor when the torque was held, so the
//! estimator does not guess: identify from the applied torque after the motor lag (the rig
//! logs it), or log well above the bit rate, or use the chirp.
//!
//! **Errors in variables.** Measurement noise enters the regressors `∫φ̇κ`, `∫φκ` as
//! well as the output. Integrating against the smooth `φ` is the "filter regressors and
//! output alike" remedy: the noise in a regressor is averaged over the whole window
//! (its variance shrinks with the number of samples per window), so the attenuation bias
//! of least squares, `∝ var(noise in x)/var(x)`, becomes negligible where a differentiator
//! would amplify it (`tests/it/identify.rs` measures both).
//!
//! **The box.** Per segment, ordinary least squares on the equations of both components.
//! Each coefficient's variance is the larger of two estimates: the sandwich
//! `(XᵀX)⁻¹ M (XᵀX)⁻¹`, with `M` summing `x_k ẽ_k (x_k ẽ_k)ᵀ` over leverage-corrected
//! residuals `ẽ_k = e_k/(1 − h_kk)` and the cross terms of adjacent windows (which share
//! half their samples, so their noise is correlated; windows two apart share none), robust
//! to heteroscedastic residuals and to the overlap; and the classical `σ²(XᵀX)⁻¹` inflated
//! by `1 + 2ρ1` for a positive lag-1 residual correlation `ρ1`, because the sandwich
//! under-estimates in samples of this size (the coverage study measured 92 % with the
//! sandwich alone). The box is Bonferroni over all `3N` coefficients: each half-width is
//! the Student-t quantile at `1 − (1 − C)/(6N)` with `n_eff − 3` degrees of freedom times
//! the coefficient's standard error. Assumptions, reported with every result: residuals
//! correlated at most between adjacent windows (checked by [`SegmentFit::residual_lag1_correlation`])
//! and a window sum close enough to normal for the t quantile (each equation averages
//! hundreds of samples).
//!
//! **The uncertainty bound.** [`Eta`] bounds what the fitted model leaves at each instant,
//! `Δh` in `(2/(l·I_p))Δh = κ̈ − p1·τ + p2·κ̇ + p3·κ`, at every sample `t` of every
//! component at least `W_r/2` from the run's ends.
//!
//! - *The pointwise residual.* A short kernel `g` of width `W_r`
//!   ([`Options::residual_window`]) centred on `t` forms, by the same integration by parts
//!   as the window equations,
//!   `r(t) = (∫g̈κ − p1∫gτ − p2∫ġκ + p3∫gκ)/∫g = ∫g·(κ̈ − p1τ + p2κ̇ + p3κ)/∫g`: the
//!   residual of eq. (2) with `κ̈`, `κ̇`, `κ` and `τ` all smoothed by `g` (a smoothing
//!   differentiator: `∫g̈κ/∫g` is the second derivative of the smoothed curvature). Because
//!   every term is smoothed alike, the model part cancels exactly at any frequency and
//!   `r(t)` is the smoothed `(2/(l·I_p))Δh` plus the measurement noise that passes `g̈`.
//!   `g = u⁶(1 − u)⁶·(1 − (68/3)(u − ½)²)` is a fourth-order kernel (it reproduces cubics in
//!   time), so `r(t)` equals `(2/(l·I_p))Δh(t)` up to `O(W_r⁴·d⁴Δh/dt⁴)`: the bound
//!   assumes that `Δh` varies little over `W_r` (the default 0.15 s passes content below
//!   4 Hz to within 0.5 %). The `u⁶` ends make the trapezoidal sums `O(Δt⁶)`, so exact
//!   data give a residual at rounding level.
//! - *What each sample must cover*, in units of `h` (times `l·I_p/2`): `|r(t)|` at the
//!   estimate; plus `Σ_c half_c·|x_c(t)|`, the most `r` changes over the box (it is linear
//!   in `(p1, p2, p3)`, so this is its largest value over the box's vertices), which makes
//!   the bound hold for every plant in the box, the true one included with confidence `C`;
//!   plus a noise allowance, `z·σ_κ·‖w‖`: `σ_κ` the curvature's noise level from its
//!   fourth differences (which a smooth signal barely reaches), `‖w‖` the norm of `r`'s
//!   weights on the curvature samples, and `z` the normal quantile at
//!   `1 − (1 − C)/(2n)` over all `n` samples, so that with probability `C` no sample's
//!   noise makes `r` understate `Δh` by more (reported as [`Eta::noise_floor`]).
//! - *The bound* is a [`ComponentSum`](crate::model::UncertaintyClass::ComponentSum) bound
//!   with a constant term, `|Δh| ≤ η0 + η1|e| + η2|ė|`, `e` the smoothed curvature minus
//!   the run's mean ([`Eta::centre`]) and `ė` the smoothed rate: the `(η0, η1, η2) ≥ 0`
//!   that cover every sample with the smallest mean over the samples (a three-variable
//!   linear programme, solved exactly). Minimising its value at the edge of the visited
//!   range instead would always return the constant `η0 = max`, `η1 = η2 = 0`, the loosest
//!   choice inside the range.
//!
//! The bound describes the states the data visited (`|e| ≤ e_max`, `|ė| ≤ ė_max`) and says
//! nothing outside them. The torque column is taken as exact. Measurement noise inflates
//! `η0` twice, through the noise in `r` and through the allowance. The allowance assumes
//! white noise, while the quantisation of a slowly moving angle is correlated; on the
//! default emulated rig with `h = 0` the largest `|r|` was 3.6 to 4.2 times its noise
//! level, inside the allowance's 4.7.
//! [`Scenario::identified`](crate::scenario::Scenario::identified) hands the bound to the
//! certificates: their class is about the target `κ_d`, so it writes `eta0` as the stacked
//! norm of `η0 + η1|κ_d − centre|` (`|κ − centre| ≤ |κ − κ_d| + |κ_d − centre|`), the
//! offset the loop certificate takes.
//!
//! # Data quality
//!
//! The estimator refuses ([`IdentifyError`]) rather than returns a meaningless box: a
//! constant torque column, too few samples per window or windows per run, and a
//! regressor matrix whose condition number (columns scaled to unit norm) exceeds
//! [`Options::max_condition`]. Each message says what to change in the experiment.
//! Every result reports the condition number and the effective sample count.
//!
//! The torque to use is the one the cable actually applies: the emulated rig's
//! trajectory logs the motor torque after the lag ([`platform`](crate::platform)), and
//! identifying against the commanded torque instead would fit the lag into `p1, p2, p3`.
//!
//! # JSON
//!
//! [`Identification`] serialises as `flexarm identify --json` prints it:
//! `confidence`, `window`, `estimates` (per segment `p1, p2, p3`, and with [`Known`]
//! values `inertia, length, input_gain, damping, effective_stiffness, stiffness,
//! elastic`), `box` (the same keys, each `[low, high]`), `condition_number` (the largest
//! over segments), `effective_sample_count` (the smallest), `segments` (per segment
//! [`SegmentFit`]) and `eta` ([`Eta`]: `class`, `eta0`, `eta1`, `eta2`, `units`, `centre`,
//! `e_max`, `de_max`, `noise_floor`, `residual_window`, `covers`).
//!
//! ```
//! use flexarm::identify::{self, Excitation, Excited, Options, Record};
//! use flexarm::prelude::*;
//! let arm = Arm::paper(1)?;
//! let law = PdFeedforward::linear(&arm, 20.0, 8.0, &[Vector2::new(0.2, -0.1)])?;
//! let chirp = Excitation::Chirp { amplitude: 2.0, band: [0.2, 5.0], sweep: 10.0, seed: 1 };
//! let mut experiment = Excited::new(law, chirp)?;
//! let run = Simulation::new(&arm, &NoH, &mut experiment)
//!     .integrator(ExplicitRk::dopri5(1e-10, 1e-12)?)
//!     .time_span(0.0, 10.0)
//!     .output_interval(2e-3)
//!     .run()?
//!     .completed()?;
//! let fit = identify::identify(&Record::from_trajectory(&run), &Options::default())?;
//! let p3 = arm.segments()[0].effective_stiffness() / arm.segments()[0].inertia_density();
//! assert!((fit.estimates[0].p3 - p3).abs() < 1e-6 * p3);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod excitation;
mod quantile;
mod residual;

pub use excitation::{Excitation, Excited};

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use serde::Serialize;

use crate::model::UncertaintyClass;
use crate::platform::ControllerSample;
use crate::trajectory::Trajectory;
use quantile::student_t_quantile;

/// Fewest samples a window may hold.
pub const MIN_SAMPLES_PER_WINDOW: usize = 16;

/// Fewest windows per component: with half overlap, a run of at least `3.5·W`.
pub const MIN_WINDOWS: usize = 6;

/// What the identification refuses, naming the column, row or segment, and what to change.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IdentifyError {
    /// A value is NaN or infinite.
    #[error("column {column}, row {row}: the value {value} is not finite; remove or repair that row")]
    NotFinite {
        /// The column's CSV name (`kappa_theta_1`, …).
        column: String,
        /// Row index, 0-based over the samples.
        row: usize,
        /// The value.
        value: f64,
    },
    /// Time does not strictly increase.
    #[error("column t, row {row}: time {t} does not increase past {previous}; the samples must be in time order")]
    NonMonotoneTime {
        /// Row index of the offending sample.
        row: usize,
        /// Its time.
        t: f64,
        /// The previous sample's time.
        previous: f64,
    },
    /// The columns have different lengths or the segment count does not fit.
    #[error("{0}")]
    Shape(String),
    /// The run is too short or too coarsely sampled for the window.
    #[error("{0}")]
    TooShort(String),
    /// A torque column never changes: nothing excites the model.
    #[error(
        "column {column}: the torque is constant ({value}); excite the arm with a time-varying torque (an [excitation] chirp or PRBS)"
    )]
    ConstantTorque {
        /// The column's CSV name.
        column: String,
        /// Its value.
        value: f64,
    },
    /// The regressors are nearly collinear.
    #[error(
        "segment[{segment}]: the regressor matrix has condition number {condition:.3e} > {threshold:.1e}: torque, curvature and rate are nearly collinear (as under plain feedback); add or enlarge an [excitation] chirp or PRBS, or record longer"
    )]
    IllConditioned {
        /// 0-based segment index.
        segment: usize,
        /// The condition number found.
        condition: f64,
        /// The threshold ([`Options::max_condition`]).
        threshold: f64,
    },
    /// An option is out of range.
    #[error("invalid option `{name}` = {value}: {reason}")]
    InvalidOption {
        /// Option name.
        name: String,
        /// Its value.
        value: f64,
        /// What it must satisfy.
        reason: String,
    },
}

/// The CSV name of a per-component column: `kind` is `kappa`, `dkappa` or `tau`, `j` the
/// flat component index (`2i` for θ of segment `i`, `2i + 1` for q), named 1-based as the
/// CSV writer does (`tau_q_2`).
pub fn column_name(kind: &str, j: usize) -> String {
    format!("{kind}_{}_{}", if j % 2 == 0 { "theta" } else { "q" }, j / 2 + 1)
}

/// A measured run: sample times and, per component (flat layout `[θ1, q1, θ2, …]`), the
/// columns of curvature, rate and applied torque. A `Record` that exists has finite
/// values and strictly increasing times.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    times: Vec<f64>,
    kappa: Vec<Vec<f64>>,
    dkappa: Vec<Vec<f64>>,
    tau: Vec<Vec<f64>>,
}

impl Record {
    /// A record from columns: `kappa[j][k]` is component `j` at sample `k`, likewise
    /// `dkappa` and `tau`. The rate column is checked but not used: the estimator and
    /// [`Eta`] form what they need from the curvature (a logged rate estimate lags).
    ///
    /// # Errors
    /// [`IdentifyError::Shape`] for mismatched columns or no segment,
    /// [`IdentifyError::NotFinite`] and [`IdentifyError::NonMonotoneTime`] naming the
    /// column and row.
    pub fn new(
        times: Vec<f64>,
        kappa: Vec<Vec<f64>>,
        dkappa: Vec<Vec<f64>>,
        tau: Vec<Vec<f64>>,
    ) -> Result<Self, IdentifyError> {
        let n2 = kappa.len();
        if n2 == 0 || n2 % 2 != 0 || dkappa.len() != n2 || tau.len() != n2 {
            return Err(IdentifyError::Shape(format!(
                "a record needs 2 columns per segment for each of kappa, dkappa and tau; got {}, {} and {}",
                kappa.len(),
                dkappa.len(),
                tau.len()
            )));
        }
        for (kind, columns) in [("kappa", &kappa), ("dkappa", &dkappa), ("tau", &tau)] {
            for (j, column) in columns.iter().enumerate() {
                if column.len() != times.len() {
                    return Err(IdentifyError::Shape(format!(
                        "column {} has {} rows, t has {}",
                        column_name(kind, j),
                        column.len(),
                        times.len()
                    )));
                }
                if let Some((row, &value)) = column.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                    return Err(IdentifyError::NotFinite { column: column_name(kind, j), row, value });
                }
            }
        }
        if let Some((row, &value)) = times.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(IdentifyError::NotFinite { column: "t".into(), row, value });
        }
        if let Some(k) = (1..times.len()).find(|&k| times[k] <= times[k - 1]) {
            return Err(IdentifyError::NonMonotoneTime { row: k, t: times[k], previous: times[k - 1] });
        }
        Ok(Record { times, kappa, dkappa, tau })
    }

    /// The true curvatures, rates and applied torques a simulation recorded.
    pub fn from_trajectory(trajectory: &Trajectory) -> Self {
        let n2 = 2 * trajectory.n_segments();
        let column = |offset: usize, torque: bool| -> Vec<Vec<f64>> {
            (0..n2)
                .map(|j| {
                    (0..trajectory.len())
                        .map(|k| if torque { trajectory.torques(k)[j] } else { trajectory.state(k)[offset + j] })
                        .collect()
                })
                .collect()
        };
        Record {
            times: trajectory.times().to_vec(),
            kappa: column(0, false),
            dkappa: column(n2, false),
            tau: column(0, true),
        }
    }

    /// What an experiment on the emulated rig logs: the measured curvature and rate
    /// estimate of every controller sample, and the torque the motors apply at that
    /// instant, read from `trajectory` (which must be recorded on the sample grid,
    /// `output_interval` = the rig's sample period).
    ///
    /// # Errors
    /// [`IdentifyError::Shape`] when a sample instant is not on the trajectory's grid.
    pub fn from_rig(trajectory: &Trajectory, samples: &[ControllerSample]) -> Result<Self, IdentifyError> {
        let n2 = 2 * trajectory.n_segments();
        let times = trajectory.times();
        let mut rows = Vec::with_capacity(samples.len());
        let mut k = 0;
        for s in samples {
            while k < times.len() && times[k] < s.t - 1e-9 {
                k += 1;
            }
            match times.get(k) {
                Some(&t) if (t - s.t).abs() <= 1e-9 => rows.push((s, k)),
                _ => {
                    return Err(IdentifyError::Shape(format!(
                        "the controller sample at t = {} is not on the trajectory's output grid",
                        s.t
                    )));
                }
            }
        }
        let pick = |f: &dyn Fn(&ControllerSample, usize, usize) -> f64| -> Vec<Vec<f64>> {
            (0..n2).map(|j| rows.iter().map(|&(s, k)| f(s, k, j)).collect()).collect()
        };
        Record::new(
            rows.iter().map(|(s, _)| s.t).collect(),
            pick(&|s, _, j| s.measured[j]),
            pick(&|s, _, j| s.rate_estimate[j]),
            pick(&|_, k, j| trajectory.torques(k)[j]),
        )
    }

    /// Number of segments.
    pub fn n_segments(&self) -> usize {
        self.kappa.len() / 2
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// `true` without samples.
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// The sample times.
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// Column `j` (flat component index) of curvature (`kind` 0), rate (1) or torque (2).
    ///
    /// # Panics
    /// If `kind > 2` or `j ≥ 2N`.
    pub fn column(&self, kind: usize, j: usize) -> &[f64] {
        [&self.kappa, &self.dkappa, &self.tau][kind][j].as_slice()
    }
}

/// `I_p` and `l` of one segment, measured by the user: they pin the free scale, so the
/// physical parameters and `η` in units of `h` can be reported.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Known {
    /// `I_p`, > 0.
    pub inertia: f64,
    /// `l`, m, > 0.
    pub length: f64,
}

/// How to identify.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Confidence level `C` of the simultaneous box, in `(0, 1)`. Default 0.95.
    pub confidence: f64,
    /// Window length `W` of the modulating function, s. Default 0.25 s: about half a period of
    /// the default plant's modes (so each equation sees inertia, damping and stiffness),
    /// over a hundred samples at 500 Hz to average sensor noise, and enough windows in a
    /// 10 s run (78 per component) for the covariance estimate.
    pub window: f64,
    /// Largest accepted condition number of the column-scaled regressor matrix. Default 10⁴.
    pub max_condition: f64,
    /// Width `W_r` of the kernel that forms the pointwise residual for [`Eta`], s. Default
    /// 0.15 s: the fourth-order kernel then passes the residual's content below 4 Hz to
    /// within 0.5 % and at 6 Hz (the top of a typical chirp) to within 2.2 %, while its
    /// noise gain on the curvature, `σ_r/σ_κ`, is about 990 1/s² at 500 Hz (1/s² per 1/m;
    /// it grows as `W_r^(−5/2)`).
    pub residual_window: f64,
    /// `I_p` and `l` per segment (one entry for all, or one per segment); empty: only
    /// `p1, p2, p3`.
    pub known: Vec<Known>,
}

impl Default for Options {
    fn default() -> Self {
        Options { confidence: 0.95, window: 0.25, max_condition: 1e4, residual_window: 0.15, known: Vec::new() }
    }
}

/// The estimates of one segment: `p1, p2, p3` and, with [`Known`] values, the physical
/// parameters (`input_gain` is `c*`, `effective_stiffness` is `EI*`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    /// `c*/I_p`.
    pub p1: f64,
    /// `b/I_p`.
    pub p2: f64,
    /// `EI*/I_p`.
    pub p3: f64,
    /// The physical parameters, when `I_p` and `l` are known.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub physical: Option<Physical<f64>>,
}

/// The simultaneous box of one segment: `[low, high]` per coefficient of [`Estimate`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EstimateBox {
    /// `p1`.
    pub p1: [f64; 2],
    /// `p2`.
    pub p2: [f64; 2],
    /// `p3`.
    pub p3: [f64; 2],
    /// The physical parameters' intervals (the images of the `p` box; `inertia` and
    /// `length` are the known values).
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub physical: Option<Physical<[f64; 2]>>,
}

/// The physical parameters of a segment, as values or intervals.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Physical<T> {
    /// `I_p` (given).
    pub inertia: T,
    /// `l` (given).
    pub length: T,
    /// `c* = p1·I_p`.
    pub input_gain: T,
    /// `b = p2·I_p`.
    pub damping: T,
    /// `EI* = p3·I_p`.
    pub effective_stiffness: T,
    /// `EI = 2l·EI*/(2 − l·c*)`; not finite when `l·c* ≥ 2`.
    pub stiffness: T,
    /// `c = 2c*·EI*/(2 − l·c*)`; not finite when `l·c* ≥ 2`.
    pub elastic: T,
}

/// How well one segment's data determine its coefficients.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SegmentFit {
    /// Equations (windows × 2 components).
    pub equations: usize,
    /// Condition number of the column-scaled regressor matrix.
    pub condition_number: f64,
    /// Equations corrected for the correlation of adjacent residuals,
    /// `n·γ0/(γ0 + 2γ1)` (at most `n`).
    pub effective_sample_count: f64,
    /// Correlation of adjacent window residuals (`γ1/γ0`); the box assumes none beyond.
    pub residual_lag1_correlation: f64,
    /// Root-mean-square window residual (φ-weighted mean of the acceleration residual), 1/(m·s²).
    pub residual_rms: f64,
}

/// The uncertainty bound the fit leaves: `|Δh| ≤ η0 + η1|e| + η2|ė|` per component at every
/// sample of the run, with `e = κ − centre` (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Eta {
    /// Always [`UncertaintyClass::ComponentSum`].
    pub class: UncertaintyClass,
    /// `η0`, the constant term (it holds the differentiator's noise allowance).
    pub eta0: f64,
    /// `η1`, on `|e|`.
    pub eta1: f64,
    /// `η2`, on `|ė|`.
    pub eta2: f64,
    /// `h` when `I_p` and `l` are known; `acceleration` otherwise (the bound on
    /// `(2/(l I_p))Δh`).
    pub units: &'static str,
    /// Per component (flat layout `[θ1, q1, θ2, …]`), the curvature `e` is measured from: the
    /// run's mean (1/m).
    pub centre: Vec<f64>,
    /// The visited range the bound describes: largest `|e|` (1/m).
    pub e_max: f64,
    /// The visited range: largest `|ė|` (1/(m·s)).
    pub de_max: f64,
    /// The part of `η0` that allows for the differentiator's noise (the largest over the
    /// components), in `units`.
    pub noise_floor: f64,
    /// The width of the residual kernel, s ([`Options::residual_window`]).
    pub residual_window: f64,
    /// What the bound covers, in words.
    pub covers: &'static str,
}

/// What [`identify`] returns.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Identification {
    /// The box's confidence level.
    pub confidence: f64,
    /// The window length used, s.
    pub window: f64,
    /// Per segment.
    pub estimates: Vec<Estimate>,
    /// Per segment, simultaneous over all coefficients of all segments at `confidence`.
    #[serde(rename = "box")]
    pub bounds: Vec<EstimateBox>,
    /// The largest condition number over the segments.
    pub condition_number: f64,
    /// The smallest effective sample count over the segments.
    pub effective_sample_count: f64,
    /// Per segment.
    pub segments: Vec<SegmentFit>,
    /// The uncertainty bound.
    pub eta: Eta,
}

const COVERS: &str = "|dh| <= eta0 + eta1 |e| + eta2 |de| at every sample of the run, e about centre, for every plant in the box, up to the residual kernel's smoothing; the visited states only (|e| <= e_max, |de| <= de_max), nothing outside them";

/// The `∫φ = W·B(5, 5) = W/630` of the modulating function, which turns each window
/// equation into φ-weighted means (acceleration units).
const PHI_INTEGRAL_PER_WINDOW: f64 = 1.0 / 630.0;

/// `φ(u) = u⁴(1−u)⁴` and its first two derivatives in `u`.
fn modulating(u: f64) -> [f64; 3] {
    let v = 1.0 - u;
    let (u2, v2) = (u * u, v * v);
    [u2 * u2 * v2 * v2, 4.0 * u2 * u * v2 * v * (v - u), 4.0 * u2 * v2 * (3.0 * v2 - 8.0 * u * v + 3.0 * u2)]
}

/// One window equation per component: the rows `x = (∫φτ, ∫φ̇κ, −∫φκ)/∫φ` and output
/// `y = ∫φ̈κ/∫φ`, and the window's φ-weighted mean `|κ − κ̄|` is not needed: windows in
/// time order per component.
struct Equations {
    x: Vec<[f64; 3]>,
    y: Vec<f64>,
    /// Index of the component stream of each row (adjacent rows of one stream overlap).
    stream: Vec<usize>,
}

/// Windows as sample index ranges `[start, end]` (inclusive), `m` intervals each, hop `m/2`.
fn windows(n_samples: usize, m: usize) -> Vec<(usize, usize)> {
    let hop = (m / 2).max(1);
    (0..).map(|w| (w * hop, w * hop + m)).take_while(|&(_, end)| end < n_samples).collect()
}

fn equations(record: &Record, components: [usize; 2], spans: &[(usize, usize)]) -> Equations {
    let mut eq = Equations { x: Vec::new(), y: Vec::new(), stream: Vec::new() };
    for (stream, &j) in components.iter().enumerate() {
        for &(start, end) in spans {
            let w = record.times[end] - record.times[start];
            let norm = 1.0 / (w * PHI_INTEGRAL_PER_WINDOW);
            let [tau, dphi_kappa, kappa, ddphi_kappa] = window_integrals(record, j, start, end, modulating);
            eq.x.push([tau * norm, dphi_kappa * norm, -kappa * norm]);
            eq.y.push(ddphi_kappa * norm);
            eq.stream.push(stream);
        }
    }
    eq
}

/// The trapezoidal `∫wτ, ∫ẇκ, ∫wκ, ∫ẅκ` of component `j` over the samples
/// `start..=end`, for the weight `w(t) = weight(u)`, `u = (t − t_start)/W` (see
/// [`WindowWeights`]).
fn window_integrals(record: &Record, j: usize, start: usize, end: usize, weight: fn(f64) -> [f64; 3]) -> [f64; 4] {
    WindowWeights::new(&record.times, start, end, weight).integrals(record, j, start)
}

/// The trapezoidal weights of `∫w·f`, `∫ẇ·f` and `∫ẅ·f` (derivatives in time) on the samples
/// `start..=end`, for `w(t) = weight(u)`, `u = (t − t_start)/W`, whose `weight` returns `w`
/// and its first two derivatives in `u`. With `w` and `ẇ` zero at both ends the sums
/// converge as `O(Δt⁴)` on smooth data (module docs).
struct WindowWeights {
    /// `t_k − t_start` of each sample: windows of the same shape share their weights.
    offsets: Vec<f64>,
    w: Vec<f64>,
    dw: Vec<f64>,
    ddw: Vec<f64>,
}

impl WindowWeights {
    fn new(t: &[f64], start: usize, end: usize, weight: fn(f64) -> [f64; 3]) -> Self {
        let width = t[end] - t[start];
        let mut weights = WindowWeights { offsets: Vec::new(), w: Vec::new(), dw: Vec::new(), ddw: Vec::new() };
        for k in start..=end {
            let dt = 0.5 * (t[(k + 1).min(end)] - t[k.max(start + 1) - 1]);
            let [g, dg, ddg] = weight((t[k] - t[start]) / width);
            weights.offsets.push(t[k] - t[start]);
            weights.w.push(dt * g);
            weights.dw.push(dt * dg / width);
            weights.ddw.push(dt * ddg / (width * width));
        }
        weights
    }

    /// `true` when the samples from `start` sit at the same offsets (to `10⁻⁹` of the width).
    fn fits(&self, t: &[f64], start: usize) -> bool {
        let tolerance = 1e-9 * self.offsets.last().copied().unwrap_or(0.0);
        t.get(start..start + self.offsets.len())
            .is_some_and(|ts| ts.iter().zip(&self.offsets).all(|(tk, o)| (tk - ts[0] - o).abs() <= tolerance))
    }

    /// `∫wτ, ∫ẇκ, ∫wκ, ∫ẅκ` of component `j` for the window from `start`.
    fn integrals(&self, record: &Record, j: usize, start: usize) -> [f64; 4] {
        let range = start..start + self.w.len();
        let (kappa, tau) = (&record.kappa[j][range.clone()], &record.tau[j][range]);
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        [dot(&self.w, tau), dot(&self.dw, kappa), dot(&self.w, kappa), dot(&self.ddw, kappa)]
    }
}

/// One segment's least-squares fit.
struct Fit {
    theta: Vector3<f64>,
    covariance: Matrix3<f64>,
    fit: SegmentFit,
}

fn least_squares(eq: &Equations, segment: usize, max_condition: f64) -> Result<Fit, IdentifyError> {
    let n = eq.y.len();
    let x = DMatrix::from_fn(n, 3, |r, c| eq.x[r][c]);
    let y = DVector::from_column_slice(&eq.y);
    // Condition number of the column-scaled matrix: the collinearity, not the units.
    let scales: Vec<f64> = (0..3).map(|c| x.column(c).norm()).collect();
    let scaled = DMatrix::from_fn(n, 3, |r, c| if scales[c] > 0.0 { x[(r, c)] / scales[c] } else { 0.0 });
    let sv = scaled.singular_values();
    let condition = sv.max() / sv.min();
    if !condition.is_finite() || condition > max_condition {
        return Err(IdentifyError::IllConditioned { segment, condition, threshold: max_condition });
    }
    let svd = x.clone().svd(true, true);
    let theta = svd.solve(&y, 0.0).map_err(|e| IdentifyError::Shape(e.to_string()))?;
    let theta = Vector3::new(theta[0], theta[1], theta[2]);
    let residuals: Vec<f64> = (0..n).map(|r| eq.y[r] - Vector3::from(eq.x[r]).dot(&theta)).collect();
    let xtx = (x.transpose() * &x).fixed_view::<3, 3>(0, 0).into_owned();
    let bread =
        xtx.try_inverse().ok_or(IdentifyError::IllConditioned { segment, condition, threshold: max_condition })?;
    // The sandwich with leverage-corrected residuals `e_k/(1 − h_kk)` (the small-sample
    // correction of the heteroscedasticity-robust covariance) and the cross terms of
    // adjacent windows of one component.
    let g: Vec<Vector3<f64>> = (0..n)
        .map(|r| {
            let xr = Vector3::from(eq.x[r]);
            let leverage = xr.dot(&(bread * xr));
            xr * (residuals[r] / (1.0 - leverage).max(f64::EPSILON))
        })
        .collect();
    let mut meat = Matrix3::zeros();
    let (mut gamma0, mut gamma1) = (0.0, 0.0);
    for r in 0..n {
        meat += g[r] * g[r].transpose();
        gamma0 += residuals[r] * residuals[r];
        if r + 1 < n && eq.stream[r + 1] == eq.stream[r] {
            meat += g[r] * g[r + 1].transpose() + g[r + 1] * g[r].transpose();
            gamma1 += residuals[r] * residuals[r + 1];
        }
    }
    let dof = n as f64 - 3.0;
    let rho1 = if gamma0 > 0.0 { gamma1 / gamma0 } else { 0.0 };
    // The sandwich under-estimates in small samples; the classical `σ²(XᵀX)⁻¹`, inflated
    // by the residuals' lag-1 correlation when it is positive, is the floor of each variance.
    let sandwich = bread * meat * bread * (n as f64 / dof);
    let classical = bread * (gamma0 / dof) * (1.0 + 2.0 * rho1).max(1.0);
    let mut covariance = sandwich;
    for c in 0..3 {
        covariance[(c, c)] = sandwich[(c, c)].max(classical[(c, c)]);
    }
    let effective = if gamma0 > 0.0 { (n as f64 / (1.0 + 2.0 * rho1)).min(n as f64) } else { n as f64 };
    let fit = SegmentFit {
        equations: n,
        condition_number: condition,
        effective_sample_count: effective,
        residual_lag1_correlation: rho1,
        residual_rms: (gamma0 / n as f64).sqrt(),
    };
    Ok(Fit { theta, covariance, fit })
}

/// The physical parameters of `p` for a segment of known `I_p`, `l` (module docs).
fn physical(p: [f64; 3], known: Known) -> Physical<f64> {
    let Known { inertia, length } = known;
    let (input_gain, damping, effective_stiffness) = (p[0] * inertia, p[1] * inertia, p[2] * inertia);
    let denominator = 2.0 - length * input_gain;
    let (stiffness, elastic) = if denominator > 0.0 {
        (2.0 * length * effective_stiffness / denominator, 2.0 * input_gain * effective_stiffness / denominator)
    } else {
        (f64::NAN, f64::NAN)
    };
    Physical { inertia, length, input_gain, damping, effective_stiffness, stiffness, elastic }
}

/// The physical intervals of the box `lo..hi`: every map is monotone in each `p` on its
/// own (for `l·c* < 2`), so the extremes are at the corners of the `(p1, p3)` box.
fn physical_box(lo: [f64; 3], hi: [f64; 3], known: Known) -> Physical<[f64; 2]> {
    let corners: Vec<Physical<f64>> = [(lo[0], lo[2]), (lo[0], hi[2]), (hi[0], lo[2]), (hi[0], hi[2])]
        .iter()
        .map(|&(p1, p3)| physical([p1, lo[1], p3], known))
        .collect();
    let span = |f: fn(&Physical<f64>) -> f64| -> [f64; 2] {
        let values: Vec<f64> = corners.iter().map(f).collect();
        if values.iter().any(|v| !v.is_finite()) {
            return [f64::NAN, f64::NAN];
        }
        [values.iter().copied().fold(f64::INFINITY, f64::min), values.iter().copied().fold(f64::NEG_INFINITY, f64::max)]
    };
    Physical {
        inertia: [known.inertia; 2],
        length: [known.length; 2],
        input_gain: span(|p| p.input_gain),
        damping: [lo[1] * known.inertia, hi[1] * known.inertia],
        effective_stiffness: span(|p| p.effective_stiffness),
        stiffness: span(|p| p.stiffness),
        elastic: span(|p| p.elastic),
    }
}

fn check_options(options: &Options, n_segments: usize) -> Result<(), IdentifyError> {
    let invalid = |name: &str, value: f64, reason: &str| IdentifyError::InvalidOption {
        name: name.into(),
        value,
        reason: reason.into(),
    };
    if !(options.confidence > 0.0 && options.confidence < 1.0) {
        return Err(invalid("confidence", options.confidence, "must be in (0, 1)"));
    }
    if !(options.window.is_finite() && options.window > 0.0) {
        return Err(invalid("window", options.window, "must be finite and > 0 s"));
    }
    if !(options.residual_window.is_finite() && options.residual_window > 0.0) {
        return Err(invalid("residual_window", options.residual_window, "must be finite and > 0 s"));
    }
    if options.max_condition.is_nan() || options.max_condition < 1.0 {
        return Err(invalid("max_condition", options.max_condition, "must be >= 1"));
    }
    if !(options.known.is_empty() || options.known.len() == 1 || options.known.len() == n_segments) {
        return Err(invalid(
            "known",
            options.known.len() as f64,
            "give one inertia and length for all segments or one per segment",
        ));
    }
    for k in &options.known {
        if !(k.inertia.is_finite() && k.inertia > 0.0) {
            return Err(invalid("inertia", k.inertia, "must be finite and > 0"));
        }
        if !(k.length.is_finite() && k.length > 0.0) {
            return Err(invalid("length", k.length, "must be finite and > 0 m"));
        }
    }
    Ok(())
}

/// Identifies `p1, p2, p3` of every segment of `record` with a simultaneous box at
/// `options.confidence`, and the uncertainty bound of the residual (module docs).
///
/// # Errors
/// [`IdentifyError`]: bad options, a run too short or too coarse for the window, a constant
/// torque column, or an ill-conditioned regressor matrix, each naming what to change.
pub fn identify(record: &Record, options: &Options) -> Result<Identification, IdentifyError> {
    let n_segments = record.n_segments();
    check_options(options, n_segments)?;
    let n = record.len();
    if n < 2 {
        return Err(IdentifyError::TooShort(format!(
            "the run has {n} samples; record at least {}",
            4 * MIN_SAMPLES_PER_WINDOW
        )));
    }
    let duration = record.times[n - 1] - record.times[0];
    let dt = duration / (n - 1) as f64;
    let m = (options.window / dt).round() as usize;
    if m < MIN_SAMPLES_PER_WINDOW {
        return Err(IdentifyError::TooShort(format!(
            "a {} s window holds only {m} sample intervals (sampling every {dt:.3e} s); sample at least every {:.3e} s or lengthen the window",
            options.window,
            options.window / MIN_SAMPLES_PER_WINDOW as f64
        )));
    }
    let spans = windows(n, m);
    if spans.len() < MIN_WINDOWS {
        return Err(IdentifyError::TooShort(format!(
            "the run lasts {duration} s: {} windows of {} s, fewer than {MIN_WINDOWS}; record at least {} s",
            spans.len(),
            options.window,
            options.window * (MIN_WINDOWS as f64 + 1.0) / 2.0
        )));
    }
    // The residual kernel spans `2·half` intervals, centred on a sample.
    let kernel_half = (0.5 * options.residual_window / dt).round() as usize;
    if 2 * kernel_half >= n {
        return Err(IdentifyError::TooShort(format!(
            "the run lasts {duration} s, no longer than the {} s residual window; record longer or shorten the residual window",
            options.residual_window
        )));
    }
    if 2 * kernel_half < MIN_SAMPLES_PER_WINDOW {
        return Err(IdentifyError::TooShort(format!(
            "a {} s residual window holds only {} sample intervals (sampling every {dt:.3e} s); sample at least every {:.3e} s or lengthen the residual window",
            options.residual_window,
            2 * kernel_half,
            options.residual_window / MIN_SAMPLES_PER_WINDOW as f64
        )));
    }
    for (j, tau) in record.tau.iter().enumerate() {
        let (lo, hi) = tau.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        if hi - lo <= 1e-12 * hi.abs().max(lo.abs()).max(1.0) {
            return Err(IdentifyError::ConstantTorque { column: column_name("tau", j), value: lo });
        }
    }
    let fits: Vec<Fit> = (0..n_segments)
        .map(|i| least_squares(&equations(record, [2 * i, 2 * i + 1], &spans), i, options.max_condition))
        .collect::<Result<_, _>>()?;
    let coefficients = 3 * n_segments;
    let tail = (1.0 - options.confidence) / (2.0 * coefficients as f64);
    let known = |i: usize| options.known.get(i).or(options.known.first()).copied();
    let (mut estimates, mut bounds, mut models) = (Vec::new(), Vec::new(), Vec::new());
    for (i, f) in fits.iter().enumerate() {
        let dof = (f.fit.effective_sample_count - 3.0).max(1.0);
        let quantile = student_t_quantile(1.0 - tail, dof);
        let p = [f.theta[0], f.theta[1], f.theta[2]];
        let half: [f64; 3] = std::array::from_fn(|c| quantile * f.covariance[(c, c)].max(0.0).sqrt());
        let lo: [f64; 3] = std::array::from_fn(|c| p[c] - half[c]);
        let hi: [f64; 3] = std::array::from_fn(|c| p[c] + half[c]);
        estimates.push(Estimate { p1: p[0], p2: p[1], p3: p[2], physical: known(i).map(|k| physical(p, k)) });
        bounds.push(EstimateBox {
            p1: [lo[0], hi[0]],
            p2: [lo[1], hi[1]],
            p3: [lo[2], hi[2]],
            physical: known(i).map(|k| physical_box(lo, hi, k)),
        });
        // The residual bound is in h units when l·I_p is known.
        let to_h = known(i).map_or(1.0, |k| 0.5 * k.length * k.inertia);
        models.push(residual::SegmentModel { p, half, to_h });
    }
    let units = if options.known.is_empty() { "acceleration" } else { "h" };
    let eta = residual::pointwise_bound(record, &models, kernel_half, options.confidence, units);
    let segments: Vec<SegmentFit> = fits.iter().map(|f| f.fit).collect();
    Ok(Identification {
        confidence: options.confidence,
        window: options.window,
        estimates,
        bounds,
        condition_number: segments.iter().map(|s| s.condition_number).fold(0.0, f64::max),
        effective_sample_count: segments.iter().map(|s| s.effective_sample_count).fold(f64::INFINITY, f64::min),
        segments,
        eta,
    })
}

#[cfg(test)]
mod tests {
    use super::modulating;
    use super::quantile::{normal_quantile, student_t_quantile};

    #[test]
    fn quantiles_match_printed_tables() {
        // Tables: z_0.975 = 1.959964, z_0.995 = 2.575829; t_0.975(10) = 2.228139, t_0.99(20) = 2.527977.
        assert!((normal_quantile(0.975) - 1.959964).abs() < 1e-6);
        assert!((normal_quantile(0.005) + 2.575829).abs() < 1e-6);
        assert!((student_t_quantile(0.975, 10.0) - 2.228139).abs() < 2e-3);
        assert!((student_t_quantile(0.99, 20.0) - 2.527977).abs() < 1e-3);
    }

    #[test]
    fn modulating_derivatives_match_finite_differences() {
        let h = 1e-5;
        for u in [0.1, 0.37, 0.5, 0.82] {
            let [p0, d0, dd0] = modulating(u);
            let [pp, dp, _] = modulating(u + h);
            let [pm, dm, _] = modulating(u - h);
            assert!(((pp - pm) / (2.0 * h) - d0).abs() < 1e-8);
            assert!(((dp - dm) / (2.0 * h) - dd0).abs() < 1e-6);
            assert!(p0 > 0.0);
        }
    }
}
