//! Closed-loop behaviour of the controllers on the paper's Fig. 5 set-up (theory.md §7):
//! default plant, k1 = 20, k2 = 8, κ_d = (−π/14, −π/24) on both segments.

use flexarm::prelude::*;

const K1: f64 = 20.0;
const K2: f64 = 8.0;

fn fig5() -> (Arm, [Vector2<f64>; 2]) {
    (Arm::paper(2).unwrap(), [Vector2::new(-PI / 14.0, -PI / 24.0); 2])
}

fn run(arm: &Arm, h: &dyn HModel, c: &mut dyn Controller, t_end: f64) -> Trajectory {
    Simulation::new(arm, h, c)
        .integrator(ExplicitRk::dopri5(1e-10, 1e-12).unwrap())
        .time_span(0.0, t_end)
        .output_interval(0.01)
        .run()
        .unwrap()
        .completed()
        .unwrap()
}

#[test]
fn pd_with_feedforward_reaches_the_fig5_target_by_ten_seconds() {
    let (arm, target) = fig5();
    let mut c = PdFeedforward::linear(&arm, K1, K2, &target).unwrap();
    let traj = run(&arm, &NoH, &mut c, 10.0);
    let last = traj.len() - 1;
    assert_eq!(traj.times()[last], 10.0);
    for i in 0..2 {
        let err = (traj.kappa(last, i) - target[i]).norm();
        assert!(err < 1e-6, "segment {i}: |κ − κ_d| = {err:e}");
    }
    // Both segments bend with the same curvature (paper, Section V).
    assert!((traj.kappa(last, 0) - traj.kappa(last, 1)).norm() < 1e-12);
}

#[test]
fn literal_pd_settles_at_the_closed_form_offset_equilibrium() {
    let (arm, target) = fig5();
    let mut pd = Pd::new(K1, K2, &target).unwrap();
    // h = 0: (EI* + c* k1) κ = c* k1 κ_d, EI* = 3.8, c* = 0.2.
    let expected = target[0] * (0.2 * K1 / (3.8 + 0.2 * K1));
    let eq = pd.offset_equilibrium(&arm, &NoH).unwrap();
    for e in &eq {
        assert!((e - expected).norm() < 1e-12, "{e} vs {expected}");
    }
    let traj = run(&arm, &NoH, &mut pd, 10.0);
    let last = traj.len() - 1;
    for i in 0..2 {
        let k = traj.kappa(last, i);
        // Slowest pole 4.118 /s: after 10 s the transient is below e^{-41}.
        assert!((k - expected).norm() < 1e-9, "segment {i}: {k} vs {expected}");
        assert!((k - target[i]).norm() > 0.1, "the literal law must miss the target");
    }
}

/// Independent scalar Newton for `(EI* + c* k1) κ − (2/l) a sin(l κ) = rhs` (one component
/// of the default plant under SineViscous at rest).
fn scalar_root(rhs: f64, a: f64) -> f64 {
    let (ei, cs, l) = (3.8, 0.2, 0.5);
    let mut k = rhs / (ei + cs * K1);
    for _ in 0..100 {
        let f = (ei + cs * K1) * k - 2.0 / l * a * (l * k).sin() - rhs;
        let df = (ei + cs * K1) - 2.0 * a * (l * k).cos();
        k -= f / df;
    }
    k
}

#[test]
fn offset_equilibrium_with_nonlinear_h_solves_the_static_balance() {
    let (arm, target) = fig5();
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let mut pd = Pd::new(K1, K2, &target).unwrap();
    let eq = pd.offset_equilibrium(&arm, &h).unwrap();
    let traj = run(&arm, &h, &mut pd, 15.0);
    let last = traj.len() - 1;
    for i in 0..2 {
        for c in 0..2 {
            let expected = scalar_root(0.2 * K1 * target[i][c], -0.3);
            assert!((eq[i][c] - expected).abs() < 1e-12, "equilibrium {i},{c}");
            assert!((traj.kappa(last, i)[c] - expected).abs() < 1e-8, "simulated {i},{c}");
        }
    }
}

#[test]
fn feedforward_with_a_wrong_nominal_model_leaves_the_predicted_residual_offset() {
    let (arm, target) = fig5();
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    // Nominal h = 0, plant h ≠ 0: at rest (EI* + c*k1) κ − (2/l) h(κ) = (EI* + c*k1) κ_d.
    let mut mismatched = PdFeedforward::linear(&arm, K1, K2, &target).unwrap();
    let traj = run(&arm, &h, &mut mismatched, 15.0);
    let last = traj.len() - 1;
    for c in 0..2 {
        let expected = scalar_root((3.8 + 0.2 * K1) * target[0][c], -0.3);
        let got = traj.kappa(last, 0)[c];
        assert!((got - expected).abs() < 1e-8, "component {c}: {got} vs {expected}");
        assert!((got - target[0][c]).abs() > 1e-3, "a residual offset must remain");
    }
    // With the true model as nominal, the target is reached.
    let mut matched = PdFeedforward::new(&arm, K1, K2, &target, &h).unwrap();
    let traj = run(&arm, &h, &mut matched, 15.0);
    let last = traj.len() - 1;
    assert!((traj.kappa(last, 0) - target[0]).norm() < 1e-8);
}

#[test]
fn fig5_bench_reproduces_the_published_reference_curvature() {
    // Issue "fig5-bench": reference final κ of segment 1 at t = 10 s.
    let p = Fig5Bench::new(2).unwrap();
    let mut c = p.controller().clone();
    let traj = run(p.arm(), p.h_model(), &mut c, Fig5Bench::T_END);
    let k = traj.kappa(traj.len() - 1, 0);
    assert!((k.x - -0.208397863149).abs() < 1e-9, "{}", k.x);
    assert!((k.y - -0.121555060172).abs() < 1e-9, "{}", k.y);
}

#[test]
fn saturated_torques_never_exceed_the_limit() {
    let (arm, target) = fig5();
    let inner = PdFeedforward::linear(&arm, K1, K2, &target).unwrap();
    let unsaturated_peak = {
        let mut c = inner.clone();
        let traj = run(&arm, &NoH, &mut c, 3.0);
        (0..traj.len()).flat_map(|k| traj.torques(k).to_vec()).fold(0.0f64, |m, t| m.max(t.abs()))
    };
    let limit = 0.5 * unsaturated_peak;
    let mut c = Saturated::new(inner, limit).unwrap();
    let traj = run(&arm, &NoH, &mut c, 10.0);
    let peak = (0..traj.len()).flat_map(|k| traj.torques(k).to_vec()).fold(0.0f64, |m, t| m.max(t.abs()));
    assert!(peak <= limit && peak > 0.99 * limit, "peak {peak}, limit {limit}");
    // The feedforward fits under the limit, so the saturated loop still reaches the target.
    assert!((traj.kappa(traj.len() - 1, 0) - target[0]).norm() < 1e-6);
}

#[test]
fn sampled_controller_holds_its_torque_between_samples() {
    let (arm, target) = fig5();
    let period = 0.05;
    let mut c = Sampled::new(PdFeedforward::linear(&arm, K1, K2, &target).unwrap(), period).unwrap();
    let traj = run(&arm, &NoH, &mut c, 2.0);
    for k in 1..traj.len() {
        let t = traj.times()[k];
        let slot = (t / period + 1e-6).floor();
        let t_prev = traj.times()[k - 1];
        if (t_prev / period + 1e-6).floor() == slot {
            assert_eq!(traj.torques(k), traj.torques(k - 1), "torque changed inside a hold at t = {t}");
        }
    }
    assert_ne!(traj.torques(4), traj.torques(5), "a new sample at t = 0.05 must update the torque");
}

#[test]
fn sampled_run_converges_to_the_continuous_one_as_the_period_shrinks() {
    let (arm, target) = fig5();
    let mut cont = PdFeedforward::linear(&arm, K1, K2, &target).unwrap();
    let reference = run(&arm, &NoH, &mut cont, 1.0);
    let mut diffs = Vec::new();
    for period in [0.004, 0.002, 0.001] {
        let mut c = Sampled::new(PdFeedforward::linear(&arm, K1, K2, &target).unwrap(), period).unwrap();
        let traj = run(&arm, &NoH, &mut c, 1.0);
        let worst =
            (0..traj.len()).map(|k| crate::common::max_diff(traj.state(k), reference.state(k))).fold(0.0, f64::max);
        diffs.push(worst);
    }
    eprintln!("sampled vs continuous: {diffs:?}");
    // Zero-order hold is a first-order perturbation in the period.
    for w in diffs.windows(2) {
        let ratio = w[0] / w[1];
        assert!((1.6..2.5).contains(&ratio), "halving the period should halve the error: {diffs:?}");
    }
}

#[test]
fn open_loop_unstable_segment_is_flagged_and_stabilised_by_feedback() {
    // Long, soft segment: EI* = EI/l − (l/2)c = 0.1 − 0.4 < 0.
    let seg = Segment::new(SegmentParams { stiffness: 0.1, length: 1.0, ..Default::default() }).unwrap();
    assert!((seg.effective_stiffness() - -0.3).abs() < 1e-15);
    assert!(seg.is_open_loop_unstable());
    let arm = Arm::uniform(1, seg).unwrap();
    assert!(arm.is_open_loop_unstable());
    let target = [Vector2::new(0.2, -0.1)];
    // Without feedback κ follows I_p κ̈ + b κ̇ + EI* κ = 0 away from zero (closed form).
    let mut none = Pd::new(0.0, 0.0, &target).unwrap();
    let mut drifting = Simulation::new(&arm, &NoH, &mut none)
        .time_span(0.0, 12.0)
        .initial_state(ArmState::from_kappa(&[Vector2::new(1e-3, 0.0)]).unwrap())
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let grown = drifting.kappa(drifting.len() - 1, 0).x;
    let (exact, _) = crate::common::second_order(-0.3 / 0.05, 0.5 / 0.05, 1e-3, 0.0, 12.0);
    assert!(grown > 0.1, "open loop must drift away: {grown}");
    assert!((grown - exact).abs() < 1e-6 * exact, "{grown} vs closed form {exact}");
    drifting = Simulation::new(&arm, &NoH, &mut PdFeedforward::linear(&arm, 1.0, 0.5, &target).unwrap())
        .time_span(0.0, 30.0)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    assert!((drifting.kappa(drifting.len() - 1, 0) - target[0]).norm() < 1e-6);
}

/// Records the controller states of every output sample.
#[derive(Default)]
struct ControllerStates(Vec<Vec<f64>>);

impl flexarm::observe::Observer for ControllerStates {
    fn on_sample(&mut self, s: &flexarm::observe::Sample<'_>) {
        self.0.push(s.controller_state.to_vec());
    }
}

#[test]
fn pid_integral_runs_in_continuous_time_and_matches_the_matrix_exponential_of_the_linear_loop() {
    // h = 0: every component is the linear loop x = (e, ė, z), e = κ − κ_d, ż = e,
    // I_p ë = −(EI* + c*k1) e − (b + c*k2) ė − c*ki z − EI* κ_d, solved exactly by the
    // exponential of the augmented 4×4 matrix [[A, g], [0, 0]] (nalgebra's Padé
    // scaling-and-squaring, independent of the crate's integrators).
    use flexarm::control::Pid;
    use nalgebra::{Matrix4, Vector4};
    let (arm, target) = fig5();
    let ki = 30.0;
    let mut pid = Pid::new(K1, K2, ki, &target).unwrap();
    let mut states = ControllerStates::default();
    let traj = Simulation::new(&arm, &NoH, &mut pid)
        .integrator(ExplicitRk::dopri5(1e-11, 1e-13).unwrap())
        .time_span(0.0, 6.0)
        .output_interval(0.05)
        .observe(&mut states)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let s = arm.segments()[0];
    let (ip, b, ei, cs) = (s.inertia_density(), s.damping(), s.effective_stiffness(), s.input_gain());
    let mut worst: f64 = 0.0;
    for (c, kd) in [target[0].x, target[0].y].into_iter().enumerate() {
        #[rustfmt::skip]
        let m = Matrix4::new(
            0.0, 1.0, 0.0, 0.0,
            -(ei + cs * K1) / ip, -(b + cs * K2) / ip, -cs * ki / ip, -ei * kd / ip,
            1.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0,
        );
        let x0 = Vector4::new(-kd, 0.0, 0.0, 1.0);
        for (k, &t) in traj.times().iter().enumerate() {
            let x = (m * t).exp() * x0;
            for i in 0..2 {
                worst = worst.max((traj.kappa(k, i)[c] - (kd + x[0])).abs());
                worst = worst.max((traj.dkappa(k, i)[c] - x[1]).abs());
                worst = worst.max((states.0[k][2 * i + c] - x[2]).abs());
            }
        }
        // The integral removes the offset the literal PD keeps: at rest e = 0 and
        // z = −EI* κ_d / (c* ki).
        let last = traj.len() - 1;
        assert!((traj.kappa(last, 1)[c] - kd).abs() < 1e-3, "component {c}");
        assert!((states.0[last][2 + c] + ei * kd / (cs * ki)).abs() < 1e-2, "component {c}");
    }
    eprintln!("PID against the matrix exponential: {worst:e}");
    assert!(worst < 1e-9, "{worst:e}");
}

#[test]
fn pid_reaches_the_target_under_h_where_the_literal_pd_keeps_its_offset() {
    use flexarm::control::Pid;
    let (arm, target) = fig5();
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let mut pd = Pd::new(K1, K2, &target).unwrap();
    let offset = pd.offset_equilibrium(&arm, &h).unwrap();
    let pd_end = run(&arm, &h, &mut pd, 20.0);
    let mut pid = Pid::new(K1, K2, 30.0, &target).unwrap();
    let pid_end = run(&arm, &h, &mut pid, 20.0);
    let last = pd_end.len() - 1;
    for i in 0..2 {
        // The PD rests at its offset equilibrium (Newton's method on the static balance),
        // far from the target; the PID at the target.
        assert!((pd_end.kappa(last, i) - offset[i]).norm() < 1e-6);
        assert!((offset[i] - target[i]).norm() > 1e-2);
        assert!((pid_end.kappa(last, i) - target[i]).norm() < 1e-5, "{}", (pid_end.kappa(last, i) - target[i]).norm());
    }
}

#[test]
fn a_law_with_states_is_never_run_as_its_static_part() {
    use flexarm::control::{Pid, static_equilibrium};
    use flexarm::platform::{PlatformConfig, Rig};
    let (arm, target) = fig5();
    let pid = Pid::new(K1, K2, 30.0, &target).unwrap();
    // Where only the static torque could be evaluated, the law is refused.
    assert!(matches!(static_equilibrium(&arm, &NoH, &pid, &target), Err(Error::Unsupported(_))));
    assert!(matches!(Rig::new(&arm, &pid, PlatformConfig::default()), Err(Error::Unsupported(_))));
    // Where the loop runs, the states are part of it: (κ, κ̇, z) of length 4N + 2N.
    let sys = flexarm::ClosedLoop::new(&arm, &NoH, &pid).unwrap();
    assert_eq!(flexarm::integrate::OdeSystem::dim(&sys), 12);
    // A sampled law needs the simulation's sample clock.
    let sampled = Sampled::new(Pd::new(K1, K2, &target).unwrap(), 0.01).unwrap();
    assert!(matches!(flexarm::ClosedLoop::new(&arm, &NoH, &sampled), Err(Error::Unsupported(_))));
}

#[test]
fn the_loop_certificate_refuses_a_pid_and_the_rig_naming_what_it_cannot_cover() {
    use flexarm::control::{Pid, Sampled};
    use flexarm::platform::{PlatformConfig, Rig};
    use flexarm::stability::{LoopCertifier, LoopUncertainty};
    let (arm, target) = fig5();
    let pid = Pid::new(K1, K2, 30.0, &target).unwrap();
    let sampled_pid = Sampled::new(pid.clone(), 0.002).unwrap();
    let pd = Pd::new(K1, K2, &target).unwrap();
    let rig = Rig::new(&arm, &pd, PlatformConfig::ideal(0.002)).unwrap();
    for (law, names) in
        [(&pid as &dyn Controller, "PID"), (&sampled_pid as &dyn Controller, "PID"), (&rig as &dyn Controller, "rig")]
    {
        let cert = LoopCertifier::new(&arm, &NoH, law, LoopUncertainty::model()).unwrap().certify().unwrap();
        assert!(!cert.certified, "{names}");
        let reason = cert.reason.unwrap_or_default();
        assert!(reason.contains(names), "{names}: {reason}");
    }
}
