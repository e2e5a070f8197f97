//! Every bad input gets a typed error naming the field and value; a failing run keeps its
//! samples and says when it failed.

use flexarm::integrate::StepControl;
use flexarm::prelude::*;
use flexarm::{FailureKind, IntegrationError, Run};

fn field_of(err: Error) -> String {
    match err {
        Error::InvalidParameter { field, .. } | Error::DimensionMismatch { field, .. } => field,
        other => panic!("expected a field error, got {other:?}"),
    }
}

#[test]
fn invalid_segment_parameters_name_the_field() {
    let base = SegmentParams::default();
    let cases: Vec<(SegmentParams, &str)> = vec![
        (SegmentParams { inertia_density: 0.0, ..base }, "inertia_density"),
        (SegmentParams { inertia_density: -1.0, ..base }, "inertia_density"),
        (SegmentParams { inertia_density: f64::NAN, ..base }, "inertia_density"),
        (SegmentParams { inertia_density: f64::INFINITY, ..base }, "inertia_density"),
        (SegmentParams { length: 0.0, ..base }, "length"),
        (SegmentParams { length: f64::NAN, ..base }, "length"),
        (SegmentParams { stiffness: -2.0, ..base }, "stiffness"),
        (SegmentParams { stiffness: f64::INFINITY, ..base }, "stiffness"),
        (SegmentParams { damping: -0.1, ..base }, "damping"),
        (SegmentParams { elastic: -0.8, ..base }, "elastic"),
        (SegmentParams { elastic: f64::NAN, ..base }, "elastic"),
    ];
    for (params, field) in cases {
        let err = Segment::new(params).unwrap_err();
        assert!(matches!(err, Error::InvalidParameter { .. }), "{err:?}");
        assert_eq!(field_of(err), field);
    }
    // Zero damping and zero elastic coefficient are physical.
    assert!(Segment::new(SegmentParams { damping: 0.0, elastic: 0.0, ..base }).is_ok());
}

#[test]
fn empty_arm_is_refused() {
    assert_eq!(Arm::new(vec![]).unwrap_err(), Error::NoSegments);
    assert_eq!(Arm::uniform(0, Segment::default()).unwrap_err(), Error::NoSegments);
    assert_eq!(Arm::paper(0).unwrap_err(), Error::NoSegments);
}

#[test]
fn bad_controller_inputs_are_refused() {
    let arm = Arm::paper(2).unwrap();
    let target = [Vector2::new(0.1, 0.2); 2];
    assert_eq!(field_of(Pd::new(-1.0, 8.0, &target).unwrap_err()), "k1");
    assert_eq!(field_of(Pd::new(20.0, -8.0, &target).unwrap_err()), "k2");
    assert_eq!(field_of(Pd::new(f64::NAN, 8.0, &target).unwrap_err()), "k1");
    assert_eq!(field_of(Pd::new(20.0, 8.0, &[Vector2::new(f64::NAN, 0.0)]).unwrap_err()), "target[0].theta");
    assert_eq!(field_of(Pd::new(20.0, 8.0, &[Vector2::new(0.0, f64::INFINITY)]).unwrap_err()), "target[0].q");
    assert_eq!(field_of(PdFeedforward::linear(&arm, 20.0, 8.0, &target[..1]).unwrap_err()), "target");
    assert_eq!(field_of(Saturated::new(Pd::new(1.0, 1.0, &target).unwrap(), 0.0).unwrap_err()), "limit");
    assert_eq!(field_of(Sampled::new(Pd::new(1.0, 1.0, &target).unwrap(), -0.01).unwrap_err()), "period");
    // c = 0: the segment cannot be actuated, so no feedforward exists.
    let dead = Arm::uniform(1, Segment::new(SegmentParams { elastic: 0.0, ..Default::default() }).unwrap()).unwrap();
    assert!(matches!(PdFeedforward::linear(&dead, 1.0, 1.0, &target[..1]), Err(Error::Unsupported(_))));
}

#[test]
fn bad_integrator_settings_are_refused() {
    for dt in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
        assert_eq!(field_of(ExplicitRk::rk4(dt).unwrap_err()), "dt");
        assert_eq!(field_of(ExplicitRk::dopri5_fixed(dt).unwrap_err()), "dt");
        assert_eq!(field_of(SemiImplicitEuler::new(dt).unwrap_err()), "dt");
        assert_eq!(field_of(Sdirk4::fixed(dt).unwrap_err()), "dt");
    }
    for tol in [0.0, -1e-6, f64::NAN] {
        assert_eq!(field_of(ExplicitRk::dopri5(tol, 1e-9).unwrap_err()), "rtol");
        assert_eq!(field_of(ExplicitRk::dopri5(1e-6, tol).unwrap_err()), "atol");
        assert_eq!(field_of(Sdirk4::new(tol, 1e-9).unwrap_err()), "rtol");
        assert_eq!(field_of(OdeSolversDopri5::new(1e-6, tol).unwrap_err()), "atol");
        assert_eq!(field_of(Tolerance::new(tol, 1e-9).unwrap_err()), "rtol");
    }
}

#[test]
fn bad_simulation_set_ups_are_refused() {
    let arm = Arm::paper(2).unwrap();
    let target = [Vector2::new(0.1, 0.2); 2];
    let mut pd = Pd::new(20.0, 8.0, &target).unwrap();
    let err = |f: &dyn Fn(Simulation<'_>) -> Simulation<'_>, pd: &mut Pd| {
        f(Simulation::new(&arm, &NoH, pd)).run().map(|_| ()).unwrap_err()
    };
    assert_eq!(field_of(err(&|s| s.time_span(1.0, 1.0), &mut pd)), "t_end");
    assert_eq!(field_of(err(&|s| s.time_span(1.0, 0.5), &mut pd)), "t_end");
    assert_eq!(field_of(err(&|s| s.time_span(0.0, f64::INFINITY), &mut pd)), "t_end");
    assert_eq!(field_of(err(&|s| s.time_span(f64::NAN, 1.0), &mut pd)), "t0");
    assert_eq!(field_of(err(&|s| s.output_interval(0.0), &mut pd)), "output_interval");
    assert_eq!(field_of(err(&|s| s.output_interval(-0.01), &mut pd)), "output_interval");
    assert_eq!(field_of(err(&|s| s.time_span(0.0, 1e9).output_interval(1e-3), &mut pd)), "output_interval");
    let three = ArmState::at_rest(3);
    assert!(matches!(
        err(&|s| s.initial_state(three.clone()), &mut pd),
        Error::DimensionMismatch { expected: 8, found: 12, .. }
    ));
    let nan = ArmState::from_vec(vec![0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    assert_eq!(field_of(err(&|s| s.initial_state(nan.clone()), &mut pd)), "initial[1]");
    // A controller built for three segments on a two-segment arm.
    let mut wrong = Pd::new(20.0, 8.0, &[Vector2::zeros(); 3]).unwrap();
    assert!(matches!(
        Simulation::new(&arm, &NoH, &mut wrong).run(),
        Err(Error::DimensionMismatch { expected: 2, found: 3, .. })
    ));
    // A digital controller sampled so fast the run could never finish.
    let mut fast = Sampled::new(Pd::new(20.0, 8.0, &target).unwrap(), 1e-300).unwrap();
    let e = Simulation::new(&arm, &NoH, &mut fast).run().map(|_| ()).unwrap_err();
    assert_eq!(field_of(e), "sample_period");
    // An initial state from mismatched lists.
    assert!(matches!(
        ArmState::new(&[Vector2::zeros(); 2], &[Vector2::zeros(); 1]),
        Err(Error::DimensionMismatch { .. })
    ));
    // Bad uncertainty constants.
    assert_eq!(field_of(UncertaintyBound::both(-1.0, 1.0).unwrap_err()), "eta1");
    assert_eq!(field_of(UncertaintyBound::sum(1.0, f64::NAN).unwrap_err()), "eta2");
}

/// `h = c κ³` per component: with c > 0 the curvature blows up in finite time.
struct Cubic(f64);

impl HModel for Cubic {
    fn accumulate(&self, _: &Arm, kappa: &[f64], _: &[f64], h: &mut [f64]) {
        for (hk, k) in h.iter_mut().zip(kappa) {
            *hk += self.0 * k * k * k;
        }
    }
    fn bound(&self, _: &Arm) -> UncertaintyBound {
        UncertaintyBound::sum(f64::MAX, 0.0).unwrap()
    }
}

#[test]
fn a_diverging_run_reports_its_time_and_keeps_the_samples() {
    let arm = Arm::paper(1).unwrap();
    let mut pd = Pd::new(0.0, 0.0, &[Vector2::zeros()]).unwrap();
    let start = ArmState::from_kappa(&[Vector2::new(1.0, 0.0)]).unwrap();
    for integ in [
        Box::new(ExplicitRk::dopri5(1e-8, 1e-10).unwrap()) as Box<dyn Integrator>,
        Box::new(ExplicitRk::rk4(1e-3).unwrap()),
        Box::new(Sdirk4::new(1e-6, 1e-9).unwrap()),
    ] {
        let name = integ.name().to_owned();
        let run = Simulation::new(&arm, &Cubic(50.0), &mut pd)
            .boxed_integrator(integ)
            .time_span(0.0, 10.0)
            .initial_state(start.clone())
            .run()
            .unwrap();
        let Outcome::Diverged(IntegrationError { t, kind }) = run.outcome else {
            panic!("{name}: expected Diverged, got {:?}", run.outcome)
        };
        let trajectory = run.trajectory;
        assert!(
            matches!(kind, FailureKind::NonFiniteState | FailureKind::StepSizeUnderflow { .. }),
            "{name}: {kind:?}"
        );
        // The blow-up time of κ̈ ≈ (2/l)(50/I_p) κ³ from κ = 1 is well under a second.
        assert!(t > 0.0 && t < 1.0, "{name}: failed at t = {t}");
        assert!(!trajectory.is_empty(), "{name}: samples before the failure must be kept");
        let last = *trajectory.times().last().unwrap();
        assert!(last <= t, "{name}: sample at {last} after the failure at {t}");
        assert!((trajectory.times()[1] - 0.01).abs() < 1e-15, "{name}");
    }
}

#[test]
fn a_run_that_exhausts_its_step_budget_says_so() {
    let arm = Arm::paper(2).unwrap();
    let target = [Vector2::new(0.1, 0.2); 2];
    let mut pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
    let mut control = StepControl::new(Tolerance::new(1e-10, 1e-12).unwrap());
    control.max_steps = 50;
    let Run { trajectory, outcome } = Simulation::new(&arm, &NoH, &mut pd)
        .integrator(ExplicitRk::adaptive(flexarm::integrate::Tableau::DOPRI5, control).unwrap())
        .run()
        .unwrap();
    let Outcome::Diverged(source) = outcome else { panic!("{outcome:?}") };
    assert_eq!(source.kind, FailureKind::StepLimit { max_steps: 50 });
    assert!(source.t > 0.0 && source.t < 10.0);
    assert!(trajectory.len() > 1 && *trajectory.times().last().unwrap() <= source.t);
}

#[test]
fn the_error_module_is_a_leaf_that_imports_nothing_of_the_crate() {
    let source = include_str!("../../src/error.rs");
    let code = source.lines().filter(|l| !l.trim_start().starts_with("//"));
    for line in code {
        assert!(!line.contains("crate::") && !line.contains("super::"), "error.rs depends on the crate: {line}");
    }
}
