//! Every integrator against the closed-form solution of the linear closed loop (h = 0):
//! observed orders, tolerance proportionality, exact evaluation counts, adapter agreement.

use crate::common::*;
use flexarm::integrate::{Exponential, Linearisation, OdeSystem, Stats, StepControl, Tableau};
use flexarm::prelude::*;
use flexarm::{ClosedLoop, FailureKind};

const K1: f64 = 5.0;
const K2: f64 = 1.0;

fn targets() -> Vec<Vector2<f64>> {
    vec![Vector2::new(-PI / 14.0, -PI / 24.0), Vector2::new(PI / 14.0, 0.3)]
}

fn initial() -> Vec<f64> {
    // Off target and moving, so every component is excited.
    vec![0.0, 0.1, -0.2, 0.0, 0.5, -0.3, 0.2, 0.4]
}

/// Error at `t_end = 2` of a fixed-step integrator built by `make(dt)`, for each `n` steps.
fn fixed_step_errors(make: &dyn Fn(f64) -> Box<dyn Integrator>, steps: &[usize]) -> (Vec<f64>, Vec<f64>) {
    let arm = smooth_arm();
    let target = targets();
    let pd = PdFeedforward::linear(&arm, K1, K2, &target).unwrap();
    let y0 = initial();
    let t_end = 2.0;
    let exact = linear_closed_loop_exact(&arm, K1, K2, &target, &y0, t_end);
    let mut hs = Vec::new();
    let mut errs = Vec::new();
    for &n in steps {
        let dt = t_end / n as f64;
        let mut sys = ClosedLoop::new(&arm, &NoH, &pd).unwrap();
        let mut integ = make(dt);
        let y = integrate_to(&mut *integ, &mut sys, 0.0, &y0, t_end);
        assert_eq!(integ.stats().accepted_steps, n as u64, "a fixed-step run takes exactly n steps");
        hs.push(dt);
        errs.push(max_diff(&y, &exact));
    }
    (hs, errs)
}

fn assert_order(name: &str, make: &dyn Fn(f64) -> Box<dyn Integrator>, steps: &[usize], order: f64) {
    let (hs, errs) = fixed_step_errors(make, steps);
    let p = observed_order(&hs, &errs);
    eprintln!("{name}: h = {hs:?}, errors = {errs:?}, observed order {p:.3}");
    assert!((p - order).abs() <= 0.3, "{name}: observed order {p:.3}, expected {order}");
}

#[test]
fn rk4_converges_with_order_four() {
    assert_order("rk4", &|dt| Box::new(ExplicitRk::rk4(dt).unwrap()), &[20, 40, 80, 160], 4.0);
}

#[test]
fn fixed_step_dormand_prince_converges_with_order_five() {
    assert_order("dopri5-fixed", &|dt| Box::new(ExplicitRk::dopri5_fixed(dt).unwrap()), &[10, 20, 40, 80], 5.0);
}

#[test]
fn fixed_step_dop853_converges_with_order_eight() {
    assert_order("dop853-fixed", &|dt| Box::new(ExplicitRk::dop853_fixed(dt).unwrap()), &[8, 10, 12, 16], 8.0);
}

#[test]
fn semi_implicit_euler_converges_with_order_one() {
    assert_order(
        "semi-implicit-euler",
        &|dt| Box::new(SemiImplicitEuler::new(dt).unwrap()),
        &[400, 800, 1600, 3200],
        1.0,
    );
}

#[test]
fn sdirk4_converges_with_order_four() {
    assert_order("sdirk4", &|dt| Box::new(Sdirk4::fixed(dt).unwrap()), &[20, 40, 80, 160], 4.0);
}

/// scipy's `test_integrate` idea: the error, scaled by `atol + rtol |y|`, stays bounded
/// as the tolerance changes, at every output sample (dense output included).
fn assert_error_proportional_to_tolerance(make: &dyn Fn(f64) -> Box<dyn Integrator>, output_interval: f64, bound: f64) {
    let arm = smooth_arm();
    let target = targets();
    let y0 = ArmState::from_vec(initial()).unwrap();
    for tol in [1e-4, 1e-6, 1e-8, 1e-10] {
        let mut pd = PdFeedforward::linear(&arm, K1, K2, &target).unwrap();
        let traj = Simulation::new(&arm, &NoH, &mut pd)
            .boxed_integrator(make(tol))
            .time_span(0.0, 5.0)
            .output_interval(output_interval)
            .initial_state(y0.clone())
            .run()
            .unwrap()
            .completed()
            .unwrap();
        let mut worst: f64 = 0.0;
        for (k, &t) in traj.times().iter().enumerate() {
            let exact = linear_closed_loop_exact(&arm, K1, K2, &target, y0.as_slice(), t);
            for (y, e) in traj.state(k).iter().zip(&exact) {
                worst = worst.max((y - e).abs() / (tol + tol * e.abs()));
            }
        }
        eprintln!("tol {tol:e}: worst scaled error {worst:.3e}");
        assert!(worst < bound, "tol {tol:e}: scaled error {worst} exceeds {bound}");
    }
}

#[test]
fn adaptive_dopri5_error_is_proportional_to_tolerance() {
    assert_error_proportional_to_tolerance(&|tol| Box::new(ExplicitRk::dopri5(tol, tol).unwrap()), 0.05, 10.0);
}

#[test]
fn adaptive_dop853_error_is_proportional_to_tolerance() {
    // No continuous extension: output times are step ends, so keep them sparse enough not
    // to dictate the step size.
    assert_error_proportional_to_tolerance(&|tol| Box::new(ExplicitRk::dop853(tol, tol).unwrap()), 1.0, 10.0);
}

#[test]
fn adaptive_sdirk4_error_is_proportional_to_tolerance() {
    assert_error_proportional_to_tolerance(&|tol| Box::new(Sdirk4::new(tol, tol).unwrap()), 0.05, 10.0);
}

#[test]
fn adapter_error_is_proportional_to_tolerance() {
    assert_error_proportional_to_tolerance(&|tol| Box::new(OdeSolversDopri5::new(tol, tol).unwrap()), 0.05, 10.0);
}

fn fig5_loop() -> (Arm, PdFeedforward) {
    let p = Fig5Bench::new(2).unwrap();
    (p.arm().clone(), p.controller().clone())
}

#[test]
fn dopri5_counts_six_evaluations_per_attempt_thanks_to_fsal() {
    let (arm, pd) = fig5_loop();
    let mut sys = Counting { inner: ClosedLoop::new(&arm, &NoH, &pd).unwrap(), calls: 0 };
    // A loose tolerance from rest forces some rejections in the initial transient.
    let mut integ = ExplicitRk::dopri5(1e-3, 1e-6).unwrap();
    integrate_to(&mut integ, &mut sys, 0.0, &[0.0; 8], 10.0);
    let s = integ.stats();
    assert!(s.rejected_steps > 0, "the test needs rejected steps: {s:?}");
    assert_eq!(s.rhs_evals, sys.calls, "stats must count every call");
    // f(t0, y0), one call for the automatic first step, then 6 per attempted step.
    assert_eq!(sys.calls, 2 + 6 * (s.accepted_steps + s.rejected_steps));
}

#[test]
fn dop853_counts_twelve_evaluations_per_attempt() {
    let (arm, pd) = fig5_loop();
    let mut sys = Counting { inner: ClosedLoop::new(&arm, &NoH, &pd).unwrap(), calls: 0 };
    let mut integ = ExplicitRk::dop853(1e-3, 1e-6).unwrap();
    integrate_to(&mut integ, &mut sys, 0.0, &[0.0; 8], 10.0);
    let s = integ.stats();
    assert_eq!(s.rhs_evals, sys.calls);
    assert_eq!(sys.calls, 2 + 12 * (s.accepted_steps + s.rejected_steps), "{s:?}");
}

#[test]
fn rk4_counts_four_evaluations_per_step() {
    let (arm, pd) = fig5_loop();
    let mut sys = Counting { inner: ClosedLoop::new(&arm, &NoH, &pd).unwrap(), calls: 0 };
    let mut integ = ExplicitRk::rk4(1e-2).unwrap();
    integrate_to(&mut integ, &mut sys, 0.0, &[0.0; 8], 1.0);
    assert_eq!(integ.stats().accepted_steps, 100);
    assert_eq!(sys.calls, 1 + 4 * 100);
    assert_eq!(integ.stats().rhs_evals, sys.calls);
}

#[test]
fn implicit_and_adapter_statistics_match_independent_counts() {
    let (arm, pd) = fig5_loop();
    for mut integ in [
        Box::new(Sdirk4::new(1e-6, 1e-9).unwrap()) as Box<dyn Integrator>,
        Box::new(OdeSolversDopri5::new(1e-6, 1e-9).unwrap()),
        Box::new(SemiImplicitEuler::new(1e-3).unwrap()),
    ] {
        let mut sys = Counting { inner: ClosedLoop::new(&arm, &NoH, &pd).unwrap(), calls: 0 };
        integrate_to(&mut *integ, &mut sys, 0.0, &[0.0; 8], 2.0);
        assert_eq!(integ.stats().rhs_evals, sys.calls, "{}", integ.name());
    }
}

#[test]
fn adapter_and_native_dopri5_agree_on_fig5_run() {
    let (arm, _) = fig5_loop();
    let target = [Vector2::new(-PI / 14.0, -PI / 24.0); 2];
    let run = |integ: Box<dyn Integrator>| {
        let mut pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
        Simulation::new(&arm, &NoH, &mut pd)
            .boxed_integrator(integ)
            .time_span(0.0, 10.0)
            .run()
            .unwrap()
            .completed()
            .unwrap()
    };
    let native = run(Box::new(ExplicitRk::dopri5(1e-11, 1e-13).unwrap()));
    let adapter = run(Box::new(OdeSolversDopri5::new(1e-11, 1e-13).unwrap()));
    assert_eq!(native.times(), adapter.times());
    let mut worst: f64 = 0.0;
    for k in 0..native.len() {
        worst = worst.max(max_diff(native.state(k), adapter.state(k)));
    }
    eprintln!("adapter vs native: worst difference {worst:e}");
    assert!(worst < 1e-8, "worst difference {worst:e}");
}

#[test]
fn long_run_of_the_paper_loop_is_not_aborted_by_a_stiffness_heuristic() {
    // 200 s of the Fig. 5 loop with a nonlinear h: ode_solvers' own stiffness test is
    // disabled by the adapter; the native integrators have none.
    let (arm, _) = fig5_loop();
    let target = Fig5Bench::target(2);
    let h = Fig5Bench::h();
    for integ in [
        Box::new(ExplicitRk::dopri5(1e-6, 1e-9).unwrap()) as Box<dyn Integrator>,
        Box::new(OdeSolversDopri5::new(1e-6, 1e-9).unwrap()),
    ] {
        let name = integ.name().to_owned();
        let mut pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
        let traj = Simulation::new(&arm, &h, &mut pd)
            .boxed_integrator(integ)
            .time_span(0.0, 200.0)
            .output_interval(1.0)
            .run()
            .and_then(flexarm::Run::completed)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(traj.times().last(), Some(&200.0), "{name}");
    }
}

#[test]
fn user_defined_tableau_runs_in_the_engine() {
    // Heun's method (order 2) as a user tableau, checked by its observed order.
    const HEUN: Tableau = Tableau {
        name: "heun",
        c: &[0.0, 1.0],
        a: &[&[], &[1.0]],
        b: &[0.5, 0.5],
        e: None,
        e3: None,
        dense: None,
        order: 2,
        error_order: 2,
        fsal: false,
    };
    assert_order("heun", &|dt| Box::new(ExplicitRk::fixed(HEUN, dt).unwrap()), &[100, 200, 400, 800], 2.0);
}

#[test]
fn inconsistent_tableau_is_rejected() {
    const BAD: Tableau = Tableau {
        name: "bad",
        c: &[0.0, 0.5],
        a: &[&[], &[1.0]],
        b: &[0.5, 0.5],
        e: None,
        e3: None,
        dense: None,
        order: 2,
        error_order: 2,
        fsal: false,
    };
    assert!(matches!(ExplicitRk::fixed(BAD, 0.1), Err(Error::Unsupported(_))));
    assert!(matches!(
        ExplicitRk::adaptive(Tableau::RK4, StepControl::new(Tolerance::new(1e-6, 1e-9).unwrap())),
        Err(Error::Unsupported(_))
    ));
}

#[test]
fn semi_implicit_euler_refuses_a_first_order_system() {
    struct Decay;
    impl OdeSystem for Decay {
        fn dim(&self) -> usize {
            1
        }
        fn rhs(&mut self, _t: f64, y: &[f64], dy: &mut [f64]) {
            dy[0] = -y[0];
        }
    }
    let mut integ = SemiImplicitEuler::new(0.1).unwrap();
    let err = integ.init(&mut Decay, 0.0, &[1.0]).unwrap_err();
    assert_eq!(err.kind, FailureKind::StructureMismatch);
}

#[test]
fn semi_implicit_euler_keeps_the_undamped_energy_bounded() {
    // Undamped, unforced arm: E = ½ I_p κ̇² + ½ EI* κ² is conserved; symplectic Euler keeps
    // its error bounded (O(h)) over 1000 periods instead of drifting.
    let seg = Segment::new(SegmentParams { inertia_density: 1.0, damping: 0.0, ..Default::default() }).unwrap();
    let arm = Arm::uniform(1, seg).unwrap();
    let pd = Pd::new(0.0, 0.0, &[Vector2::zeros()]).unwrap();
    let mut sys = ClosedLoop::new(&arm, &NoH, &pd).unwrap();
    let energy = |y: &[f64]| 0.5 * (y[2] * y[2] + y[3] * y[3]) + 0.5 * 3.8 * (y[0] * y[0] + y[1] * y[1]);
    let y0 = [0.1, -0.2, 0.0, 0.3];
    let period = 2.0 * PI / 3.8f64.sqrt();
    let mut integ = SemiImplicitEuler::new(period / 100.0).unwrap();
    let y = integrate_to(&mut integ, &mut sys, 0.0, &y0, 1000.0 * period);
    let drift = (energy(&y) - energy(&y0)).abs() / energy(&y0);
    assert!(drift < 0.05, "relative energy error after 1000 periods: {drift}");
}

/// Builds an adaptive integrator for a relative tolerance.
type MakeAdaptive = dyn Fn(f64) -> Box<dyn Integrator>;

/// Worst error over `t ∈ [0, 10]` (outputs every 0.05 s, mid-transient included) of the
/// nonlinear fig5-bench loop (h = `SineViscous`), scaled by `rtol·(1 + |y|)`, against a
/// second method (DOP853 at rtol 1e-13). Loose tolerances are where a Newton-based or
/// step-size bug shows: SDIRK4 once returned κ off by 1e3 at rtol 1e-3 while every step
/// passed its error test.
fn fig5_bench_scaled_error(make: &MakeAdaptive, rtol: f64) -> f64 {
    let (arm, _) = fig5_loop();
    let target = Fig5Bench::target(2);
    let h = Fig5Bench::h();
    let run = |integ: Box<dyn Integrator>| {
        let mut pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
        Simulation::new(&arm, &h, &mut pd)
            .boxed_integrator(integ)
            .time_span(0.0, 10.0)
            .output_interval(0.05)
            .run()
            .unwrap()
            .completed()
            .unwrap()
    };
    let reference = run(Box::new(ExplicitRk::dop853(1e-13, 1e-15).unwrap()));
    let traj = run(make(rtol));
    assert_eq!(traj.times(), reference.times());
    let mut worst: f64 = 0.0;
    for k in 0..traj.len() {
        for (y, r) in traj.state(k).iter().zip(reference.state(k)) {
            worst = worst.max((y - r).abs() / (rtol * (1.0 + r.abs())));
        }
    }
    worst
}

#[test]
fn every_adaptive_integrator_tracks_the_nonlinear_loop_at_loose_tolerances() {
    let makers: [(&str, &MakeAdaptive); 4] = [
        ("dopri5", &|tol| Box::new(ExplicitRk::dopri5(tol, tol * 1e-3).unwrap())),
        ("dop853", &|tol| Box::new(ExplicitRk::dop853(tol, tol * 1e-3).unwrap())),
        ("sdirk4", &|tol| Box::new(Sdirk4::new(tol, tol * 1e-3).unwrap())),
        ("adapter-dopri5", &|tol| Box::new(OdeSolversDopri5::new(tol, tol * 1e-3).unwrap())),
    ];
    for (name, make) in makers {
        for rtol in [1e-2, 1e-3, 1e-4, 1e-5, 1e-6] {
            let worst = fig5_bench_scaled_error(make, rtol);
            eprintln!("{name} rtol {rtol:e}: worst scaled error {worst:.3}");
            assert!(worst < 5.0, "{name} at rtol {rtol:e}: error {worst}·rtol·(1 + |y|)");
        }
    }
}

#[test]
fn sdirk4_solves_a_stiff_arm_in_far_fewer_steps_than_dopri5() {
    // I_p = 1e-5 with the paper's gains: per component ë + a1 ė + a0 e = 0 with
    // a1 = (b + c* k2)/I_p ≈ 4e5 and a0/a1 ≈ 50, eigenvalues ≈ −50 and −4e5. An explicit
    // method is held to h ≲ 3.3/4e5 by stability alone; the L-stable method follows the
    // slow mode. Reference: the closed form of the linear loop (h = 0).
    let seg = Segment::new(SegmentParams { inertia_density: 1e-5, ..Default::default() }).unwrap();
    let arm = Arm::uniform(2, seg).unwrap();
    let target = targets();
    let pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
    let y0 = [0.0, 0.1, -0.2, 0.0, 0.0, 0.0, 0.0, 0.0];
    let t_end = 0.2;
    let exact = linear_closed_loop_exact(&arm, 20.0, 8.0, &target, &y0, t_end);
    let run = |mut integ: Box<dyn Integrator>| {
        let mut sys = ClosedLoop::new(&arm, &NoH, &pd).unwrap();
        let y = integrate_to(&mut *integ, &mut sys, 0.0, &y0, t_end);
        (max_diff(&y[..4], &exact[..4]), integ.stats())
    };
    let (err_implicit, implicit) = run(Box::new(Sdirk4::new(1e-6, 1e-9).unwrap()));
    let (err_explicit, explicit) = run(Box::new(ExplicitRk::dopri5(1e-6, 1e-9).unwrap()));
    eprintln!("sdirk4: error {err_implicit:e}, {implicit:?}; dopri5: error {err_explicit:e}, {explicit:?}");
    assert!(err_implicit < 1e-5 && err_explicit < 1e-5, "curvature errors {err_implicit:e}, {err_explicit:e}");
    assert!(
        100 * implicit.accepted_steps < explicit.accepted_steps,
        "implicit {} steps, explicit {}",
        implicit.accepted_steps,
        explicit.accepted_steps
    );
}

#[test]
fn adapter_dense_output_is_right_at_negative_times() {
    // ode_solvers' continuous output model files breakpoints by |t|: before the time
    // shift, outputs at t < 0 were off by up to 1e4.
    let (arm, _) = fig5_loop();
    let target = [Vector2::new(-PI / 14.0, -PI / 24.0); 2];
    let run = |integ: Box<dyn Integrator>| {
        let mut pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
        Simulation::new(&arm, &NoH, &mut pd)
            .boxed_integrator(integ)
            .time_span(-1.0, 1.0)
            .output_interval(0.25)
            .run()
            .unwrap()
            .completed()
            .unwrap()
    };
    let native = run(Box::new(ExplicitRk::dopri5(1e-11, 1e-13).unwrap()));
    let adapter = run(Box::new(OdeSolversDopri5::new(1e-11, 1e-13).unwrap()));
    assert_eq!(native.times(), adapter.times());
    for k in 0..native.len() {
        let d = max_diff(native.state(k), adapter.state(k));
        assert!(d < 1e-8, "t = {}: difference {d:e}", native.times()[k]);
    }
}

#[test]
fn adapter_steps_end_exactly_at_t_stop_for_arbitrary_spans() {
    // Summing step sizes used to land one ulp short of t_stop in a few per mille of
    // spans; the next step then had size 0 and the run failed. Seeded spans of a
    // 1-segment loop, each run to its end through the simulation loop.
    use rand::{Rng, SeedableRng};
    let arm = Arm::paper(1).unwrap();
    let target = [Vector2::new(0.2, -0.1)];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut spans: Vec<(f64, f64)> = (0..3000)
        .map(|_| {
            let t0: f64 = rng.random_range(-1.0..1.0);
            (t0, t0 + rng.random_range(0.05..0.55))
        })
        .collect();
    spans.push((-0.3203199444390086, 0.041020281258675684)); // found by review
    for (t0, t1) in spans {
        let mut pd = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
        let traj = Simulation::new(&arm, &NoH, &mut pd)
            .integrator(OdeSolversDopri5::new(1e-3, 1e-6).unwrap())
            .time_span(t0, t1)
            .output_interval(1.0)
            .run()
            .and_then(flexarm::Run::completed)
            .unwrap_or_else(|e| panic!("span [{t0}, {t1}]: {e}"));
        assert_eq!(traj.times().last(), Some(&t1));
    }
}

#[test]
fn fixed_steps_too_small_to_move_time_fail_instead_of_looping() {
    // At t = 1e12 an ulp is 1.2e-4: rk4 with dt = 1e-5 would leave t unchanged for ever
    // while the state advanced.
    let (arm, pd) = fig5_loop();
    let mut sys = ClosedLoop::new(&arm, &NoH, &pd).unwrap();
    let mut integ = ExplicitRk::rk4(1e-5).unwrap();
    integ.init(&mut sys, 1e12, &[0.0; 8]).unwrap();
    let err = integ.step(&mut sys, 1e12 + 1.0).unwrap_err();
    assert!(matches!(err.kind, FailureKind::StepSizeUnderflow { .. }), "{err:?}");
    // Where dt does move t but rounds, the step taken is the one represented: time and
    // state stay consistent (t advanced by the sum of the steps actually integrated).
    let mut integ = ExplicitRk::rk4(1e-7).unwrap();
    integ.init(&mut sys, 1e9, &[0.0; 8]).unwrap();
    for _ in 0..1000 {
        integ.step(&mut sys, 1e9 + 1.0).unwrap();
    }
    let advanced = integ.t() - 1e9;
    let per_step = (1e9 + 1e-7) - 1e9;
    assert_eq!(advanced, 1000.0 * per_step);
}

#[test]
fn fixed_step_dop853_outputs_between_steps_are_as_accurate_as_its_steps() {
    // DOP853 has no continuous extension; cubic Hermite between fixed steps of 1e-2 was off
    // by 1e-4 against a step error of 1e-11. It now steps onto output times instead.
    // The paper's arm (I_p = 0.05) at k1 = 20, k2 = 8: a fast mode at ≈ −50 /s.
    let arm = Arm::paper(2).unwrap();
    let target = targets();
    let y0 = initial();
    let (k1, k2) = (20.0, 8.0);
    let mut pd = PdFeedforward::linear(&arm, k1, k2, &target).unwrap();
    let traj = Simulation::new(&arm, &NoH, &mut pd)
        .integrator(ExplicitRk::dop853_fixed(1e-2).unwrap())
        .time_span(0.0, 2.0)
        .output_interval(0.005)
        .initial_state(ArmState::from_vec(y0.clone()).unwrap())
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let mut worst: f64 = 0.0;
    for (k, &t) in traj.times().iter().enumerate() {
        worst = worst.max(max_diff(traj.state(k), &linear_closed_loop_exact(&arm, k1, k2, &target, &y0, t)));
    }
    assert!(worst < 1e-7, "worst error {worst:e}");
}

#[test]
fn native_dopri5_spends_no_more_work_than_an_independent_implementation() {
    // Same method, same tolerances, two implementations: the native step-size controller
    // must not waste attempts. A rounding in the step actually taken was once mistaken for
    // a cut at t_stop, so the step could not shrink: 26 rejections instead of 1 and 15%
    // more evaluations than ode_solvers on fig5-bench.
    let (arm, pd) = fig5_loop();
    let h = Fig5Bench::h();
    let mut evals = Vec::new();
    for mut integ in [
        Box::new(ExplicitRk::dopri5(1e-6, 1e-9).unwrap()) as Box<dyn Integrator>,
        Box::new(OdeSolversDopri5::new(1e-6, 1e-9).unwrap()),
    ] {
        let mut sys = ClosedLoop::new(&arm, &h, &pd).unwrap();
        integrate_to(&mut *integ, &mut sys, 0.0, &[0.0; 8], 10.0);
        eprintln!("{}: {:?}", integ.name(), integ.stats());
        evals.push(integ.stats().rhs_evals);
    }
    assert!(evals[0] as f64 <= 1.05 * evals[1] as f64, "native {} vs ode_solvers {} evaluations", evals[0], evals[1]);
}

/// The closed loop with only the open-loop plant as its linear part: the PD terms are then
/// part of the explicit remainder, so the exponential method's order shows on a problem
/// with a closed-form solution.
struct PlantOnlyLinearPart<'a> {
    inner: ClosedLoop<'a>,
    plant: Vec<flexarm::integrate::Block>,
}

impl OdeSystem for PlantOnlyLinearPart<'_> {
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn rhs(&mut self, t: f64, y: &[f64], dy: &mut [f64]) {
        self.inner.rhs(t, y, dy)
    }
    fn linear_part(&self) -> Option<&[flexarm::integrate::Block]> {
        Some(&self.plant)
    }
}

fn exponential_fixed(dt: f64) -> Exponential {
    Exponential::fixed(dt).unwrap().with_linearisation(Linearisation::Fixed)
}

#[test]
fn exponential_converges_with_order_four_when_the_pd_terms_are_explicit() {
    let arm = smooth_arm();
    let target = targets();
    let pd = PdFeedforward::linear(&arm, K1, K2, &target).unwrap();
    let y0 = initial();
    let t_end = 2.0;
    let exact = linear_closed_loop_exact(&arm, K1, K2, &target, &y0, t_end);
    let plant: Vec<_> = arm.segments().iter().flat_map(|s| [s.linear_block(0.0, 0.0); 2]).collect();
    let (mut hs, mut errs) = (Vec::new(), Vec::new());
    for n in [10usize, 20, 40, 80] {
        let dt = t_end / n as f64;
        let mut sys = PlantOnlyLinearPart { inner: ClosedLoop::new(&arm, &NoH, &pd).unwrap(), plant: plant.clone() };
        let mut integ = exponential_fixed(dt);
        let y = integrate_to(&mut integ, &mut sys, 0.0, &y0, t_end);
        assert_eq!(integ.stats().accepted_steps, n as u64);
        hs.push(dt);
        errs.push(max_diff(&y, &exact));
    }
    let p = observed_order(&hs, &errs);
    eprintln!("exponential, PD explicit: h = {hs:?}, errors = {errs:?}, observed order {p:.3}");
    assert!((p - 4.0).abs() <= 0.3, "observed order {p:.3}");
}

#[test]
fn exponential_is_exact_to_rounding_on_the_linear_loop_for_any_step() {
    // h = 0 and PD with feedforward: ẏ = L y + const with L the loop's own blocks, which
    // the method integrates exactly whatever the step, up to the stiff limit hλ ≈ −400.
    let arm = smooth_arm();
    let target = targets();
    let pd = PdFeedforward::linear(&arm, K1, K2, &target).unwrap();
    let y0 = initial();
    for (dt, t_end) in [(0.01, 0.5), (0.37, 3.7), (2.5, 10.0), (40.0, 80.0)] {
        for lin in [Linearisation::Fixed, Linearisation::EveryStep] {
            let exact = linear_closed_loop_exact(&arm, K1, K2, &target, &y0, t_end);
            let mut sys = ClosedLoop::new(&arm, &NoH, &pd).unwrap();
            let mut integ = Exponential::fixed(dt).unwrap().with_linearisation(lin);
            let y = integrate_to(&mut integ, &mut sys, 0.0, &y0, t_end);
            let scale = exact.iter().chain(&y0).fold(0.0f64, |m, v| m.max(v.abs()));
            let err = max_diff(&y, &exact);
            eprintln!("dt {dt} {lin:?}: error {err:e}");
            assert!(err <= 1e-13 * scale.max(1.0), "dt {dt} {lin:?}: error {err:e}");
        }
    }
}

/// The dense output between the steps, not only the steps: with steps of 2.5 s, every
/// 0.01 s output time (250 per step, reached one from the last, the grid's ulp-sized
/// spacing differences included) and times asked for out of order match the closed-form
/// solution to rounding.
#[test]
fn exponential_dense_output_is_exact_to_rounding_on_the_linear_loop_at_every_output_time() {
    let arm = smooth_arm();
    let target = targets();
    let pd = PdFeedforward::linear(&arm, K1, K2, &target).unwrap();
    let y0 = initial();
    let (dt, t_end, out_dt) = (2.5, 10.0, 0.01);
    for lin in [Linearisation::Fixed, Linearisation::EveryStep] {
        let mut sys = ClosedLoop::new(&arm, &NoH, &pd).unwrap();
        let mut integ = Exponential::fixed(dt).unwrap().with_linearisation(lin);
        integ.init(&mut sys, 0.0, &y0).unwrap();
        let mut y = vec![0.0; y0.len()];
        let mut worst = 0.0f64;
        let mut check = |integ: &Exponential, t: f64, y: &mut Vec<f64>| {
            integ.interpolate(t, y);
            worst = worst.max(max_diff(y, &linear_closed_loop_exact(&arm, K1, K2, &target, &y0, t)));
        };
        let mut k = 1usize;
        while integ.t() < t_end {
            integ.step(&mut sys, t_end).unwrap();
            while (k as f64) * out_dt < integ.t() {
                check(&integ, k as f64 * out_dt, &mut y);
                k += 1;
            }
        }
        assert_eq!(k, 1000);
        // Backwards within the last step, then forwards again.
        for t in [9.0, 8.0, 8.01, 7.6] {
            check(&integ, t, &mut y);
        }
        let scale = y0.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        eprintln!("{lin:?}: largest dense-output error {worst:e}");
        assert!(worst <= 1e-13 * scale, "{lin:?}: error {worst:e}");
    }
}

/// The exponential method after one fixed step of 2.5 s from `initial()` on the linear
/// loop (smooth arm, h = 0, PD with feedforward): its dense output covers `[0, 2.5]`.
fn one_linear_loop_step(lin: Linearisation) -> Exponential {
    let arm = smooth_arm();
    let pd = PdFeedforward::linear(&arm, K1, K2, &targets()).unwrap();
    let mut sys = ClosedLoop::new(&arm, &NoH, &pd).unwrap();
    let mut integ = Exponential::fixed(2.5).unwrap().with_linearisation(lin);
    integ.init(&mut sys, 0.0, &initial()).unwrap();
    integ.step(&mut sys, 2.5).unwrap();
    integ
}

/// Two output sequences that once broke the dense output's grid (found by review): a
/// spacing change that lands within rounding of the `10⁻⁸` grid tolerance, where the
/// re-anchored time was taken without its offset (7·10⁻¹⁰ off the closed form); and a
/// repeated time at a zero spacing, which a batch propagated and a single call restarted
/// from the step's start (1 ulp apart). Each must match the closed form to rounding, with
/// the same bits batched and one at a time.
#[test]
fn exponential_dense_output_keeps_offsets_and_bits_where_the_grid_restarts() {
    let arm = smooth_arm();
    let target = targets();
    let y0 = initial();
    let off_threshold = [
        0.16757493158583125,
        0.2355540417062991,
        0.30353315182676693,
        0.37151226194723475,
        0.4394913720677026,
        0.5074704821881705,
        0.5754495923086382,
        0.6434287031088972,
    ];
    let repeated = [0.5, 0.75, 1.0 - 1e-10, 1.0, 1.0];
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for lin in [Linearisation::Fixed, Linearisation::EveryStep] {
        for times in [&off_threshold[..], &repeated[..]] {
            // Two integrators in the same state: one asked for the times together, the
            // other one at a time.
            let (together, alone) = (one_linear_loop_step(lin), one_linear_loop_step(lin));
            let dim = y0.len();
            let mut batched = vec![0.0; times.len() * dim];
            together.interpolate_many(times, &mut batched);
            let mut one = vec![0.0; dim];
            for (&t, row) in times.iter().zip(batched.chunks_exact(dim)) {
                alone.interpolate(t, &mut one);
                assert_eq!(bits(row), bits(&one), "{lin:?}, t = {t}: batched and single differ");
                let exact = linear_closed_loop_exact(&arm, K1, K2, &target, &y0, t);
                let scale = exact.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                let err = max_diff(row, &exact);
                assert!(err <= 1e-13 * scale, "{lin:?}, t = {t}: error {err:e}");
            }
        }
    }
}

/// A query outside the last step breaks the contract and may give anything, but the
/// queries after it must not inherit it: found by review, a query at `t = −∞` left every
/// later in-order query NaN until one out of order restarted the dense output.
#[test]
fn exponential_dense_output_after_a_query_outside_the_step_is_that_of_a_fresh_one() {
    let y0 = initial();
    let stepped = || one_linear_loop_step(Linearisation::EveryStep);
    let times: Vec<f64> = (1..200).map(|k| k as f64 * 0.01).collect();
    let dim = y0.len();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let mut fresh = vec![0.0; times.len() * dim];
    stepped().interpolate_many(&times, &mut fresh);
    for outside in [f64::NEG_INFINITY, -1e300, -1.0, 1e300, f64::NAN] {
        let integ = stepped();
        let mut junk = vec![0.0; dim];
        integ.interpolate(outside, &mut junk);
        let mut after = vec![0.0; times.len() * dim];
        integ.interpolate_many(&times, &mut after);
        assert_eq!(bits(&after), bits(&fresh), "after a query at {outside}");
    }
}

#[test]
fn exponential_refuses_a_system_without_linear_part() {
    let arm = smooth_arm();
    let target = targets();
    let sat = Saturated::new(Pd::new(K1, K2, &target).unwrap(), 1.0).unwrap();
    let mut sys = ClosedLoop::new(&arm, &NoH, &sat).unwrap();
    let mut integ = Exponential::new(1e-6, 1e-9).unwrap();
    let err = integ.init(&mut sys, 0.0, &initial()).unwrap_err();
    assert_eq!(err.kind, FailureKind::NoLinearPart);
    assert!(err.to_string().contains("linear part"), "{err}");
}

/// Every output of `scenario` (prepared: its own controller and initial state) by
/// `integ`, against DOP853 at rtol 1e-13 (the reference is a second method): the largest
/// deviation of any state component, the final κ₁, and the work counters.
fn against_reference(scenario: &flexarm::scenario::Scenario, integ: Box<dyn Integrator>) -> (f64, Vector2<f64>, Stats) {
    let run = |integ: Box<dyn Integrator>| {
        let mut p = scenario.prepare().unwrap();
        Simulation::new(&p.arm, &*p.h, &mut *p.controller)
            .boxed_integrator(integ)
            .time_span(0.0, p.t_end)
            .output_interval(p.output_dt)
            .initial_state(p.initial)
            .run()
            .unwrap()
            .completed()
            .unwrap()
    };
    let reference = run(Box::new(ExplicitRk::dop853(1e-13, 1e-15).unwrap()));
    let traj = run(integ);
    assert_eq!(traj.times(), reference.times());
    let worst = (0..traj.len()).map(|k| max_diff(traj.state(k), reference.state(k))).fold(0.0, f64::max);
    (worst, traj.kappa(traj.len() - 1, 0), traj.stats())
}

/// [`against_reference`] on fig5-bench (0.01 s outputs to `Fig5Bench::T_END`).
fn fig5_bench_against_reference(integ: Box<dyn Integrator>) -> (f64, Vector2<f64>, Stats) {
    let scenario = flexarm::scenario::Scenario::built_in("fig5-bench").unwrap();
    assert_eq!((scenario.t_end, scenario.output_dt), (Fig5Bench::T_END, 0.01));
    against_reference(&scenario, integ)
}

#[test]
fn exponential_reaches_the_fig5_bench_reference_trajectory_to_1e_6_with_fewer_steps_than_dopri5() {
    let (worst, k, stats) = fig5_bench_against_reference(Box::new(Exponential::new(1e-6, 1e-9).unwrap()));
    let (dp_worst, _, dp) = fig5_bench_against_reference(Box::new(ExplicitRk::dopri5(1e-6, 1e-9).unwrap()));
    eprintln!("exponential: worst {worst:e}, final κ1 {k:?}, {stats:?}");
    eprintln!("dopri5: worst {dp_worst:e}, {dp:?}");
    let [r0, r1] = Fig5Bench::REFERENCE_FINAL_KAPPA;
    assert!((k.x - r0).abs() < 1e-6 && (k.y - r1).abs() < 1e-6, "{k:?}");
    assert!(worst < 1e-6, "trajectory off by {worst:e}");
    assert!(stats.accepted_steps + stats.rejected_steps < dp.accepted_steps + dp.rejected_steps);
}

/// A strongly nonlinear transient from a moving start (one fig5-bench segment,
/// `h = −300 sin(lκ) − 0.1 κ̇`, κ(0) = (0.5, −0.3), κ̇(0) = (2, −1), over 1 s) at a loose
/// tolerance: the exponential method's outputs stay within ten tolerances of DOP853 at
/// rtol 1e-13. Here the error estimate of the first, cautious step is small but not zero,
/// and a step grown from it far beyond the usual tenfold (72-fold under a 10³ cap) lands
/// on the fastest part of the transient and is accepted 309 tolerances off: the first
/// step's estimate does not speak for a step that much longer.
#[test]
fn exponential_stays_within_ten_tolerances_of_a_fast_nonlinear_transient_from_a_moving_start() {
    let mut s = flexarm::scenario::Scenario::built_in("fig5-bench").unwrap();
    s.segments = 1;
    s.target.kappa.truncate(1);
    s.t_end = 1.0;
    s.h = flexarm::scenario::HSpec::SineViscous { a: -300.0, mu: -0.1 };
    s.initial =
        Some(flexarm::scenario::InitialSpec { kappa: Some(vec![[0.5, -0.3]]), dkappa: Some(vec![[2.0, -1.0]]) });
    let rtol = 1e-3;
    let (worst, _, stats) = against_reference(&s, Box::new(Exponential::new(rtol, rtol * 1e-3).unwrap()));
    eprintln!("worst {worst:e} ({:.2} tolerances), {stats:?}", worst / rtol);
    assert!(worst < 10.0 * rtol, "{worst:e}");
}

/// The settings the benches and `benches/compare_scipy.py` count as reaching the 1e-6
/// answer (`fig5/dopri5/rtol1e-6`, `fig5/exponential/rtol1e-6`,
/// `fig5/exponential/answer1e-6` at rtol 1e-5) do reach it, and rtol 1e-5 is the loosest
/// on the 1-and-3-per-decade grid for the exponential method (3e-5 misses).
#[test]
fn benchmarked_answer_settings_reach_the_fig5_bench_answer_and_1e_5_is_the_loosest_for_exponential() {
    let [r0, r1] = Fig5Bench::REFERENCE_FINAL_KAPPA;
    let reaches = |integ: Box<dyn Integrator>| {
        let (worst, k, stats) = fig5_bench_against_reference(integ);
        eprintln!("worst {worst:e}, final κ1 {k:?}, {stats:?}");
        worst < 1e-6 && (k.x - r0).abs() < 1e-6 && (k.y - r1).abs() < 1e-6
    };
    assert!(reaches(Box::new(ExplicitRk::dopri5(1e-6, 1e-9).unwrap())));
    assert!(reaches(Box::new(Exponential::new(1e-6, 1e-9).unwrap())));
    assert!(reaches(Box::new(Exponential::new(1e-5, 1e-8).unwrap())));
    assert!(!reaches(Box::new(Exponential::new(3e-5, 3e-8).unwrap())));
}

/// A decoupled arm (h = 0) integrated as a whole equals, bit for bit, each of its segments
/// integrated alone: with fixed steps nothing couples the segments, so this checks that
/// the exponential method applies to every pair the φ-functions of its own block, with
/// repeated blocks (shared φ) and distinct ones, few (one φ each per output) or many.
#[test]
fn exponential_gives_each_segment_of_a_decoupled_arm_the_bits_of_that_segment_alone() {
    let dt = 0.05;
    let t_end = 1.0;
    for lengths in [vec![0.3, 0.3, 0.4, 0.3], vec![0.3, 0.3, 0.35, 0.4, 0.3, 0.45, 0.5, 0.55, 0.6, 0.6, 0.65, 0.7, 0.3]]
    {
        let seg = |l: f64| Segment::new(SegmentParams { length: l, ..Default::default() }).unwrap();
        let n = lengths.len();
        let target: Vec<Vector2<f64>> =
            (0..n).map(|i| Vector2::new(-0.2 + 0.03 * i as f64, 0.1 - 0.02 * i as f64)).collect();
        let kappa0: Vec<Vector2<f64>> = (0..n).map(|i| Vector2::new(0.01 * i as f64, -0.02)).collect();
        let whole_arm = Arm::new(lengths.iter().map(|&l| seg(l)).collect()).unwrap();
        let mut y0: Vec<f64> = kappa0.iter().flat_map(|k| [k.x, k.y]).collect();
        y0.extend(std::iter::repeat_n(0.3, 2 * n));
        for lin in [Linearisation::Fixed, Linearisation::EveryStep] {
            let run = |arm: &Arm, target: &[Vector2<f64>], y0: &[f64]| {
                let pd = PdFeedforward::linear(arm, K1, K2, target).unwrap();
                let mut sys = ClosedLoop::new(arm, &NoH, &pd).unwrap();
                let mut integ = Exponential::fixed(dt).unwrap().with_linearisation(lin);
                let y = integrate_to(&mut integ, &mut sys, 0.0, y0, t_end);
                let mut mid = vec![0.0; y.len()];
                integ.interpolate(t_end - 0.3 * dt, &mut mid);
                (y, mid)
            };
            let (y, mid) = run(&whole_arm, &target, &y0);
            for i in 0..n {
                let alone = Arm::new(vec![seg(lengths[i])]).unwrap();
                let own = |v: &[f64]| [v[2 * i], v[2 * i + 1], v[2 * n + 2 * i], v[2 * n + 2 * i + 1]];
                let (ya, mida) = run(&alone, &target[i..=i], &own(&y0));
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&own(&y)), bits(&ya), "{lin:?}, {n} segments: segment {i} at t_end");
                assert_eq!(bits(&own(&mid)), bits(&mida), "{lin:?}, {n} segments: segment {i} interpolated");
            }
        }
    }
}

#[test]
fn interpolate_many_gives_the_bits_of_interpolate_at_each_time_in_turn() {
    // The simulation asks for a step's output times together; every method must give what
    // its one-time dense output gives at those times, asked in the same order. The
    // reference asks the same integrator again, one time at a time: the exponential
    // method's dense output keeps a running state between the times of a step, and a time
    // not after the last one asked restarts it from the step's start, as the first time
    // of the step did.
    let bench = Fig5Bench::new(3).unwrap();
    let (arm, h, pd) = (bench.arm(), bench.h_model(), bench.controller());
    let y0: Vec<f64> = (0..arm.state_dim()).map(|i| 0.05 * (i as f64 - 2.0)).collect();
    let methods: Vec<Box<dyn Integrator>> = vec![
        Box::new(ExplicitRk::dopri5(1e-6, 1e-9).unwrap()),
        Box::new(ExplicitRk::rk4(0.05).unwrap()),
        Box::new(Sdirk4::new(1e-6, 1e-9).unwrap()),
        Box::new(OdeSolversDopri5::new(1e-6, 1e-9).unwrap()),
        Box::new(Exponential::new(1e-6, 1e-9).unwrap()),
    ];
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for mut integ in methods {
        let name = integ.name().to_string();
        let mut sys = ClosedLoop::new(arm, h, pd).unwrap();
        integ.init(&mut sys, 0.0, &y0).unwrap();
        let (dt, dim, mut k, mut compared) = (0.01, y0.len(), 1usize, 0);
        while integ.t() < 3.0 {
            integ.step(&mut sys, 3.0).unwrap();
            let times: Vec<f64> = (k..).map(|j| j as f64 * dt).take_while(|&t| t < integ.t()).collect();
            k += times.len();
            // The step's times in two calls, as a caller with a bounded buffer makes them.
            let split = times.len() / 2;
            let mut together = vec![0.0; times.len() * dim];
            let (first, second) = together.split_at_mut(split * dim);
            integ.interpolate_many(&times[..split], first);
            integ.interpolate_many(&times[split..], second);
            let mut one = vec![0.0; dim];
            for (&t, many) in times.iter().zip(together.chunks_exact(dim)) {
                integ.interpolate(t, &mut one);
                assert_eq!(bits(many), bits(&one), "{name}: t = {t}");
                compared += 1;
            }
        }
        assert!(compared > 200, "{name}: only {compared} output times compared");
    }
}

#[test]
fn interpolate_grid_gives_interpolate_to_rounding_and_the_same_bits_however_batched() {
    // The simulation asks for a step's output times as a grid. A method may give the
    // states at the grid's exact times `times[0] + j·dt` rather than at each rounded time:
    // the rows must then agree with `interpolate` at the rounded times to rounding (the
    // state's change over a few ulps of t), and depend only on the times, not on how
    // they are split into calls. The other methods give `interpolate`'s bits. fig5-bench
    // with 3 segments has 6 pairs: a whole group of 4 and a tail of 2.
    let bench = Fig5Bench::new(3).unwrap();
    let (arm, h, pd) = (bench.arm(), bench.h_model(), bench.controller());
    let y0: Vec<f64> = (0..arm.state_dim()).map(|i| 0.05 * (i as f64 - 2.0)).collect();
    let methods = || -> Vec<Box<dyn Integrator>> {
        vec![
            Box::new(ExplicitRk::dopri5(1e-6, 1e-9).unwrap()),
            Box::new(ExplicitRk::rk4(0.05).unwrap()),
            Box::new(Exponential::new(1e-6, 1e-9).unwrap()),
            Box::new(Exponential::new(1e-6, 1e-9).unwrap().with_linearisation(Linearisation::Fixed)),
        ]
    };
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (mut split, mut whole) in methods().into_iter().zip(methods()) {
        let name = split.name().to_string();
        let mut sys = ClosedLoop::new(arm, h, pd).unwrap();
        split.init(&mut sys, 0.0, &y0).unwrap();
        whole.init(&mut sys, 0.0, &y0).unwrap();
        let (dt, dim, mut k, mut compared, mut worst) = (0.01, y0.len(), 1usize, 0, 0.0f64);
        while split.t() < 3.0 {
            split.step(&mut sys, 3.0).unwrap();
            whole.step(&mut sys, 3.0).unwrap();
            let times: Vec<f64> = (k..).map(|j| j as f64 * dt).take_while(|&t| t < split.t()).collect();
            k += times.len();
            if times.is_empty() {
                continue;
            }
            let mut batched = vec![0.0; times.len() * dim];
            let mut rest = &mut batched[..];
            for part in times.chunks(7) {
                let (rows, tail) = rest.split_at_mut(part.len() * dim);
                split.interpolate_grid(part, dt, rows);
                rest = tail;
            }
            let mut together = vec![0.0; times.len() * dim];
            whole.interpolate_grid(&times, dt, &mut together);
            assert_eq!(bits(&batched), bits(&together), "{name}: batching changed the rows");
            let mut one = vec![0.0; dim];
            for (&t, row) in times.iter().zip(together.chunks_exact(dim)) {
                whole.interpolate(t, &mut one);
                if name.starts_with("exponential") {
                    let scale = one.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                    worst = worst.max(max_diff(row, &one) / scale);
                } else {
                    assert_eq!(bits(row), bits(&one), "{name}: t = {t}");
                }
                compared += 1;
            }
        }
        assert!(worst <= 1e-14, "{name}: {worst:e} from interpolate at the rounded times");
        assert!(compared > 200, "{name}: only {compared} output times compared");
    }
}

#[test]
fn exponential_grid_output_matches_the_closed_form_and_restarts_where_the_grid_breaks() {
    // One 2.5 s step of the linear loop: its 249 output times k·0.01 in chunks of 64, as
    // the simulation asks for them, against the closed form at each rounded time. Then a
    // second call that skips times (its first is not one spacing after the last) must
    // start afresh from the step's start: the bits of a fresh integrator's call.
    let (arm, target, y0) = (smooth_arm(), targets(), initial());
    let dim = y0.len();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for lin in [Linearisation::Fixed, Linearisation::EveryStep] {
        let integ = one_linear_loop_step(lin);
        let times: Vec<f64> = (1..250).map(|k| k as f64 * 0.01).collect();
        let mut rows = vec![0.0; times.len() * dim];
        for (part, out) in times.chunks(64).zip(rows.chunks_mut(64 * dim)) {
            integ.interpolate_grid(part, 0.01, out);
        }
        for (&t, row) in times.iter().zip(rows.chunks_exact(dim)) {
            let exact = linear_closed_loop_exact(&arm, K1, K2, &target, &y0, t);
            let scale = exact.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            let err = max_diff(row, &exact);
            assert!(err <= 1e-13 * scale, "{lin:?}, t = {t}: error {err:e}");
        }
        let (early, late) = (&times[10..20], &times[40..60]);
        let mut skipped = vec![0.0; late.len() * dim];
        let mut junk = vec![0.0; early.len() * dim];
        let integ = one_linear_loop_step(lin);
        integ.interpolate_grid(early, 0.01, &mut junk);
        integ.interpolate_grid(late, 0.01, &mut skipped);
        let mut fresh = vec![0.0; late.len() * dim];
        one_linear_loop_step(lin).interpolate_grid(late, 0.01, &mut fresh);
        assert_eq!(bits(&skipped), bits(&fresh), "{lin:?}: a broken grid did not restart");
    }
}

/// The largest error of `rows` (one per time of `since`, the time since the loop's start)
/// against the linear loop's closed form, relative to the state's size.
fn linear_loop_error(rows: &[f64], since: &[f64]) -> f64 {
    let (arm, target, y0) = (smooth_arm(), targets(), initial());
    rows.chunks_exact(y0.len())
        .zip(since)
        .map(|(row, &t)| {
            let exact = linear_closed_loop_exact(&arm, K1, K2, &target, &y0, t);
            max_diff(row, &exact) / exact.iter().fold(0.0f64, |m, v| m.max(v.abs()))
        })
        .fold(0.0, f64::max)
}

/// Found by review: grids where the exact grid times are too far from the asked ones for
/// the rows to be taken there. Each must give `interpolate_many`'s rows, which correct
/// every time for its offset (the closed form to rounding): an infinite spacing (NaN rows
/// before); a last time `0.9·10⁻⁸` spacings off the grid (`10⁻⁸` relative error before);
/// a grid at `t0 = 10⁵` with spacing `10⁻³`, where an ulp of `t` is `10⁻¹¹` of a spacing
/// (`4.6·10⁻¹¹` relative error before).
#[test]
fn exponential_grid_output_falls_back_where_the_exact_grid_is_off_the_times() {
    let dim = initial().len();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (times, spacing) in [(vec![0.5, 0.6], f64::INFINITY), (vec![0.5, 1.0 + 0.9e-8 * 0.5], 0.5)] {
        let mut grid = vec![0.0; times.len() * dim];
        one_linear_loop_step(Linearisation::EveryStep).interpolate_grid(&times, spacing, &mut grid);
        let mut many = vec![0.0; times.len() * dim];
        one_linear_loop_step(Linearisation::EveryStep).interpolate_many(&times, &mut many);
        assert_eq!(bits(&grid), bits(&many), "spacing {spacing}");
        let err = linear_loop_error(&grid, &times);
        assert!(err <= 1e-13, "spacing {spacing}: error {err:e}");
    }
    let arm = smooth_arm();
    let pd = PdFeedforward::linear(&arm, K1, K2, &targets()).unwrap();
    let mut sys = ClosedLoop::new(&arm, &NoH, &pd).unwrap();
    let t0 = 1e5;
    let mut integ = Exponential::fixed(0.05).unwrap();
    integ.init(&mut sys, t0, &initial()).unwrap();
    integ.step(&mut sys, t0 + 0.05).unwrap();
    let times: Vec<f64> = (1..50).map(|k| t0 + k as f64 * 1e-3).collect();
    let mut rows = vec![0.0; times.len() * dim];
    integ.interpolate_grid(&times, 1e-3, &mut rows);
    let since: Vec<f64> = times.iter().map(|t| t - t0).collect();
    let err = linear_loop_error(&rows, &since);
    assert!(err <= 1e-13, "t0 = {t0}: error {err:e}");
}

/// Found by review: a first call with one time left no grid, so the next call restarted
/// from the step's start, and the bits depended on the batching (the simulation asks one
/// time at a time for a state of more than 2048 values).
#[test]
fn exponential_grid_output_after_a_one_time_call_has_the_bits_of_one_call() {
    let dim = initial().len();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let times: Vec<f64> = (1..40).map(|k| k as f64 * 0.01).collect();
    for lin in [Linearisation::Fixed, Linearisation::EveryStep] {
        let mut whole = vec![0.0; times.len() * dim];
        one_linear_loop_step(lin).interpolate_grid(&times, 0.01, &mut whole);
        let split = one_linear_loop_step(lin);
        let mut rows = vec![0.0; times.len() * dim];
        let (one, rest) = rows.split_at_mut(dim);
        split.interpolate_grid(&times[..1], 0.01, one);
        split.interpolate_grid(&times[1..], 0.01, rest);
        assert_eq!(bits(&rows), bits(&whole), "{lin:?}");
    }
}

/// Found by review: an `out` with room for more rows than times was propagated through in
/// full, which moved the running state past the times asked for.
#[test]
#[should_panic(expected = "one row of out per time")]
fn exponential_grid_output_refuses_an_out_with_more_rows_than_times() {
    let mut big = vec![0.0; 10 * initial().len()];
    one_linear_loop_step(Linearisation::EveryStep).interpolate_grid(&[0.01, 0.02, 0.03], 0.01, &mut big);
}

/// Only the last time is checked against the grid in a release build; a debug build checks
/// every one (found by review: a middle time 0.2 off a grid of 0.4 gave 0.43 relative
/// error).
#[cfg(debug_assertions)]
#[test]
#[should_panic(expected = "times off the grid")]
fn exponential_grid_output_checks_every_time_in_a_debug_build() {
    let mut out = vec![0.0; 3 * initial().len()];
    one_linear_loop_step(Linearisation::EveryStep).interpolate_grid(&[0.1, 0.3, 0.9], 0.4, &mut out);
}

#[test]
fn one_step_map_is_rk4_stability_polynomial_and_semi_implicit_eulers_closed_form() {
    // rk4 on ẏ = M y takes y ← (I + hM + (hM)²/2 + (hM)³/6 + (hM)⁴/24) y; semi-implicit
    // Euler on [[0, 1], [m10, m11]] takes v ← v + h(m10 x + m11 v), x ← x + h v.
    use flexarm::integrate::one_step_map;
    let mul = |a: [[f64; 2]; 2], b: [[f64; 2]; 2]| {
        [
            [a[0][0] * b[0][0] + a[0][1] * b[1][0], a[0][0] * b[0][1] + a[0][1] * b[1][1]],
            [a[1][0] * b[0][0] + a[1][1] * b[1][0], a[1][0] * b[0][1] + a[1][1] * b[1][1]],
        ]
    };
    for (m10, m11, h) in [(-156.0, -42.0, 0.01), (-400.0, -810.0, 0.01), (-4.0, -0.5, 0.3), (2.0, -1.0, 0.05)] {
        let m = [[0.0, 1.0], [m10, m11]];
        let z = [[0.0, h], [h * m10, h * m11]];
        let mut rk4 = [[1.0, 0.0], [0.0, 1.0]];
        let mut power = rk4;
        for k in 1..=4 {
            power = mul(power, z);
            let f = [1.0, 1.0, 2.0, 6.0, 24.0][k];
            for (r, p) in rk4.iter_mut().zip(power) {
                r[0] += p[0] / f;
                r[1] += p[1] / f;
            }
        }
        let euler = [[1.0 + h * h * m10, h * (1.0 + h * m11)], [h * m10, 1.0 + h * m11]];
        type Case = (&'static str, Box<dyn Integrator>, [[f64; 2]; 2]);
        let cases: [Case; 2] = [
            ("rk4", Box::new(ExplicitRk::rk4(h).unwrap()), rk4),
            ("semi-implicit Euler", Box::new(SemiImplicitEuler::new(h).unwrap()), euler),
        ];
        for (name, mut integrator, expected) in cases {
            let phi = one_step_map(&mut *integrator, &m, h).unwrap();
            for (row, want) in phi.iter().flatten().zip(expected.iter().flatten()) {
                assert!(
                    (row - want).abs() <= 1e-12 * (1.0 + want.abs()),
                    "{name} at {m:?}, h = {h}: {phi:?} vs {expected:?}"
                );
            }
        }
    }
}
