//! Validation and construction: a [`Scenario`] becomes an arm, an h-model, a controller
//! and an integrator, or an error naming the key that holds the bad value.

use nalgebra::Vector2;

use super::schema::{
    Feedforward, GainSpec, HSpec, IntegratorKind, IntegratorSpec, Law, MAX_FIXED_STEPS, MAX_SEGMENTS, Scenario, Signal,
};
use crate::control::{Controller, Gains, Pd, PdFeedforward, Sampled, Saturated};
use crate::error::{Error, require_positive};
use crate::identify::Excited;
use crate::integrate::{
    Block, ExplicitRk, Exponential, Integrator, OdeSolversDopri5, Sdirk4, SemiImplicitEuler, one_step_map,
};
use crate::model::{Arm, ArmState, Gravity, HModel, NoH, ParameterBox, Segment, SineViscous, UncertaintyBound};
use crate::observe::Observer;
use crate::sim::{MAX_SAMPLES, Run, Simulation};
use crate::stability::loop_cert::FixedStep;
use crate::stability::{Certifier, LoopCertifier, LoopUncertainty, RobustCertificate, RobustCertifier};

/// A scenario input that is out of range: `key` is the file's key path
/// (`plant.inertia`, `segment[1].length`, `target.kappa[1][0]`; indices 0-based),
/// `message` says what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct ScenarioError {
    /// Key path in the scenario file.
    pub key: String,
    /// What is wrong, with the bad value.
    pub message: String,
}

impl ScenarioError {
    pub(crate) fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        ScenarioError { key: key.into(), message: message.into() }
    }

    /// A core error about the value read from `table` (`plant`, `controller`, ...). The
    /// core names the parameter as the scenario's table does, except where noted on
    /// [`plant_key`].
    fn in_table(table: &str, err: Error) -> Self {
        match err {
            Error::InvalidParameter { field, value, reason } => {
                ScenarioError::new(format!("{table}.{field}"), format!("{reason} (got {value})"))
            }
            other => ScenarioError::new(table, other.to_string()),
        }
    }

    /// A core error about the one value held by `key`.
    fn at(key: &str, err: Error) -> Self {
        match err {
            Error::InvalidParameter { value, reason, .. } => ScenarioError::new(key, format!("{reason} (got {value})")),
            other => ScenarioError::new(key, other.to_string()),
        }
    }
}

/// A [`Segment::new`] error about a `[plant]` or `[[segment]]` table, named by its key
/// there: [`SegmentParams`](crate::model::SegmentParams) reads `inertia_density` from the key `inertia` (its serde
/// name); the other four fields are their own keys.
fn plant_key(table: &str, err: Error) -> ScenarioError {
    match err {
        Error::InvalidParameter { field, value, reason } if field == "inertia_density" => {
            ScenarioError::new(format!("{table}.inertia"), format!("{reason} (got {value})"))
        }
        other => ScenarioError::in_table(table, other),
    }
}

/// Everything a run needs, validated and built from a [`Scenario`].
pub struct Prepared {
    /// The arm.
    pub arm: Arm,
    /// The plant's h.
    pub h: Box<dyn HModel>,
    /// The controller.
    pub controller: Box<dyn Controller>,
    /// The controller's gains `K1`, `K2` (`controller.k1`, `controller.k2`).
    pub gains: Gains,
    /// The integrator.
    pub integrator: Box<dyn Integrator>,
    /// What the integrator was built from (`[integrator]`).
    pub integrator_spec: IntegratorSpec,
    /// Initial state.
    pub initial: ArmState,
    /// Target `κ_d` per segment.
    pub target: Vec<Vector2<f64>>,
    /// The class bound the stability checks assume: `[uncertainty]`'s, or the h-model's own,
    /// times `scale`.
    pub uncertainty: UncertaintyBound,
    /// `[uncertainty]` as the loop certificate reads it (explicit bound, `eta0`, `scale`).
    pub loop_uncertainty: LoopUncertainty,
    /// The intervals of `[uncertainty]` on the plant parameters, when any is given.
    pub parameter_box: Option<ParameterBox>,
    /// End time.
    pub t_end: f64,
    /// Output spacing.
    pub output_dt: f64,
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prepared")
            .field("arm", &self.arm)
            .field("integrator", &self.integrator.name())
            .field("t_end", &self.t_end)
            .finish_non_exhaustive()
    }
}

impl Prepared {
    /// The idealised checks of the prepared gains on the arm under the effective class
    /// bound ([`Certifier`]).
    ///
    /// # Errors
    /// As [`Certifier::with_gains`].
    pub fn certifier(&self) -> Result<Certifier, Error> {
        Certifier::with_gains(&self.arm, &self.gains, self.uncertainty)
    }

    /// The certifier of the loop exactly as prepared: arm, h-model, controller,
    /// `[uncertainty]` and the initial state ([`LoopCertifier`]).
    ///
    /// # Errors
    /// As [`LoopCertifier::new`].
    pub fn loop_certifier(&self) -> Result<LoopCertifier<'_>, Error> {
        let certifier = LoopCertifier::new(&self.arm, &*self.h, &*self.controller, self.loop_uncertainty)?
            .initial_state(self.initial.clone())?;
        Ok(match self.fixed_step() {
            Some(step) => certifier.fixed_step(step),
            None => certifier,
        })
    }

    /// The configured fixed step for the certificates' check
    /// ([`LoopCertifier::fixed_step`]), `None` for an adaptive method: a fresh integrator
    /// of the configured kind measures its own one-step map.
    fn fixed_step(&self) -> Option<FixedStep> {
        let spec = self.integrator_spec;
        if !spec.method.is_fixed_step() {
            return None;
        }
        let step_map = move |m: &Block, h: f64| integrator_of(spec).ok().and_then(|mut i| one_step_map(&mut *i, m, h));
        let method = self.integrator.name().to_owned();
        Some(FixedStep { method, dt: spec.dt, step_map: Box::new(step_map) })
    }

    /// The certifier of the loop as prepared over its parameter box (an exact box, one
    /// cell, when the scenario gives no intervals) ([`RobustCertifier`]).
    ///
    /// # Errors
    /// As [`RobustCertifier::new`].
    pub fn robust_certifier(&self) -> Result<RobustCertifier<'_>, Error> {
        let plants = self.parameter_box.unwrap_or_default();
        let certifier = RobustCertifier::new(&self.arm, &*self.h, &*self.controller, self.loop_uncertainty, plants)?
            .initial_state(self.initial.clone())?;
        Ok(match self.fixed_step() {
            Some(step) => certifier.fixed_step(step),
            None => certifier,
        })
    }

    /// The robust certificate over the scenario's parameter box when it has intervals
    /// (`None` when every parameter is exact): what `certify` reports as `robust`.
    ///
    /// # Errors
    /// As [`RobustCertifier::new`] and [`RobustCertifier::certify`].
    pub fn robust_certificate(&self) -> Result<Option<RobustCertificate>, Error> {
        if self.parameter_box.is_none() {
            return Ok(None);
        }
        self.robust_certifier()?.certify().map(Some)
    }

    /// The robust certificate as `certify --rate` asks for it: with `Some(rate)`, whether
    /// the parameter box (one plant when every parameter is exact) certifies that V-rate
    /// ([`RobustCertifier::required_rate`]); with `None`, [`Prepared::robust_certificate`].
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `rate` unless it is finite and > 0; otherwise as
    /// [`Prepared::robust_certificate`].
    pub fn robust_certificate_for(&self, rate: Option<f64>) -> Result<Option<RobustCertificate>, Error> {
        match rate {
            None => self.robust_certificate(),
            Some(r) => {
                require_positive("rate", r)?;
                self.robust_certifier()?.required_rate(r).certify().map(Some)
            }
        }
    }

    /// Runs the prepared scenario.
    ///
    /// # Errors
    /// [`ScenarioError`] for an input only the run can refuse. A run that fails part-way
    /// is not an error: see [`Run::outcome`].
    pub fn run(self) -> Result<Run, ScenarioError> {
        self.run_observed(&mut [])
    }

    /// Runs the prepared scenario, streaming its samples to `observers`, any of which may
    /// stop it ([`Observer::on_step`]).
    ///
    /// # Errors
    /// As [`Prepared::run`].
    pub fn run_observed(mut self, observers: &mut [&mut dyn Observer]) -> Result<Run, ScenarioError> {
        let mut sim = Simulation::new(&self.arm, &*self.h, &mut *self.controller)
            .boxed_integrator(self.integrator)
            .time_span(0.0, self.t_end)
            .output_interval(self.output_dt)
            .initial_state(self.initial);
        for o in observers.iter_mut() {
            sim = sim.observe(&mut **o);
        }
        sim.run()
            // `prepare` checks every value the simulation checks, so this names the run as
            // a whole only if the two ever disagree.
            .map_err(|e| ScenarioError::new("t_end", e.to_string()))
    }
}

fn per_segment(key: &str, n: usize, rows: &[[f64; 2]]) -> Result<Vec<Vector2<f64>>, ScenarioError> {
    if rows.len() != n {
        return Err(ScenarioError::new(key, format!("has {} entries, expected {n} (one per segment)", rows.len())));
    }
    rows.iter()
        .enumerate()
        .map(|(i, r)| {
            for (c, v) in r.iter().enumerate() {
                if !v.is_finite() {
                    return Err(ScenarioError::new(format!("{key}[{i}][{c}]"), format!("must be finite (got {v})")));
                }
            }
            Ok(Vector2::new(r[0], r[1]))
        })
        .collect()
}

/// "gives more than 1e8 samples over t_end = ..." for `key` when `t_end / period` is too many.
fn check_samples(key: &str, t_end: f64, period: f64) -> Result<(), ScenarioError> {
    if t_end / period > MAX_SAMPLES {
        return Err(ScenarioError::new(
            key,
            format!("gives more than {MAX_SAMPLES:e} samples over t_end = {t_end} (got {period})"),
        ));
    }
    Ok(())
}

impl Scenario {
    /// Validates every field and builds the run. Checks run in file order, so the first
    /// error reported is the first bad key.
    ///
    /// # Errors
    /// [`ScenarioError`] naming the key and the bad value.
    pub fn prepare(&self) -> Result<Prepared, ScenarioError> {
        let n = self.segments;
        if n == 0 || n > MAX_SEGMENTS {
            return Err(ScenarioError::new("segments", format!("must be between 1 and {MAX_SEGMENTS} (got {n})")));
        }
        if !(self.t_end.is_finite() && self.t_end > 0.0) {
            return Err(ScenarioError::new("t_end", format!("must be finite and > 0 (got {})", self.t_end)));
        }
        if !(self.output_dt.is_finite() && self.output_dt > 0.0) {
            return Err(ScenarioError::new("output_dt", format!("must be finite and > 0 (got {})", self.output_dt)));
        }
        check_samples("output_dt", self.t_end, self.output_dt)?;
        let arm = self.build_arm()?;
        let target = per_segment("target.kappa", n, &self.target.kappa)?;
        let initial = match &self.initial {
            None => ArmState::at_rest(n),
            Some(init) => {
                let zeros = vec![[0.0; 2]; n];
                let kappa = per_segment("initial.kappa", n, init.kappa.as_deref().unwrap_or(&zeros))?;
                let dkappa = per_segment("initial.dkappa", n, init.dkappa.as_deref().unwrap_or(&zeros))?;
                ArmState::new(&kappa, &dkappa).map_err(|e| ScenarioError::in_table("initial", e))?
            }
        };
        let h = self.build_h()?;
        let gains = self.gains()?;
        let controller = self.build_controller(&arm, &target, &*h, gains.clone())?;
        let u = self.uncertainty.unwrap_or_default();
        let explicit = match (u.class, u.eta1, u.eta2) {
            (None, None, None) => None,
            (Some(class), Some(eta1), Some(eta2)) => {
                Some(UncertaintyBound::new(class, eta1, eta2).map_err(|e| ScenarioError::in_table("uncertainty", e))?)
            }
            (class, eta1, _) => {
                let missing = if class.is_none() {
                    "class"
                } else if eta1.is_none() {
                    "eta1"
                } else {
                    "eta2"
                };
                return Err(ScenarioError::new(
                    format!("uncertainty.{missing}"),
                    "is missing: class, eta1 and eta2 go together (or leave all three out for the h-model's own bound)",
                ));
            }
        };
        let loop_uncertainty = LoopUncertainty::new(explicit, u.eta0.unwrap_or(0.0), u.scale.unwrap_or(1.0))
            .map_err(|e| ScenarioError::in_table("uncertainty", e))?;
        let uncertainty = loop_uncertainty.effective(h.bound(&arm)).0;
        let parameter_box = ParameterBox::new(u.inertia, u.damping, u.elastic, u.stiffness, u.length)
            .and_then(|b| b.check_nominal(&arm).map(|()| b))
            .map_err(|e| ScenarioError::in_table("uncertainty", e))?;
        if let Some(period) = self.controller.sample_period.filter(|p| *p > 0.0) {
            check_samples("controller.sample_period", self.t_end, period)?;
        }
        let integrator = self.build_integrator()?;
        Ok(Prepared {
            arm,
            h,
            controller,
            gains,
            integrator,
            integrator_spec: self.integrator,
            initial,
            target,
            uncertainty,
            loop_uncertainty,
            parameter_box: (!parameter_box.is_exact()).then_some(parameter_box),
            t_end: self.t_end,
            output_dt: self.output_dt,
        })
    }

    /// The controller [`prepare`](Scenario::prepare) builds, alone: what a Monte Carlo run
    /// designs on the nominal plant, without the rest of a second preparation.
    pub(crate) fn prepare_controller(&self) -> Result<Box<dyn Controller>, ScenarioError> {
        let arm = self.build_arm()?;
        let target = per_segment("target.kappa", self.segments, &self.target.kappa)?;
        self.build_controller(&arm, &target, &*self.build_h()?, self.gains()?)
    }

    /// The `[h]` table's model.
    fn build_h(&self) -> Result<Box<dyn HModel>, ScenarioError> {
        Ok(match self.h {
            HSpec::None => Box::new(NoH),
            HSpec::SineViscous { a, mu } => {
                Box::new(SineViscous::new(a, mu).map_err(|e| ScenarioError::in_table("h", e))?)
            }
            HSpec::Gravity { g } => Box::new(Gravity::new(g).map_err(|e| ScenarioError::in_table("h", e))?),
        })
    }

    /// The segments: `[plant]`, then each `[[segment]]` table over it.
    fn build_arm(&self) -> Result<Arm, ScenarioError> {
        let n = self.segments;
        if self.segment.len() > n {
            return Err(ScenarioError::new(
                "segment",
                format!("has {} tables, more than segments = {n} (one table per segment at most)", self.segment.len()),
            ));
        }
        let feedforward = self.controller.law == Law::PdFeedforward;
        let plant = Segment::new(self.plant).map_err(|e| plant_key("plant", e))?;
        check_actuated("plant", plant, feedforward)?;
        let mut segments = vec![plant; n];
        for (i, spec) in self.segment.iter().enumerate() {
            // A value this table does not set was checked with `[plant]` above.
            let table = format!("segment[{i}]");
            let segment = Segment::new(spec.apply(self.plant)).map_err(|e| plant_key(&table, e))?;
            check_actuated(if spec.elastic.is_some() { &table } else { "plant" }, segment, feedforward)?;
            segments[i] = segment;
        }
        Arm::new(segments).map_err(|e| ScenarioError::at("segments", e))
    }

    /// `controller.k1` and `controller.k2` as the law's gains: a number on every component,
    /// or exactly one `[θ, q]` row per segment, every entry finite and `≥ 0`.
    fn gains(&self) -> Result<Gains, ScenarioError> {
        let n = self.segments;
        let c = &self.controller;
        let mut rows = Vec::with_capacity(2);
        for (name, spec) in [("k1", &c.k1), ("k2", &c.k2)] {
            // The key is formatted only for an error (every Monte Carlo run passes here).
            let key = || format!("controller.{name}");
            let r = spec.rows(n);
            if r.len() != n {
                let what = format!("has {} rows, expected {n} (one [theta, q] row per segment)", r.len());
                return Err(ScenarioError::new(if r.len() > n { format!("{}[{n}]", key()) } else { key() }, what));
            }
            for (i, row) in r.iter().enumerate() {
                for (j, v) in row.iter().enumerate() {
                    if !(v.is_finite() && *v >= 0.0) {
                        let at = match spec {
                            GainSpec::Uniform(_) => key(),
                            GainSpec::Rows(_) => format!("{}[{i}][{j}]", key()),
                        };
                        return Err(ScenarioError::new(at, format!("must be finite and >= 0 (got {v})")));
                    }
                }
            }
            rows.push(r);
        }
        Gains::per_component(&rows[0], &rows[1]).map_err(|e| ScenarioError::in_table("controller", e))
    }

    fn build_controller(
        &self,
        arm: &Arm,
        target: &[Vector2<f64>],
        h: &dyn HModel,
        gains: Gains,
    ) -> Result<Box<dyn Controller>, ScenarioError> {
        let c = &self.controller;
        let core = |e| ScenarioError::in_table("controller", e);
        let law: Box<dyn Controller> = match (c.law, c.feedforward) {
            (Law::Pd, Some(_)) => {
                return Err(ScenarioError::new(
                    "controller.feedforward",
                    "is not used by law = \"pd\"; remove it or use law = \"pd-feedforward\"",
                ));
            }
            (Law::Pd, None) => Box::new(Pd::with_gains(gains, target).map_err(core)?),
            (Law::PdFeedforward, None | Some(Feedforward::Model)) => {
                Box::new(PdFeedforward::with_gains(arm, gains, target, h).map_err(core)?)
            }
            (Law::PdFeedforward, Some(Feedforward::Linear)) => {
                Box::new(PdFeedforward::with_gains(arm, gains, target, &NoH).map_err(core)?)
            }
        };
        // The test torque is the digital controller's output too: added before the torque
        // limit and the hold, as a rig generates it.
        let law: Box<dyn Controller> = match self.excitation {
            Some(spec) => {
                if spec.signal == Signal::Prbs && spec.sweep.is_some() {
                    return Err(ScenarioError::new(
                        "excitation.sweep",
                        "is used by signal = \"chirp\" only; remove it (a PRBS's bit rate is 2 band[1])",
                    ));
                }
                let excitation = spec.excitation(self.t_end);
                let excited = Excited::new(law, excitation).map_err(|e| ScenarioError::in_table("excitation", e))?;
                if let Some(bit) = excitation.bit_period().filter(|_| c.sample_period.is_none()) {
                    // The simulation restarts at every bit of a continuous law's PRBS.
                    if self.t_end / bit > MAX_SAMPLES {
                        return Err(ScenarioError::new(
                            "excitation.band",
                            format!(
                                "gives more than {MAX_SAMPLES:e} PRBS bits over t_end = {} (got {} Hz)",
                                self.t_end, spec.band[1]
                            ),
                        ));
                    }
                }
                Box::new(excited)
            }
            None => law,
        };
        let law: Box<dyn Controller> = match c.torque_limit {
            Some(limit) => {
                Box::new(Saturated::new(law, limit).map_err(|e| ScenarioError::at("controller.torque_limit", e))?)
            }
            None => law,
        };
        Ok(match c.sample_period {
            Some(period) => {
                Box::new(Sampled::new(law, period).map_err(|e| ScenarioError::at("controller.sample_period", e))?)
            }
            None => law,
        })
    }

    fn build_integrator(&self) -> Result<Box<dyn Integrator>, ScenarioError> {
        let s = self.integrator;
        if s.method.is_fixed_step() && s.dt.is_finite() && s.dt > 0.0 && self.t_end / s.dt > MAX_FIXED_STEPS {
            return Err(ScenarioError::new(
                "integrator.dt",
                format!("gives more than {MAX_FIXED_STEPS:e} steps over t_end = {} (got {})", self.t_end, s.dt),
            ));
        }
        integrator_of(s)
    }

    /// Validates and runs the scenario.
    ///
    /// # Errors
    /// [`ScenarioError`] for a bad input. A run that fails part-way is not an error: see
    /// [`Run::outcome`].
    pub fn run(&self) -> Result<Run, ScenarioError> {
        self.prepare()?.run()
    }
}

/// The integrator `spec` names, with its tolerances or step.
fn integrator_of(s: IntegratorSpec) -> Result<Box<dyn Integrator>, ScenarioError> {
    let core = |e| ScenarioError::in_table("integrator", e);
    Ok(match s.method {
        IntegratorKind::Dopri5 => Box::new(ExplicitRk::dopri5(s.rtol, s.atol).map_err(core)?),
        IntegratorKind::Dop853 => Box::new(ExplicitRk::dop853(s.rtol, s.atol).map_err(core)?),
        IntegratorKind::Rk4 => Box::new(ExplicitRk::rk4(s.dt).map_err(core)?),
        IntegratorKind::Dopri5Fixed => Box::new(ExplicitRk::dopri5_fixed(s.dt).map_err(core)?),
        IntegratorKind::Dop853Fixed => Box::new(ExplicitRk::dop853_fixed(s.dt).map_err(core)?),
        IntegratorKind::SemiImplicitEuler => Box::new(SemiImplicitEuler::new(s.dt).map_err(core)?),
        IntegratorKind::Sdirk4 => Box::new(Sdirk4::new(s.rtol, s.atol).map_err(core)?),
        IntegratorKind::Sdirk4Fixed => Box::new(Sdirk4::fixed(s.dt).map_err(core)?),
        IntegratorKind::AdapterDopri5 => Box::new(OdeSolversDopri5::new(s.rtol, s.atol).map_err(core)?),
        IntegratorKind::Exponential => Box::new(Exponential::new(s.rtol, s.atol).map_err(core)?),
    })
}

/// With `law = "pd-feedforward"`, a segment must be actuated (`c* > 0`): found by the
/// controller, but the culprit is the plant's `elastic` in `table`, so it is named here.
fn check_actuated(table: &str, segment: Segment, feedforward: bool) -> Result<(), ScenarioError> {
    if feedforward && segment.input_gain() == 0.0 {
        return Err(ScenarioError::new(
            format!("{table}.elastic"),
            format!(
                "gives c* = 0: the segment cannot be actuated, so law = \"pd-feedforward\" has no torque \
                 to hold the target; use elastic > 0 (got {})",
                segment.elastic()
            ),
        ));
    }
    Ok(())
}
