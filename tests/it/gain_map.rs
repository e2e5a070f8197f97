//! A scenario's gain map: the certificate of the loop as configured at every grid point,
//! and the flag on the idealised columns where they are not about the run.

use flexarm::prelude::*;
use flexarm::scenario::{Format, Scenario};
use flexarm::stability::{Assumption, ConfiguredCertificate};

use crate::cli::{flexarm, stderr};
use crate::common;

/// From a review of the robust path: open-loop unstable segments (EI* = −1), a torque
/// limit of 1 and a start far from the target; only a local certificate exists, and the
/// start lies outside it.
fn saturated_far_start(k1: f64, k2: f64) -> Scenario {
    let text = format!(
        "segments = 2\nt_end = 5.0\n[plant]\nlength = 2.0\nelastic = 2.0\nstiffness = 2.0\n\
         [target]\nkappa = [[-0.2, -0.1], [-0.2, -0.1]]\n[initial]\nkappa = [[3.0, 3.0], [3.0, 3.0]]\n\
         [controller]\nlaw = \"pd-feedforward\"\nk1 = {k1}\nk2 = {k2}\ntorque_limit = 1.0\n"
    );
    Scenario::parse(&text, Format::Toml).unwrap()
}

/// Gravity (its own bound η1 = 8.09) with a stated bound that leaves it out (`scale = 0`).
fn gravity_outside_the_bound() -> Scenario {
    let text = "segments = 2\nt_end = 5.0\n[target]\nkappa = [[-0.2, -0.1], [-0.2, -0.1]]\n\
                [controller]\nlaw = \"pd-feedforward\"\nk1 = 2.0\nk2 = 1.0\n[h]\nmodel = \"gravity\"\ng = 10.0\n\
                [uncertainty]\nscale = 0.0\n";
    Scenario::parse(text, Format::Toml).unwrap()
}

fn built_in(name: &str) -> Scenario {
    Scenario::built_in(name).unwrap()
}

/// fig5 with every torque clamped at 6 N·m (a sector certificate).
fn torque_limited_fig5() -> Scenario {
    let mut s = built_in("fig5");
    s.controller.torque_limit = Some(6.0);
    s
}

#[test]
fn where_the_configured_run_falls_away_the_map_certifies_nothing_and_flags_the_idealised_rate() {
    // The idealised checks rate the unsaturated loop with the stated bound; the runs below
    // fall away, so any rate for them would be a false promise.
    let (k1, k2) = (0.622321152868073, 0.0);
    let cases = [
        (saturated_far_start(k1, k2), (k1, k2), Assumption::NO_SATURATION, "outside the certified region"),
        (gravity_outside_the_bound(), (2.0, 1.0), Assumption::H_IN_BOUND, "outside the stated uncertainty bound"),
    ];
    for (scenario, (a, b), broken, why) in cases {
        assert!(common::final_distance(&scenario) > 1.0, "{broken}: the configured run does fall away");
        let point = scenario.gain_point(a, b).unwrap();
        let c = point.configured.expect("a scenario's map carries its configured loop");
        assert!(point.best_rate > 0.0, "{broken}: the idealised columns certify ({})", point.best_rate);
        assert!(!c.applies_to_configured_loop && c.violated.iter().any(|v| v == broken), "{broken}: {:?}", c.violated);
        assert_eq!((c.certificate, c.rate, c.v_inf), (ConfiguredCertificate::Loop, None, None), "{broken}");
        assert!(c.reason.as_deref().is_some_and(|r| r.contains(why)), "{broken}: {:?}", c.reason);
    }
}

#[test]
fn at_every_certified_grid_point_the_configured_run_stays_inside_the_claimed_envelope() {
    // fig5 (the idealised loop itself), fig5-bench (h unbalanced by the linear feedforward:
    // an offset, v_inf > 0) and the torque-limited fig5 (a sector bound), on a 3 × 3 grid
    // around the paper's gains. Each certified point's claim V(t) ≤ gain·e^(−rate t)·V(0) +
    // v_inf is checked along the run of the scenario at those gains (dopri5 at 1e-10).
    let (k1s, k2s) = ([5.0, 20.0, 40.0], [2.0, 8.0, 14.0]);
    let cases = [
        ("fig5", built_in("fig5"), true),
        ("fig5-bench", built_in("fig5-bench"), false),
        ("torque-limited fig5", torque_limited_fig5(), false),
    ];
    for (name, scenario, idealised_applies) in cases {
        let map = scenario.gain_map(&k1s, &k2s).unwrap();
        let mut certified = 0;
        for point in &map.points {
            let case = format!("{name} at ({}, {})", point.k1, point.k2);
            let c = point.configured.as_ref().unwrap();
            assert_eq!(c.applies_to_configured_loop, idealised_applies, "{case}: {:?}", c.violated);
            let mut at = scenario.with_gains(point.k1, point.k2).prepare().unwrap();
            let cert = at.loop_certifier().unwrap().certify().unwrap();
            assert_eq!(c.rate, cert.certified.then_some(cert.rate), "{case}: the map's rate is that loop's");
            if cert.certified {
                certified += 1;
                let (arm, h, start) = (&at.arm, &*at.h, at.initial.clone());
                let dt = at.controller.sample_period().map_or(0.01, |t| t / 4.0);
                let run = Simulation::new(arm, h, &mut *at.controller)
                    .integrator(ExplicitRk::dopri5(1e-10, 1e-13).unwrap())
                    .time_span(0.0, 6.0)
                    .output_interval(dt)
                    .initial_state(start)
                    .run()
                    .and_then(|r| r.completed())
                    .unwrap();
                // Once the envelope has fallen below 1e-12 V(0) the run's own error (its
                // tolerances) is larger than what is left to check.
                let v0 = cert.value(run.state(0)).unwrap();
                for (k, &t) in run.times().iter().enumerate() {
                    let (v, bound) = (cert.value(run.state(k)).unwrap(), cert.envelope(v0, t));
                    assert!(v <= bound * (1.0 + 1e-6) + 1e-12 * v0, "{case}: V({t}) = {v:e} > {bound:e}");
                }
            }
        }
        assert!(certified >= 6, "{certified} of 9 certified");
    }
}

#[test]
fn a_scenario_with_a_parameter_box_is_covered_by_its_robust_certificate() {
    let text =
        format!("{}\n[uncertainty]\ninertia = [0.04, 0.07]\nstiffness = [1.6, 2.4]\n", built_in("fig5").to_toml());
    let scenario = Scenario::parse(&text, Format::Toml).unwrap();
    for (k1, k2) in [(20.0, 8.0), (5.0, 2.0)] {
        let c = scenario.gain_point(k1, k2).unwrap().configured.unwrap();
        let robust = scenario.with_gains(k1, k2).robust_certificate().unwrap();
        assert_eq!(c.certificate, ConfiguredCertificate::Robust);
        assert!(robust.certified);
        assert_eq!((c.rate, c.v_inf), (Some(robust.rate), Some(robust.v_inf)), "({k1}, {k2})");
    }
}

#[test]
fn the_cli_map_says_when_its_idealised_columns_are_not_about_the_run() {
    let column = |csv: &str, name: &str| -> Vec<String> {
        let mut lines = csv.lines();
        let at = lines.next().unwrap().split(',').position(|h| h == name).unwrap();
        lines.map(|l| l.split(',').nth(at).unwrap().to_owned()).collect()
    };
    let hold = Some("assume continuous-time control, which the configured loop does not meet");
    for (name, applies, note) in [("fig5", "true", None), ("platform", "false", hold)] {
        let o = flexarm(&["gain-map", name, "--k1", "10:20:2", "--k2", "4:8:2"], None);
        assert!(o.status.success(), "{}", stderr(&o));
        let csv = String::from_utf8(o.stdout.clone()).unwrap();
        assert!(column(&csv, "applies_to_configured_loop").iter().all(|v| v == applies), "{name}: {csv}");
        assert!(column(&csv, "configured_certificate").iter().all(|v| v == "loop"), "{name}");
        assert!(column(&csv, "configured_rate").iter().all(|v| v.parse::<f64>().is_ok_and(|r| r > 0.0)), "{name}");
        match note {
            None => assert!(stderr(&o).is_empty(), "{name}: {}", stderr(&o)),
            Some(broken) => {
                let e = stderr(&o);
                assert!(e.lines().count() == 1 && e.contains(broken) && e.contains("configured_rate"), "{e}");
            }
        }
    }
    // A refusal is one quoted field, and JSON carries the same configured loop.
    let dir = crate::common::scratch_dir("gain-map");
    let path = dir.join("far.toml");
    std::fs::write(&path, saturated_far_start(1.0, 0.5).to_toml()).unwrap();
    let o = flexarm(&["gain-map", path.to_str().unwrap(), "--k1", "1:1:1", "--k2", "0.5:0.5:1"], None);
    let csv = String::from_utf8(o.stdout).unwrap();
    let row = csv.lines().nth(1).unwrap();
    assert!(
        row.contains(",false,loop,,,\"") && row.ends_with('"') && row.contains("outside the certified region"),
        "{row}"
    );
    let json = dir.join("far.json");
    let o = flexarm(
        &["gain-map", path.to_str().unwrap(), "--k1", "1:1:1", "--k2", "0.5:0.5:1", "--out", json.to_str().unwrap()],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let c = &doc["points"][0]["configured"];
    assert!(c["applies_to_configured_loop"] == false && c["rate"].is_null() && c["certificate"] == "loop", "{c}");
    assert!(c["reason"].as_str().is_some_and(|r| r.contains("outside the certified region")), "{c}");
}

#[test]
fn a_shard_written_under_other_columns_is_redone_not_taken_as_complete() {
    let dir = crate::common::scratch_dir("gain-map-shard");
    let out = dir.join("part0.csv");
    let args = ["gain-map", "fig5", "--k1", "1:2:2", "--k2", "1:2:2", "--shard", "0/2", "--out", out.to_str().unwrap()];
    let run = || flexarm(&args, None);
    assert!(run().status.success());
    let fresh = std::fs::read_to_string(&out).unwrap();
    assert!(stderr(&run()).contains("is complete"), "an untouched shard is not redone");
    // What the previous binary (same version number) wrote: the frozen columns only, and a
    // manifest without `columns`.
    let old: String = fresh.lines().map(|l| l.split(',').take(8).collect::<Vec<_>>().join(",") + "\n").collect();
    std::fs::write(&out, old).unwrap();
    let manifest = dir.join("part0.csv.manifest.json");
    let mut m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    m.as_object_mut().unwrap().remove("columns").expect("the manifest records the columns");
    std::fs::write(&manifest, m.to_string()).unwrap();
    let again = run();
    assert!(again.status.success() && !stderr(&again).contains("is complete"), "{}", stderr(&again));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), fresh, "redone with today's columns");
}

#[test]
fn a_fixed_step_that_blows_up_on_the_loop_refuses_its_certificate_and_both_commands_say_what_is_checked() {
    // From a review: rk4 at dt = 0.01 s follows fig5's loop at k2 = 8 but blows up at
    // k2 = 100, where the exact flow is certified. One rk4 step on the PD loop's block
    // (fast eigenvalue about −409 /s there: z ≈ −4.1, outside rk4's region, which ends at
    // −2.79 on the real axis) now refuses.
    let mut s = built_in("fig5");
    s.integrator.method = flexarm::scenario::IntegratorKind::Rk4;
    s.integrator.dt = 0.01;
    for (k2, falls_away) in [(8.0, false), (100.0, true)] {
        let at = s.with_gains(20.0, k2);
        assert_eq!(common::final_distance(&at) > 1.0, falls_away, "k2 = {k2}: the run");
        let cert = at.prepare().unwrap().loop_certifier().unwrap().certify().unwrap();
        assert_eq!(cert.certified, !falls_away, "k2 = {k2}: {:?}", cert.reason);
        let c = s.gain_point(20.0, k2).unwrap().configured.unwrap();
        assert_eq!(c.rate.is_some(), !falls_away, "k2 = {k2}: the map");
        if falls_away {
            let why = c.reason.unwrap();
            assert!(why.contains("rk4 at dt = 0.01 s") && why.contains("grows the error"), "{why}");
            assert!(cert.violated.iter().any(|v| v == Assumption::EXACT_INTEGRATION));
        }
    }
    // From the second review: the h-term's damping (μ = −0.6, 48 /s more at the
    // acceleration) pushes the loop out of rk4's region at k2 = 64, where the PD block
    // alone is inside it; and a parameter box's robust certificate runs the same check at
    // its corners (inertia 0.04 is stiffer than the nominal 0.05).
    let mut viscous = s.with_gains(20.0, 64.0);
    viscous.h = flexarm::scenario::HSpec::SineViscous { a: 0.0, mu: -0.6 };
    let mut boxed = s.with_gains(20.0, 100.0);
    boxed.uncertainty.get_or_insert_with(Default::default).inertia = Some([0.04, 0.07]);
    for (case, scenario) in [("viscous h", &viscous), ("box", &boxed)] {
        assert!(common::final_distance(scenario) > 1.0, "{case}: the fixed-step run falls away");
        let c = scenario.gain_point(20.0, scenario.controller.k2.uniform().unwrap()).unwrap().configured.unwrap();
        assert!(
            c.rate.is_none() && c.reason.as_deref().is_some_and(|r| r.contains("grows the error")),
            "{case}: {c:?}"
        );
    }
    let dir = crate::common::scratch_dir("gain-map-rk4");
    let path = dir.join("rk4.toml");
    std::fs::write(&path, s.to_toml()).unwrap();
    let p = path.to_str().unwrap();
    for args in [&["gain-map", p, "--k1", "20:20:1", "--k2", "8:100:2"][..], &["certify", p]] {
        let o = flexarm(args, None);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(stderr(&o).contains("fixed-step rk4 at dt = 0.01 s is checked only for stability"), "{}", stderr(&o));
    }
}
