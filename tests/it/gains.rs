//! Per-segment, per-component diagonal gains `K1 = diag(k_1θ^i, k_1q^i)`,
//! `K2 = diag(k_2θ^i, k_2q^i)` (eq. 15): the laws, the closed loop and their errors.

use flexarm::control::Gains;
use flexarm::integrate::OdeSystem;
use flexarm::prelude::*;
use flexarm::{ClosedLoop, Error};

use crate::common::second_order;

fn run(arm: &Arm, h: &dyn HModel, c: &mut dyn Controller, start: ArmState, t_end: f64) -> Trajectory {
    Simulation::new(arm, h, c)
        .integrator(ExplicitRk::dopri5(1e-11, 1e-13).unwrap())
        .time_span(0.0, t_end)
        .output_interval(0.05)
        .initial_state(start)
        .run()
        .unwrap()
        .completed()
        .unwrap()
}

#[test]
fn per_component_pd_on_one_segment_follows_two_scalar_closed_forms() {
    // θ gets (k1, k2) = (30, 2) (underdamped), q gets (5, 12) (overdamped): each component's
    // error obeys its own I_p ë + (b + c*k2) ė + (EI* + c*k1) e = 0 (eq. 12, h = 0).
    let arm = Arm::paper(1).unwrap();
    let s = arm.segments()[0];
    let gains = Gains::per_component(&[[30.0, 5.0]], &[[2.0, 12.0]]).unwrap();
    let target = [Vector2::new(-0.2, 0.1)];
    let mut law = PdFeedforward::with_gains(&arm, gains.clone(), &target, &NoH).unwrap();
    let start = ArmState::new(&[Vector2::new(0.1, -0.3)], &[Vector2::new(0.5, 0.0)]).unwrap();
    let traj = run(&arm, &NoH, &mut law, start.clone(), 3.0);
    let ip = s.inertia_density();
    let pairs = [(30.0, 2.0), (5.0, 12.0)];
    let disc: Vec<f64> = pairs
        .iter()
        .map(|&(k1, k2)| {
            let (a0, a1) =
                ((s.effective_stiffness() + s.input_gain() * k1) / ip, (s.damping() + s.input_gain() * k2) / ip);
            0.25 * a1 * a1 - a0
        })
        .collect();
    assert!(disc[0] < 0.0 && disc[1] > 0.0, "one underdamped and one overdamped component: {disc:?}");
    for (row, &t) in traj.times().iter().enumerate() {
        for (c, &(k1, k2)) in pairs.iter().enumerate() {
            let a0 = (s.effective_stiffness() + s.input_gain() * k1) / ip;
            let a1 = (s.damping() + s.input_gain() * k2) / ip;
            let (e, de) = second_order(a0, a1, start.kappa(0)[c] - target[0][c], start.dkappa(0)[c], t);
            let (got, dgot) = (traj.kappa(row, 0)[c] - target[0][c], traj.dkappa(row, 0)[c]);
            assert!((got - e).abs() < 1e-8 && (dgot - de).abs() < 1e-7, "t = {t}, component {c}: {got} vs {e}");
        }
    }
    // The literal law's rest point is per component c*k1 κ_d / (EI* + c*k1) (h = 0).
    let pd = Pd::with_gains(gains, &target).unwrap();
    let eq = pd.offset_equilibrium(&arm, &NoH).unwrap();
    for (c, &(k1, _)) in pairs.iter().enumerate() {
        let expected = s.input_gain() * k1 * target[0][c] / (s.effective_stiffness() + s.input_gain() * k1);
        assert!((eq[0][c] - expected).abs() < 1e-12, "component {c}: {} vs {expected}", eq[0][c]);
    }
}

#[test]
fn scalar_gains_written_as_rows_simulate_bit_for_bit_like_scalars() {
    let arm = Arm::paper(3).unwrap();
    let target = [Vector2::new(-PI / 14.0, -PI / 24.0); 3];
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let mut scalar = PdFeedforward::new(&arm, 20.0, 8.0, &target, &h).unwrap();
    let rows = Gains::per_component(&[[20.0, 20.0]; 3], &[[8.0, 8.0]; 3]).unwrap();
    let mut by_rows = PdFeedforward::with_gains(&arm, rows, &target, &h).unwrap();
    let start = ArmState::at_rest(3);
    let a = run(&arm, &h, &mut scalar, start.clone(), 2.0);
    let b = run(&arm, &h, &mut by_rows, start, 2.0);
    assert_eq!(a, b);
    let mut literal = Pd::new(20.0, 8.0, &target).unwrap();
    let mut literal_rows = Pd::with_gains(Gains::per_segment(&[20.0; 3], &[8.0; 3]).unwrap(), &target).unwrap();
    assert_eq!(
        run(&arm, &h, &mut literal, ArmState::at_rest(3), 1.0),
        run(&arm, &h, &mut literal_rows, ArmState::at_rest(3), 1.0)
    );
}

/// The law without its linear-law description: the closed loop then takes the general
/// (unfused) right-hand side.
struct Opaque<'a>(&'a dyn Controller);

impl Controller for Opaque<'_> {
    fn torque(&self, t: f64, kappa: &[f64], dkappa: &[f64], state: &[f64], tau: &mut [f64]) {
        self.0.torque(t, kappa, dkappa, state, tau);
    }
}

#[test]
fn per_component_gains_give_the_same_rhs_fused_and_general_on_uniform_and_nonuniform_arms() {
    let long = Segment::new(SegmentParams { length: 0.7, ..SegmentParams::default() }).unwrap();
    let arms = [Arm::paper(3).unwrap(), Arm::new(vec![Segment::default(), long, Segment::default()]).unwrap()];
    let h = SineViscous::new(-0.3, -0.1).unwrap();
    let target = [Vector2::new(-0.2, 0.1), Vector2::new(0.05, -0.1), Vector2::new(0.3, 0.0)];
    let gains =
        Gains::per_component(&[[20.0, 12.0], [15.0, 18.0], [9.0, 9.0]], &[[8.0, 3.0], [6.0, 7.0], [2.0, 2.0]]).unwrap();
    let y: Vec<f64> = (0..12).map(|k| 0.1 * (k as f64 - 5.5)).collect();
    for arm in &arms {
        let ff = PdFeedforward::with_gains(arm, gains.clone(), &target, &h).unwrap();
        let pd = Pd::with_gains(gains.clone(), &target).unwrap();
        for law in [&ff as &dyn Controller, &pd] {
            let opaque = Opaque(law);
            let mut fused = ClosedLoop::new(arm, &h, law).unwrap();
            let mut general = ClosedLoop::new(arm, &h, &opaque).unwrap();
            let (mut a, mut b) = (vec![0.0; 12], vec![0.0; 12]);
            fused.rhs(0.0, &y, &mut a);
            general.rhs(0.0, &y, &mut b);
            assert_eq!(a, b);
            // And both equal eq. (2) with the per-component PD torque written out here.
            let mut tau = vec![0.0; 6];
            law.torque(0.0, &y[..6], &y[6..], &[], &mut tau);
            for k in 0..6 {
                let (i, c) = (k / 2, k % 2);
                let (g1, g2) = (gains.k1()[k], gains.k2()[k]);
                let ff_k = law.linear_law().unwrap().feedforward.map_or(0.0, |f| f[k]);
                assert_eq!(tau[k], -g1 * (y[k] - target[i][c]) - g2 * y[6 + k] + ff_k);
                let s = arm.segments()[i];
                let hk = -0.3 * (s.length() * y[k]).sin() - 0.1 * y[6 + k];
                let acc = (s.input_gain() * tau[k] + 2.0 / s.length() * hk
                    - s.damping() * y[6 + k]
                    - s.effective_stiffness() * y[k])
                    / s.inertia_density();
                assert!((a[6 + k] - acc).abs() < 1e-12 * (1.0 + acc.abs()), "component {k}: {} vs {acc}", a[6 + k]);
            }
        }
    }
}

#[test]
fn gain_errors_name_the_entry_and_the_value() {
    let bad = Gains::per_component(&[[20.0, 20.0], [15.0, -1.0]], &[[8.0, 8.0]; 2]).unwrap_err();
    assert!(
        matches!(&bad, Error::InvalidParameter { field, value, .. } if field == "k1[1].q" && *value == -1.0),
        "{bad}"
    );
    let bad = Gains::per_component(&[[20.0, 20.0]], &[[f64::NAN, 8.0]]).unwrap_err();
    assert!(matches!(&bad, Error::InvalidParameter { field, .. } if field == "k2[0].theta"), "{bad}");
    let bad = Gains::per_segment(&[20.0, -3.0], &[8.0, 8.0]).unwrap_err();
    assert!(matches!(&bad, Error::InvalidParameter { field, .. } if field == "k1[1]"), "{bad}");
    let bad = Gains::per_component(&[[20.0, 20.0]; 2], &[[8.0, 8.0]]).unwrap_err();
    assert!(matches!(&bad, Error::DimensionMismatch { field, expected: 2, found: 1 } if field == "k2"), "{bad}");
    let bad = Gains::uniform(2, -1.0, 8.0).unwrap_err();
    assert!(matches!(&bad, Error::InvalidParameter { field, .. } if field == "k1"), "{bad}");
    let target = [Vector2::new(0.0, 0.0); 2];
    let bad = Pd::with_gains(Gains::uniform(3, 1.0, 1.0).unwrap(), &target).unwrap_err();
    assert!(matches!(&bad, Error::DimensionMismatch { field, expected: 2, found: 3 } if field == "gains"), "{bad}");
}

mod certificates {
    use flexarm::control::Gains;
    use flexarm::prelude::*;
    use flexarm::stability::{Adversary, Certifier, LoopCertifier, LoopUncertainty};

    fn two_segments() -> Arm {
        let long =
            Segment::new(SegmentParams { length: 0.6, inertia_density: 0.07, ..SegmentParams::default() }).unwrap();
        Arm::new(vec![Segment::default(), long]).unwrap()
    }

    #[test]
    fn per_segment_tight_certificate_without_uncertainty_is_the_worst_of_each_segment_alone() {
        // With η = 0 the segments decouple exactly: the arm's rate is the slowest segment's.
        let arm = two_segments();
        let pairs = [(20.0, 8.0), (12.0, 3.0)];
        let gains = Gains::per_segment(&[20.0, 12.0], &[8.0, 3.0]).unwrap();
        let bound = UncertaintyBound::both(0.0, 0.0).unwrap();
        let joint = Certifier::with_gains(&arm, &gains, bound).unwrap().tight().unwrap();
        assert!(joint.certified);
        assert_eq!(joint.gains, gains);
        let alone: Vec<_> = (0..2)
            .map(|i| {
                let one = Arm::new(vec![arm.segments()[i]]).unwrap();
                Certifier::with_bound(&one, pairs[i].0, pairs[i].1, bound).unwrap().tight().unwrap().rate
            })
            .collect();
        let worst = alone.iter().copied().fold(f64::INFINITY, f64::min);
        assert!((joint.rate - worst).abs() <= 1e-6 * worst, "joint {} vs alone {alone:?}", joint.rate);
        // Independent: the slowest pole of each segment's own loop, −max Re λ, bounds rate/2
        // from above, and the tight check comes within 0.1 % of it without uncertainty.
        for (i, &(k1, k2)) in pairs.iter().enumerate() {
            let (rate, bound) = (alone[i], 2.0 * crate::common::loop_decay(&arm.segments()[i], k1, k2));
            assert!(rate <= bound * (1.0 + 1e-12) && rate >= 0.999 * bound, "segment {i}: {rate} vs {bound}");
        }
        // Segment 1 at segment 0's gains is another loop: the joint check must see it.
        let uniform = Certifier::with_bound(&arm, 20.0, 8.0, bound).unwrap().tight().unwrap();
        assert!((uniform.rate - joint.rate).abs() > 1e-3, "{} vs {}", uniform.rate, joint.rate);
    }

    #[test]
    fn per_segment_tight_certificate_under_a_stacked_bound_holds_against_its_adversary() {
        // Under a stacked bound one Δh serves the whole arm: the arm's rate can only be at or
        // below each segment's own, and the certificate must hold for the hardest h of its P.
        let arm = two_segments();
        let pairs = [(20.0, 8.0), (12.0, 3.0)];
        let gains = Gains::per_segment(&[20.0, 12.0], &[8.0, 3.0]).unwrap();
        let bound = UncertaintyBound::both(1.0, 0.3).unwrap();
        let joint = Certifier::with_gains(&arm, &gains, bound).unwrap().tight().unwrap();
        assert!(joint.certified);
        for (i, &(k1, k2)) in pairs.iter().enumerate() {
            let one = Arm::new(vec![arm.segments()[i]]).unwrap();
            let alone = Certifier::with_bound(&one, k1, k2, bound).unwrap().tight().unwrap().rate;
            assert!(joint.rate <= alone * (1.0 + 1e-9), "segment {i}: joint {} > alone {alone}", joint.rate);
        }
        let target = [Vector2::new(-0.2, 0.1), Vector2::new(0.15, -0.05)];
        let adversary = Adversary::new(&joint, &arm, &target).unwrap();
        let mut law = PdFeedforward::with_gains(&arm, gains, &target, &NoH).unwrap();
        let start =
            ArmState::new(&[Vector2::new(0.1, -0.3), Vector2::new(-0.2, 0.0)], &[Vector2::new(0.5, 0.0); 2]).unwrap();
        let run = Simulation::new(&arm, &adversary, &mut law)
            .integrator(ExplicitRk::dopri5(1e-10, 1e-12).unwrap())
            .time_span(0.0, 2.0)
            .initial_state(start)
            .run()
            .unwrap()
            .completed()
            .unwrap();
        assert!(joint.envelope(&run, &target).unwrap().holds(1e-6));
    }

    #[test]
    fn per_component_gains_are_certified_by_the_sound_checks_and_the_loop_certificate_and_refused_by_the_printed_one() {
        let arm = Arm::paper(2).unwrap();
        let gains = Gains::per_component(&[[20.0, 15.0], [20.0, 20.0]], &[[8.0, 8.0]; 2]).unwrap();
        let bound = UncertaintyBound::both(1.0, 0.3).unwrap();
        let [printed, corrected, tight] = Certifier::with_gains(&arm, &gains, bound).unwrap().all().unwrap();
        assert!(!printed.certified, "{printed:?}");
        assert!(corrected.certified && tight.certified);
        assert_eq!(tight.lyapunov.len(), 4, "one P per component");
        let target = [Vector2::new(-0.2, 0.1); 2];
        let law = PdFeedforward::with_gains(&arm, gains, &target, &NoH).unwrap();
        let cert = LoopCertifier::new(&arm, &NoH, &law, LoopUncertainty::model()).unwrap().certify().unwrap();
        assert!(cert.certified, "{:?}", cert.reason);
        assert_ne!(cert.p[0][0], cert.p[0][1]);
    }
}

mod scenarios {
    use flexarm::control::Gains;
    use flexarm::scenario::{Format, GainSpec, Scenario};

    use crate::cli::{assert_bad_input, flexarm, scratch};

    /// fig5 with `k1`, `k2` lines replaced.
    fn fig5_with(k1: &str, k2: &str) -> String {
        let text = Scenario::built_in("fig5").unwrap().to_toml();
        let lines: Vec<String> = text
            .lines()
            .map(|l| match l.split('=').next().map(str::trim) {
                Some("k1") => format!("k1 = {k1}"),
                Some("k2") => format!("k2 = {k2}"),
                _ => l.to_owned(),
            })
            .collect();
        lines.join("\n") + "\n"
    }

    #[test]
    fn gain_rows_round_trip_through_toml_and_json_and_prepare_as_per_component_gains() {
        let text = fig5_with("[[20.0, 20.0], [15.0, 18.0]]", "[[8.0, 8.0], [6.0, 7.0]]");
        let s = Scenario::parse(&text, Format::Toml).unwrap();
        assert_eq!(s.controller.k1, GainSpec::Rows(vec![[20.0, 20.0], [15.0, 18.0]]));
        assert_eq!(Scenario::parse(&s.to_toml(), Format::Toml).unwrap(), s);
        let json = serde_json::to_string(&s).unwrap();
        assert_eq!(Scenario::parse(&json, Format::Json).unwrap(), s);
        let expected = Gains::per_component(&[[20.0, 20.0], [15.0, 18.0]], &[[8.0, 8.0], [6.0, 7.0]]).unwrap();
        assert_eq!(s.prepare().unwrap().gains, expected);
        // A number stays a number, and prepares as the uniform gains.
        let plain = Scenario::built_in("fig5").unwrap();
        assert_eq!(plain.controller.k1, GainSpec::Uniform(20.0));
        assert_eq!(plain.prepare().unwrap().gains, Gains::uniform(2, 20.0, 8.0).unwrap());
        assert!(plain.to_toml().contains("k1 = 20.0"));
    }

    #[test]
    fn bad_gain_rows_exit_2_naming_the_key() {
        let cases = [
            (fig5_with("[[20.0, 20.0]]", "8.0"), "controller.k1", "has 1 rows, expected 2"),
            (fig5_with("[[20.0, 20.0], [1.0, 1.0], [2.0, 2.0]]", "8.0"), "controller.k1[2]", "has 3 rows, expected 2"),
            (fig5_with("20.0", "[[8.0, 8.0], [6.0, 7.0, 1.0]]"), "controller.k2[1]", "expected 2 numbers"),
            (fig5_with("[[20.0, 20.0], [-1.0, 18.0]]", "8.0"), "controller.k1[1][0]", "must be finite and >= 0"),
            (fig5_with("\"fast\"", "8.0"), "controller.k1", "a number, or an array of [theta, q] rows"),
        ];
        for (i, (text, key, why)) in cases.iter().enumerate() {
            let path = scratch(&format!("gain-rows-{i}.toml"), text);
            for cmd in ["simulate", "certify"] {
                let o = flexarm(&[cmd, path.to_str().unwrap()], None);
                assert_bad_input(&o, &[key, why]);
            }
        }
    }

    #[test]
    fn gain_map_refuses_gain_rows_and_simulate_and_certify_take_them() {
        let text = fig5_with("[[20.0, 20.0], [12.0, 12.0]]", "[[8.0, 8.0], [3.0, 3.0]]");
        let path = scratch("gain-rows-ok.toml", &text);
        let p = path.to_str().unwrap();
        let o = flexarm(&["gain-map", p, "--k1", "1:10:2", "--k2", "1:10:2"], None);
        assert_bad_input(&o, &["controller.k1", "gain-map sweeps one scalar gain"]);
        let o = flexarm(&["simulate", p], None);
        assert!(o.status.success(), "{}", crate::cli::stderr(&o));
        let o = flexarm(&["certify", p, "--json"], None);
        assert!(o.status.success(), "{}", crate::cli::stderr(&o));
        let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(doc["gains"]["k1"], serde_json::json!([[20.0, 20.0], [12.0, 12.0]]));
        assert_eq!(doc["gains"]["k2"], serde_json::json!([[8.0, 8.0], [3.0, 3.0]]));
        assert_eq!(doc["loop"]["certified"], serde_json::json!(true), "{doc}");
        // Per-component gains: simulate runs, certify certifies them end to end (the printed
        // conditions, stated for k_theta = k_q, are not evaluated).
        let text = fig5_with("[[20.0, 30.0], [20.0, 30.0]]", "8.0");
        let path = scratch("gain-rows-component.toml", &text);
        let o = flexarm(&["simulate", path.to_str().unwrap()], None);
        assert!(o.status.success(), "{}", crate::cli::stderr(&o));
        let o = flexarm(&["certify", path.to_str().unwrap(), "--json"], None);
        assert!(o.status.success(), "{}", crate::cli::stderr(&o));
        let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(doc["gains"]["k1"], serde_json::json!([[20.0, 30.0], [20.0, 30.0]]));
        assert_eq!(doc["printed"]["holds"], serde_json::json!(false), "{doc}");
        for check in ["corrected", "tight"] {
            assert_eq!(doc[check]["certified"], serde_json::json!(true), "{check}: {doc}");
        }
        let p = &doc["tight"]["p_segments"][0];
        assert_ne!(p[0], p[1], "P_theta and P_q differ: {doc}");
        assert_eq!(doc["loop"]["certified"], serde_json::json!(true), "{doc}");
        let lp = &doc["loop"]["p"][0];
        assert_ne!(lp[0], lp[1], "{doc}");
        let o = flexarm(&["certify", path.to_str().unwrap()], None);
        assert!(o.status.success(), "{}", crate::cli::stderr(&o));
        let text = String::from_utf8(o.stdout).unwrap();
        assert!(text.contains("P/lambda_max = theta [["), "{text}");
    }
}
