//! The paper's scenarios (Figs. 5, 6, 8–9): their physics against closed forms, and the
//! figure files the examples write (valid, non-trivial SVG and PNG).

#[path = "../../examples/common/mod.rs"]
mod plotting;

use std::path::{Path, PathBuf};

use flexarm::kinematics::Backbone;
use flexarm::paper::{KappaQ, PaperScenario, StepMetrics};
use flexarm::prelude::*;
use nalgebra::Vector3;
use plotting::{Figure, PALETTE, Run};

/// Poles `p1 > p2` (both real here) of `I_p s² + (b + c*k2) s + (EI* + c*k1)`, the closed
/// loop of eq. (2) with PD + feedforward and `h = 0`, per component.
fn closed_loop_poles(sc: &PaperScenario) -> (f64, f64) {
    let s = sc.arm().segments()[0];
    let (k1, k2) = sc.gains();
    let a0 = (s.effective_stiffness() + s.input_gain() * k1) / s.inertia_density();
    let a1 = (s.damping() + s.input_gain() * k2) / s.inertia_density();
    let disc = (a1 * a1 - 4.0 * a0).sqrt();
    assert!(disc.is_finite(), "the default plant with the paper's gains is overdamped");
    ((-a1 + disc) / 2.0, (-a1 - disc) / 2.0)
}

/// The 2% settling time of the overdamped step response from rest,
/// `1 − x/x_d = (p2 e^{p1 t} − p1 e^{p2 t}) / (p2 − p1)`, by bisection.
fn analytic_settling_time(p1: f64, p2: f64) -> f64 {
    let remaining = |t: f64| (p2 * (p1 * t).exp() - p1 * (p2 * t).exp()) / (p2 - p1);
    let (mut lo, mut hi) = (0.0, 20.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if remaining(mid) > 0.02 { lo = mid } else { hi = mid }
    }
    hi
}

#[test]
fn fig5_both_segments_reach_the_same_curvature_on_target_with_feedforward() {
    for variant in [KappaQ::Text, KappaQ::Caption] {
        let sc = PaperScenario::fig5(variant).unwrap();
        let traj = sc.simulate(0.01).unwrap();
        let last = traj.len() - 1;
        assert!((traj.times()[last] - 10.0).abs() < 1e-12);
        for k in 0..traj.len() {
            assert!((traj.kappa(k, 0) - traj.kappa(k, 1)).norm() < 1e-12, "segments differ at t = {}", traj.times()[k]);
        }
        for (i, goal) in sc.target().iter().enumerate() {
            let err = (traj.kappa(last, i) - goal).norm();
            assert!(err < 1e-6, "{variant:?} segment {i}: error {err:e}");
        }
        assert_eq!(sc.target()[0], Vector2::new(-PI / 14.0, variant.value()));
    }
    assert_eq!(KappaQ::Text.value(), -PI / 24.0);
    assert_eq!(KappaQ::Caption.value(), -PI / 64.0);
}

#[test]
fn fig5_settling_time_and_overshoot_match_the_second_order_closed_form() {
    let sc = PaperScenario::fig5(KappaQ::Text).unwrap();
    let traj = sc.simulate(0.01).unwrap();
    let (p1, p2) = closed_loop_poles(&sc);
    let t_s = analytic_settling_time(p1, p2);
    // Default plant, k1 = 20, k2 = 8: poles −4.118 and −37.88 /s, t_s(2%) ≈ 0.98 s.
    assert!((p1 + 4.118).abs() < 1e-3, "slow pole {p1}");
    for pair in StepMetrics::of_trajectory(&traj, sc.target()).unwrap() {
        for m in pair {
            let measured = m.settling_time.expect("settles");
            // The metric reads the 0.01 s output grid: first sample inside the band.
            assert!(measured >= t_s - 1e-6 && measured <= t_s + 0.01 + 1e-6, "{measured} vs {t_s}");
            assert!(m.overshoot < 1e-9, "an overdamped loop does not overshoot: {}", m.overshoot);
            assert!(m.final_error < 1e-6);
        }
    }
}

#[test]
fn fig5_literal_pd_settles_at_the_offset_equilibrium() {
    // Without τ_d, eq. (15) on the linear plant rests at κ_ss = c*k1 κ_d / (EI* + c*k1).
    let sc = PaperScenario::fig5(KappaQ::Text).unwrap();
    let mut law = sc.literal_controller().unwrap();
    let traj = Simulation::new(sc.arm(), &NoH, &mut law).time_span(0.0, 10.0).run().unwrap().completed().unwrap();
    let s = sc.arm().segments()[0];
    let ratio = s.input_gain() * sc.gains().0 / (s.effective_stiffness() + s.input_gain() * sc.gains().0);
    for (i, goal) in sc.target().iter().enumerate() {
        assert!((traj.kappa(traj.len() - 1, i) - goal * ratio).norm() < 1e-6);
    }
}

#[test]
fn fig6_segment_two_bends_opposite_to_segment_one_and_the_tip_returns_vertical() {
    for variant in [KappaQ::Text, KappaQ::Caption] {
        let sc = PaperScenario::fig6(variant).unwrap();
        let traj = sc.simulate(0.01).unwrap();
        for k in 1..traj.len() {
            let (k1, k2) = (traj.kappa(k, 0), traj.kappa(k, 1));
            assert!(k1.x < 0.0 && k2.x > 0.0, "t = {}: κ_θ1 = {}, κ_θ2 = {}", traj.times()[k], k1.x, k2.x);
            assert!((k1.x + k2.x).abs() < 1e-12, "mirror-image bending");
            assert!(k1.y < 0.0 && (k1.y - k2.y).abs() < 1e-12, "same azimuth curvature");
        }
        let last = traj.len() - 1;
        for (i, goal) in sc.target().iter().enumerate() {
            assert!((traj.kappa(last, i) - goal).norm() < 1e-6);
        }
        // θ_tip = l(κ_θ1 + κ_θ2) = 0: the tip points straight up again, the S-shape of Fig. 6.
        let bb = Backbone::from_flat(sc.arm(), &traj.state(last)[..4]).unwrap();
        let tip = bb.tip();
        assert!((tip.tangent() - Vector3::z()).norm() < 1e-6);
        let joint = bb.joints()[1];
        assert!(joint.theta < -0.1, "segment 1 leans over: θ = {}", joint.theta);
        assert!(tip.position.x < joint.position.x, "segment 2 continues the lateral offset");
    }
}

#[test]
fn platform_scenario_is_the_section_vi_set_up() {
    let sc = PaperScenario::platform().unwrap();
    assert_eq!(sc.arm().n_segments(), 3);
    for s in sc.arm().segments() {
        assert_eq!((s.stiffness(), s.elastic()), (2.0, 0.8));
    }
    assert_eq!(sc.target(), &[Vector2::zeros(), Vector2::zeros(), Vector2::new(-1.2, 1.8)]);
    assert_eq!(sc.initial(), &ArmState::at_rest(3));
}

fn temp_dir(name: &str) -> PathBuf {
    crate::common::scratch_dir(&format!("figures-{name}"))
}

/// Checks a PNG: signature, IHDR size, and that it decodes to a picture with real
/// content (many colours, a fair share of non-white pixels).
fn check_png(path: &Path, size: (u32, u32)) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    assert_eq!(&bytes[12..16], b"IHDR");
    let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    assert_eq!((w, h), size, "{}", path.display());
    let decoder = png::Decoder::new(std::io::Cursor::new(&bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    assert!(channels >= 3);
    let pixels: Vec<&[u8]> = buf[..info.buffer_size()].chunks_exact(channels).collect();
    let non_white = pixels.iter().filter(|p| p[..3] != [255, 255, 255]).count();
    let mut colours: Vec<[u8; 3]> = pixels.iter().map(|p| [p[0], p[1], p[2]]).collect();
    colours.sort_unstable();
    colours.dedup();
    assert!(non_white * 100 > pixels.len(), "{}: only {non_white} drawn pixels", path.display());
    assert!(colours.len() > 20, "{}: {} colours", path.display(), colours.len());
}

/// Checks an SVG: root element with the right size, closed, with at least `min_lines`
/// polylines and some text.
fn check_svg(path: &Path, size: (u32, u32), min_lines: usize) {
    let text = std::fs::read_to_string(path).unwrap();
    let root = format!("<svg width=\"{}\" height=\"{}\"", size.0, size.1);
    assert!(text.trim_start().starts_with(&root), "{}: {}", path.display(), &text[..80.min(text.len())]);
    assert!(text.trim_end().ends_with("</svg>"));
    let lines = text.matches("<polyline").count();
    assert!(lines >= min_lines, "{}: {lines} polylines", path.display());
    assert!(text.matches("<text").count() >= 5, "{}: no labels", path.display());
}

#[test]
fn examples_write_valid_non_trivial_svg_and_png_files() {
    let sc = PaperScenario::fig5(KappaQ::Text).unwrap();
    let traj = sc.simulate(0.02).unwrap();
    let dir = temp_dir("fig5");
    let runs = [Run { label: "PD + feedforward".into(), trajectory: &traj, color: PALETTE[0], width: 2 }];
    let files = plotting::write_all(&dir, "Fig. 5", sc.arm(), &runs, sc.target(), &[0.0, 0.2, 1.0, 10.0]).unwrap();
    assert_eq!(files.len(), 9);
    let csv = std::fs::read_to_string(dir.join("run.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + traj.len());
    assert_eq!(csv.lines().next(), Some(flexarm::csv::header(2).as_str()));

    let series = plotting::TimeSeries {
        title: String::new(),
        runs: &runs,
        target: sc.target(),
        quantity: plotting::Quantity::Curvature,
    };
    let time_size = series.size();
    let shape_size = (900, 800);
    for (stem, size, min_lines) in [
        ("curvature", time_size, 4),
        ("torque", time_size, 4),
        ("backbone", shape_size, 4),
        ("tip_path", shape_size, 1),
    ] {
        check_svg(&dir.join(format!("{stem}.svg")), size, min_lines);
        check_png(&dir.join(format!("{stem}.png")), size);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn step_metrics_match_closed_forms_of_first_and_second_order_responses() {
    let times: Vec<f64> = (0..=20000).map(|k| k as f64 * 1e-3).collect();
    // First order x = 2(1 − e^{−t}): 2% settling at ln 50, no overshoot.
    let first: Vec<f64> = times.iter().map(|t| 2.0 * (1.0 - (-t).exp())).collect();
    let m = StepMetrics::new(&times, &first, 2.0, 2.0).unwrap();
    assert!((m.settling_time.unwrap() - 50f64.ln()).abs() < 1.5e-3);
    assert_eq!(m.overshoot, 0.0);
    // Second order, ζ = 0.5, ω = 3: overshoot e^{−πζ/√(1−ζ²)} = 16.30%.
    let (zeta, omega): (f64, f64) = (0.5, 3.0);
    let wd = omega * (1.0 - zeta * zeta).sqrt();
    let second: Vec<f64> = times
        .iter()
        .map(|&t| 1.0 - (-zeta * omega * t).exp() * ((wd * t).cos() + zeta * omega / wd * (wd * t).sin()))
        .collect();
    let m = StepMetrics::new(&times, &second, 1.0, 1.0).unwrap();
    let expected = (-PI * zeta / (1.0 - zeta * zeta).sqrt()).exp();
    assert!((m.overshoot - expected).abs() < 1e-5, "{} vs {expected}", m.overshoot);
    // Settled: the envelope e^{−ζωt}/√(1−ζ²) has fallen below 2% by then.
    let envelope_time = (0.02 * (1.0 - zeta * zeta).sqrt()).ln() / (-zeta * omega);
    assert!(m.settling_time.unwrap() <= envelope_time + 1e-3);
    // A run that ends outside the band has not settled.
    let m = StepMetrics::new(&times[..100], &first[..100], 2.0, 2.0).unwrap();
    assert_eq!(m.settling_time, None);
    assert!(matches!(StepMetrics::new(&times, &first[..10], 2.0, 2.0), Err(Error::DimensionMismatch { .. })));
    assert!(matches!(StepMetrics::new(&times, &first, 2.0, 0.0), Err(Error::InvalidParameter { .. })));
}

#[test]
fn scenario_constructor_validates_its_inputs() {
    let arm = Arm::paper(2).unwrap();
    let target = vec![Vector2::zeros(); 2];
    assert!(PaperScenario::new("ok", arm.clone(), target.clone(), (1.0, 1.0), ArmState::at_rest(2), 1.0).is_ok());
    assert!(matches!(
        PaperScenario::new("x", arm.clone(), vec![Vector2::zeros()], (1.0, 1.0), ArmState::at_rest(2), 1.0),
        Err(Error::DimensionMismatch { .. })
    ));
    assert!(matches!(
        PaperScenario::new("x", arm.clone(), target.clone(), (-1.0, 1.0), ArmState::at_rest(2), 1.0),
        Err(Error::InvalidParameter { .. })
    ));
    assert!(matches!(
        PaperScenario::new("x", arm.clone(), target.clone(), (1.0, 1.0), ArmState::at_rest(3), 1.0),
        Err(Error::DimensionMismatch { .. })
    ));
    assert!(matches!(
        PaperScenario::new("x", arm, target, (1.0, 1.0), ArmState::at_rest(2), f64::NAN),
        Err(Error::InvalidParameter { .. })
    ));
}
