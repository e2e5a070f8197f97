//! The simulation loop: output grid, observers, serialisation.

use flexarm::ClosedLoop;
use flexarm::integrate::{Integrator, OdeSystem, Stats};
use flexarm::observe::{Observer, Sample};
use flexarm::prelude::*;

#[derive(Default)]
struct Collect {
    started: bool,
    times: Vec<f64>,
    finished_at: Option<f64>,
}

impl Observer for Collect {
    fn on_start(&mut self, arm: &Arm, t0: f64) {
        assert_eq!((arm.n_segments(), t0), (2, 0.5));
        self.started = true;
    }
    fn on_sample(&mut self, s: &Sample<'_>) {
        assert_eq!((s.kappa.len(), s.dkappa.len(), s.torque.len()), (4, 4, 4));
        self.times.push(s.t);
    }
    fn on_finish(&mut self, t: f64, _stats: &Stats) {
        self.finished_at = Some(t);
    }
}

#[test]
fn samples_fall_on_the_grid_and_include_the_end_time() {
    let arm = Arm::paper(2).unwrap();
    let mut pd = PdFeedforward::linear(&arm, 20.0, 8.0, &[Vector2::new(0.1, 0.2); 2]).unwrap();
    let mut seen = Collect::default();
    let traj = Simulation::new(&arm, &NoH, &mut pd)
        .time_span(0.5, 1.27)
        .output_interval(0.1)
        .observe(&mut seen)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let expected: Vec<f64> = (0..8).map(|k| 0.5 + k as f64 * 0.1).chain([1.27]).collect();
    assert_eq!(traj.times(), expected.as_slice());
    assert_eq!(seen.times, expected);
    assert!(seen.started);
    assert_eq!(seen.finished_at, Some(1.27));
}

#[test]
fn every_integrator_drives_the_same_loop_to_the_same_answer() {
    let p = Fig5Bench::new(2).unwrap();
    let integrators: Vec<Box<dyn Integrator>> = vec![
        Box::new(ExplicitRk::dopri5(1e-10, 1e-12).unwrap()),
        Box::new(ExplicitRk::rk4(1e-3).unwrap()),
        Box::new(ExplicitRk::dopri5_fixed(5e-3).unwrap()),
        Box::new(Sdirk4::new(1e-9, 1e-12).unwrap()),
        Box::new(OdeSolversDopri5::new(1e-10, 1e-12).unwrap()),
        Box::new(SemiImplicitEuler::new(1e-5).unwrap()),
    ];
    for integ in integrators {
        let name = integ.name().to_owned();
        let mut pd = p.controller().clone();
        let traj = Simulation::new(p.arm(), p.h_model(), &mut pd)
            .boxed_integrator(integ)
            .time_span(0.0, 10.0)
            .run()
            .unwrap()
            .completed()
            .unwrap();
        let k = traj.kappa(traj.len() - 1, 0);
        // fig5-bench reference (theory.md §7.4); semi-implicit Euler is first order.
        let tol = if name == "semi-implicit-euler" { 1e-5 } else { 1e-8 };
        assert!((k.x - -0.208397863149).abs() < tol && (k.y - -0.121555060172).abs() < tol, "{name}: {k}");
    }
}

#[test]
fn trajectory_round_trips_through_json() {
    let arm = Arm::paper(1).unwrap();
    let mut pd = Pd::new(20.0, 8.0, &[Vector2::new(0.1, 0.2)]).unwrap();
    let traj = Simulation::new(&arm, &NoH, &mut pd).time_span(0.0, 0.2).run().unwrap().completed().unwrap();
    let back: Trajectory = serde_json::from_str(&serde_json::to_string(&traj).unwrap()).unwrap();
    assert_eq!(back, traj);
    assert!(traj.stats().accepted_steps > 0);
}

#[test]
fn fused_right_hand_side_matches_the_general_path() {
    // ClosedLoop fuses a linear law with a componentwise h. Wrapping the h-model in HSum
    // (not componentwise) forces the general path: both must agree bit for bit, on
    // uniform arms of 2 segments (scalar sines) and 7 (one block of 4 segments, where the
    // large targets push some arguments past π/4, plus a scalar tail), and on graded arms
    // of 3 and 9 segments (per-segment coefficients and lengths).
    let graded = |n: usize| {
        let segs = (0..n).map(|i| {
            let f = 1.0 + 0.1 * i as f64;
            Segment::new(SegmentParams { inertia_density: 0.05 / f, length: 0.5 * f, ..Default::default() }).unwrap()
        });
        Arm::new(segs.collect()).unwrap()
    };
    for arm in [Arm::paper(2).unwrap(), Arm::paper(7).unwrap(), graded(3), graded(9)] {
        let n = arm.n_segments();
        let target: Vec<Vector2<f64>> =
            (0..n).map(|i| Vector2::new(-PI / 14.0 + 0.3 * i as f64, -PI / 24.0 - 2.0 * i as f64)).collect();
        let sv = SineViscous::new(-0.3, -0.1).unwrap();
        let controllers: [Box<dyn Controller>; 2] = [
            Box::new(Pd::new(20.0, 8.0, &target).unwrap()),
            Box::new(PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap()),
        ];
        for ctrl in &controllers {
            for (fused_h, general_h) in [
                (&sv as &dyn HModel, &HSum(sv, NoH) as &dyn HModel),
                (&NoH as &dyn HModel, &HSum(NoH, NoH) as &dyn HModel),
            ] {
                let run = |h: &dyn HModel| {
                    let mut sys = ClosedLoop::new(&arm, h, &**ctrl).unwrap();
                    let mut integ = ExplicitRk::dopri5(1e-8, 1e-10).unwrap();
                    integ.init(&mut sys, 0.0, &vec![0.1; arm.state_dim()]).unwrap();
                    while integ.t() < 5.0 {
                        integ.step(&mut sys, 5.0).unwrap();
                    }
                    integ.y().to_vec()
                };
                let (fused, general) = (run(fused_h), run(general_h));
                assert_eq!(fused, general, "n = {n}");
            }
        }
    }
}

#[test]
fn fused_and_general_right_hand_sides_agree_to_the_sign_of_zero_at_an_exact_equilibrium() {
    // At rest on a zero target every term of eq. (2) is a zero: h = a·sin(0) + μ·0 is −0
    // for a, μ < 0, and the general path's h buffer turns it into 0 + (−0) = +0. The fused
    // pass must add its h to the same zero, or the acceleration's zero has the other sign.
    let sv = SineViscous::new(-0.3, -0.1).unwrap();
    for n in [1, 2, 5] {
        let arm = Arm::paper(n).unwrap();
        let pd = Pd::new(20.0, 8.0, &vec![Vector2::new(0.0, 0.0); n]).unwrap();
        let general_h = HSum(sv, NoH);
        let mut fused = ClosedLoop::new(&arm, &sv, &pd).unwrap();
        let mut general = ClosedLoop::new(&arm, &general_h, &pd).unwrap();
        let y = vec![0.0; arm.state_dim()];
        let (mut a, mut b) = (vec![1.0; y.len()], vec![1.0; y.len()]);
        fused.rhs(0.0, &y, &mut a);
        general.rhs(0.0, &y, &mut b);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(&b), "n = {n}: {a:?} vs {b:?}");
    }
}

/// The paper's 2-segment loop under a sampled PD with feedforward, run to `t_end` with
/// output every `dt`.
fn sampled_run(integ: Box<dyn Integrator>, period: f64, t_end: f64, dt: f64) -> Result<Trajectory, Error> {
    let p = Fig5Bench::new(2).unwrap();
    let mut law = Sampled::new(p.controller().clone(), period).unwrap();
    Simulation::new(p.arm(), p.h_model(), &mut law)
        .boxed_integrator(integ)
        .time_span(0.0, t_end)
        .output_interval(dt)
        .run()?
        .completed()
}

#[test]
fn sampled_run_reaches_t_end_when_the_last_sample_rounds_just_below_it() {
    // 3 · 0.3 = 0.8999999999999999: the loop once asked for a final step of 1e-16 s,
    // which every adaptive integrator refused as a step-size underflow.
    for integ in [
        Box::new(ExplicitRk::dopri5(1e-8, 1e-10).unwrap()) as Box<dyn Integrator>,
        Box::new(Sdirk4::new(1e-8, 1e-10).unwrap()),
        Box::new(OdeSolversDopri5::new(1e-8, 1e-10).unwrap()),
        Box::new(ExplicitRk::dop853(1e-8, 1e-10).unwrap()),
    ] {
        let name = integ.name().to_owned();
        let traj = sampled_run(integ, 0.3, 0.9, 0.1).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(traj.times().last(), Some(&0.9), "{name}");
        assert_eq!(traj.len(), 10, "{name}");
    }
}

#[test]
fn sampled_run_without_dense_output_records_every_output_time() {
    // DOP853 steps onto output times. With outputs on a finer grid than the controller
    // (0.01 against 0.1 s), an output at a step end was skipped and the next step had
    // size 0; and the output time 0.3 lies 5e-17 s before the sample instant
    // 0.30000000000000004. Reference: Dopri5 with dense output, same samples.
    let dense = sampled_run(Box::new(ExplicitRk::dopri5(1e-10, 1e-12).unwrap()), 0.1, 1.0, 0.01).unwrap();
    let stepped = sampled_run(Box::new(ExplicitRk::dop853(1e-10, 1e-12).unwrap()), 0.1, 1.0, 0.01).unwrap();
    assert_eq!(stepped.times(), dense.times());
    assert_eq!(stepped.len(), 101);
    for k in 0..dense.len() {
        for (a, b) in stepped.state(k).iter().zip(dense.state(k)) {
            assert!((a - b).abs() < 1e-8, "t = {}: {a} vs {b}", dense.times()[k]);
        }
    }
}

/// Stops the run at the first step that reaches `at` (as a Ctrl-C flag would), counting
/// the steps it saw and the samples delivered after it asked to stop.
struct StopAt {
    at: f64,
    stopped: Option<f64>,
    samples_after_stop: usize,
    finished_at: Option<f64>,
}

impl Observer for StopAt {
    fn on_sample(&mut self, _s: &Sample<'_>) {
        self.samples_after_stop += usize::from(self.stopped.is_some());
    }
    fn on_step(&mut self, t: f64) -> std::ops::ControlFlow<()> {
        if t >= self.at {
            self.stopped = Some(t);
            return std::ops::ControlFlow::Break(());
        }
        std::ops::ControlFlow::Continue(())
    }
    fn on_finish(&mut self, t: f64, _stats: &Stats) {
        self.finished_at = Some(t);
    }
}

#[test]
fn an_observer_interrupts_a_run_which_keeps_the_samples_of_the_full_run_up_to_then() {
    let arm = Arm::paper(2).unwrap();
    let target = [Vector2::new(-PI / 14.0, -PI / 24.0); 2];
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    for period in [None, Some(0.02)] {
        let law = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
        let mut law: Box<dyn Controller> = match period {
            None => Box::new(law),
            Some(p) => Box::new(Sampled::new(law, p).unwrap()),
        };
        let full = Simulation::new(&arm, &h, &mut law).time_span(0.0, 3.0).run().unwrap().completed().unwrap();
        let mut stop = StopAt { at: 1.0, stopped: None, samples_after_stop: 0, finished_at: None };
        let run = Simulation::new(&arm, &h, &mut law).time_span(0.0, 3.0).observe(&mut stop).run().unwrap();
        let t = stop.stopped.expect("the observer saw t = 1");
        assert_eq!(run.outcome, Outcome::Interrupted { t }, "{period:?}");
        assert_eq!(stop.finished_at, Some(t));
        assert_eq!(stop.samples_after_stop, 0, "no sample after the stop");
        // Every output time before the stop, none after it (one at the stop itself is kept
        // unless it is a sample instant, whose output follows the sample's update); the
        // same samples as the uninterrupted run (the same steps were taken up to there).
        let before = full.times().iter().filter(|&&s| s < t).count();
        let kept = run.trajectory.len();
        assert!(t >= 1.0 && before >= 100, "{period:?}: stopped at {t}");
        assert!(kept == before || (kept == before + 1 && full.times()[before] == t), "{period:?}: {kept} vs {before}");
        for k in 0..kept {
            assert_eq!(run.trajectory.state(k), full.state(k), "{period:?}, sample {k}");
            assert_eq!(run.trajectory.torques(k), full.torques(k), "{period:?}, sample {k}");
        }
        assert!(matches!(run.completed(), Err(Error::Interrupted { t: s }) if s == t));
    }
}

/// A system seen only through `dim` and `rhs`: it hides every structure (here, that the
/// closed loop is local to pairs), so an explicit method takes whole-vector stages.
struct Opaque<S>(S);

impl<S: flexarm::integrate::OdeSystem> flexarm::integrate::OdeSystem for Opaque<S> {
    fn dim(&self) -> usize {
        self.0.dim()
    }
    fn rhs(&mut self, t: f64, y: &[f64], dy: &mut [f64]) {
        self.0.rhs(t, y, dy)
    }
}

#[test]
fn blocks_of_pairs_through_all_stages_give_the_bits_of_whole_vector_stages() {
    // 303 segments are 606 components: two whole blocks of 256 and a partial one of 94,
    // whose last 6 components are the sine kernel's tail (a group of 4, then 2 one by
    // one). The targets grow along the arm so that some arguments pass π/4 (libm's sine
    // in their kernel block), the start differs per component, and the arm is graded;
    // adaptive Dormand–Prince 5 and 8 (with its second error estimate) and fixed-step RK4
    // must end on the same bits, with the same step counts, whether the stages run block
    // by block or whole.
    let n = 303;
    let segs = (0..n).map(|i| {
        let f = 1.0 + 0.002 * i as f64;
        Segment::new(SegmentParams { inertia_density: 0.05 / f, length: 0.5 * f, ..Default::default() }).unwrap()
    });
    let arm = Arm::new(segs.collect()).unwrap();
    let target: Vec<Vector2<f64>> =
        (0..n).map(|i| Vector2::new(-PI / 14.0 + 0.01 * i as f64, -PI / 24.0 - 0.01 * i as f64)).collect();
    let sv = SineViscous::new(-0.3, -0.1).unwrap();
    let ctrl = PdFeedforward::linear(&arm, 20.0, 8.0, &target).unwrap();
    let y0: Vec<f64> = (0..arm.state_dim()).map(|i| 0.01 * ((i % 17) as f64 - 8.0)).collect();
    let integrators = [
        ExplicitRk::dopri5(1e-6, 1e-9).unwrap(),
        ExplicitRk::dop853(1e-6, 1e-9).unwrap(),
        ExplicitRk::rk4(1e-2).unwrap(),
    ];
    for proto in &integrators {
        let run = |blocked: bool| {
            let mut integ = proto.clone();
            let mut sys = ClosedLoop::new(&arm, &sv, &ctrl).unwrap();
            let mut opaque = Opaque(ClosedLoop::new(&arm, &sv, &ctrl).unwrap());
            let sys: &mut dyn flexarm::integrate::OdeSystem = if blocked { &mut sys } else { &mut opaque };
            integ.init(sys, 0.0, &y0).unwrap();
            while integ.t() < 1.0 {
                integ.step(sys, 1.0).unwrap();
            }
            let bits: Vec<u64> = integ.y().iter().map(|v| v.to_bits()).collect();
            (bits, integ.stats())
        };
        let (blocked, whole) = (run(true), run(false));
        assert!(blocked.1.accepted_steps > 10, "{}", proto.name());
        assert_eq!(blocked.1, whole.1, "{}: step counts", proto.name());
        assert!(blocked.0 == whole.0, "{}: final state differs", proto.name());
    }
}

#[test]
fn output_times_inside_a_step_get_the_dense_output_when_the_loop_state_outgrows_the_arms() {
    // A PID law adds controller states, so the loop's state is longer than the arm's, and on
    // a long arm one chunk of the simulation's output scratch holds a single state. Every
    // output time inside a step must still get the dense output there. The reference
    // integrates to each output time as a step end (no interpolation); the step's end state
    // given at an earlier output time would be off by the arm's motion over the step.
    use flexarm::control::Pid;
    let n = 700;
    let arm = Arm::paper(n).unwrap();
    let target = vec![Vector2::new(-0.2, 0.1); n];
    let (t_end, dt) = (0.3, 0.002);
    let mut pid = Pid::new(20.0, 8.0, 5.0, &target).unwrap();
    let traj = Simulation::new(&arm, &NoH, &mut pid)
        .integrator(ExplicitRk::dopri5(1e-6, 1e-9).unwrap())
        .time_span(0.0, t_end)
        .output_interval(dt)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    assert!(traj.stats().accepted_steps < traj.len() as u64, "some steps span several output times");
    let pid = Pid::new(20.0, 8.0, 5.0, &target).unwrap();
    let mut sys = ClosedLoop::new(&arm, &NoH, &pid).unwrap();
    let y0 = sys.initial_state(&ArmState::at_rest(n));
    let mut integ = ExplicitRk::dopri5(1e-6, 1e-9).unwrap();
    integ.init(&mut sys, 0.0, &y0).unwrap();
    let mut worst = 0.0f64;
    for (k, &t) in traj.times().iter().enumerate().skip(1) {
        while integ.t() < t {
            integ.step(&mut sys, t).unwrap();
        }
        let reference = &integ.y()[..4 * n];
        let diff = traj.state(k).iter().zip(reference).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        worst = worst.max(diff);
    }
    // Both at rtol 1e-6 on different steps; over one step the rates move by ≈ 1e-1.
    assert!(worst < 1e-4, "an output state is off the reference by {worst:e}");
}
