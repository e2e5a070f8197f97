//! Kinematics (theory.md §6): curvatures → backbone, against independent references
//! (circular-arc closed form, Gauss–Legendre quadrature of the tangent, polyline length).

use flexarm::kinematics::{Backbone, chord, tangent};
use nalgebra::{Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Random arms of 1–6 segments with curvatures up to ±4 1/m, lengths 0.2–0.8 m, and the
/// degenerate pairs `κ_θ = ±κ_q` and `κ_θ = 0` mixed in.
fn random_backbones(count: usize, seed: u64) -> Vec<Backbone> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let n = rng.random_range(1..=6);
            let lengths: Vec<f64> = (0..n).map(|_| rng.random_range(0.2..0.8)).collect();
            let kappa: Vec<Vector2<f64>> = (0..n)
                .map(|_| {
                    let a = rng.random_range(-4.0..4.0);
                    match rng.random_range(0..5) {
                        0 => Vector2::new(a, a),
                        1 => Vector2::new(a, -a),
                        2 => Vector2::new(0.0, a),
                        _ => Vector2::new(a, rng.random_range(-4.0..4.0)),
                    }
                })
                .collect();
            Backbone::new(&lengths, &kappa).unwrap()
        })
        .collect()
}

#[test]
fn tangent_is_a_unit_vector_and_the_frame_is_a_rotation_with_the_tangent_as_third_column() {
    for bb in random_backbones(50, 1) {
        let total = bb.total_length();
        for k in 0..=40 {
            let pose = bb.pose(total * k as f64 / 40.0).unwrap();
            let t = pose.tangent();
            assert!((t.norm() - 1.0).abs() < 1e-15);
            let r = pose.frame().into_inner();
            assert!((r.transpose() * r - nalgebra::Matrix3::identity()).norm() < 1e-14);
            assert!((r.determinant() - 1.0).abs() < 1e-14);
            assert!((r.column(2) - t).norm() < 1e-15);
            // e_θ = ∂t/∂θ by central differences
            let h = 1e-6;
            let dt = (tangent(pose.theta + h, pose.q) - tangent(pose.theta - h, pose.q)) / (2.0 * h);
            assert!((r.column(0) - dt).norm() < 1e-9);
        }
    }
}

#[test]
fn every_segment_has_arc_length_l_measured_as_a_fine_polyline() {
    // A polyline of n chords under-measures an arc by O(h²); Richardson extrapolation of
    // n = 2000 and 4000 chords per segment leaves O(h⁴) ≈ 1e-13 relative.
    let polyline = |bb: &Backbone, s0: f64, l: f64, steps: usize| {
        let mut length = 0.0;
        let mut prev = bb.position(s0).unwrap();
        for j in 1..=steps {
            let p = bb.position(s0 + l * j as f64 / steps as f64).unwrap();
            length += (p - prev).norm();
            prev = p;
        }
        length
    };
    for bb in random_backbones(10, 2) {
        let mut s0 = 0.0;
        for &l in bb.lengths() {
            let (coarse, fine) = (polyline(&bb, s0, l, 2000), polyline(&bb, s0, l, 4000));
            let length = (4.0 * fine - coarse) / 3.0;
            assert!((length - l).abs() < 1e-11 * l, "measured {length}, l = {l}");
            s0 += l;
        }
    }
}

#[test]
fn zero_curvature_gives_the_straight_vertical_arm() {
    let bb = Backbone::new(&[0.5, 0.3, 0.2], &[Vector2::zeros(); 3]).unwrap();
    for p in bb.points(7).unwrap() {
        assert_eq!((p.x, p.y), (0.0, 0.0));
    }
    let tip = bb.tip();
    assert!((tip.position - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-15);
    assert_eq!(tip.frame().into_inner(), nalgebra::Matrix3::identity());
}

#[test]
fn planar_chain_matches_circular_arcs() {
    // q' = 0: the backbone lies in the x–z plane, each segment a circular arc of radius
    // 1/κ_θ: Δx = (cos θ_{i−1} − cos θ_i)/κ, Δz = (sin θ_i − sin θ_{i−1})/κ.
    let lengths = [0.5, 0.4, 0.3, 0.6];
    let kappa_theta = [-0.8, 2.5, -3.1, 0.4];
    let kappa: Vec<Vector2<f64>> = kappa_theta.iter().map(|&k| Vector2::new(k, 0.0)).collect();
    let bb = Backbone::new(&lengths, &kappa).unwrap();
    let (mut theta, mut x, mut z) = (0.0f64, 0.0, 0.0);
    for (i, (&l, &k)) in lengths.iter().zip(&kappa_theta).enumerate() {
        let next = theta + k * l;
        x += (theta.cos() - next.cos()) / k;
        z += (next.sin() - theta.sin()) / k;
        theta = next;
        let joint = bb.joints()[i + 1];
        assert!((joint.position - Vector3::new(x, 0.0, z)).norm() < 1e-15, "joint {}", i + 1);
        assert!((joint.theta - theta).abs() < 1e-15);
    }
    // A single arc with tiny curvature: x = 2 sin²(κL/2)/κ ≈ κL²/2 to full relative accuracy.
    for k in [1e-9, -1e-12, 3e-6] {
        let l = 0.5;
        let tip = Backbone::new(&[l], &[Vector2::new(k, 0.0)]).unwrap().tip().position;
        let x = 2.0 * (0.5 * k * l).sin().powi(2) / k;
        let z = (k * l).sin() / k;
        assert!((tip.x / x - 1.0).abs() < 1e-14, "κ = {k}: {} vs {x}", tip.x);
        assert!((tip.z - z).abs() < 1e-16);
        assert_eq!(tip.y, 0.0);
    }
}

#[test]
fn angles_and_positions_are_continuous_at_joints() {
    for bb in random_backbones(30, 3) {
        let joints = bb.joints();
        for j in &joints[1..joints.len() - 1] {
            let eps = 1e-10;
            let before = bb.pose(j.s - eps).unwrap();
            let after = bb.pose(j.s + eps).unwrap();
            assert!((before.position - after.position).norm() < 3.0 * eps);
            assert!((before.theta - after.theta).abs() < 1e-9 && (before.q - after.q).abs() < 1e-9);
            let at = bb.pose(j.s).unwrap();
            assert!((at.position - j.position).norm() < 1e-15);
        }
    }
}

#[test]
fn closed_form_agrees_with_gauss_legendre_quadrature() {
    // 16 Gauss points on 4 panels per segment: error ~ (4·0.8/4)^32/… far below 1e-14.
    let mut worst: f64 = 0.0;
    for bb in random_backbones(200, 4) {
        let total = bb.total_length();
        for k in 1..=8 {
            let s = total * k as f64 / 8.0;
            let closed = bb.position(s).unwrap();
            let quad = bb.position_quadrature(s, 16, 4).unwrap();
            worst = worst.max((closed - quad).norm());
        }
    }
    assert!(worst < 2e-15 * 6.0 * 0.8 * 8.0, "worst difference {worst:e}");
}

#[test]
fn near_zero_curvature_keeps_relative_accuracy_of_the_lateral_deflection() {
    // κ = 1e-9 deflects the tip by ~1e-10 m sideways: the closed form must get those
    // digits right (quadrature of t(s) is accurate in relative terms there, since
    // sin θ ≈ θ is computed directly), and the result must tend to the straight arm.
    for &(kt, kq) in &[(1e-9, 0.0), (1e-9, 1e-9), (1e-9, -1e-9), (1e-9, 2.0), (-2e-9, 0.7), (0.0, 1e-9)] {
        let bb = Backbone::new(&[0.5, 0.5], &[Vector2::new(kt, kq), Vector2::new(kt, kq)]).unwrap();
        let closed = bb.tip().position;
        let quad = bb.position_quadrature(1.0, 16, 2).unwrap();
        for c in 0..2 {
            let scale = quad[c].abs().max(1e-300);
            assert!(
                (closed[c] - quad[c]).abs() <= 1e-13 * scale,
                "κ = ({kt}, {kq}), component {c}: {} vs {}",
                closed[c],
                quad[c]
            );
        }
        assert!((closed.z - 1.0).abs() < 1e-15);
        let straight = Backbone::new(&[0.5, 0.5], &[Vector2::zeros(); 2]).unwrap().tip().position;
        assert!((closed - straight).norm() < 1e-9);
    }
    // And it is continuous in κ through 0 (no branch jump between the series and the
    // product form): chord(κ) / κ is smooth.
    let per_kappa = |k: f64| chord(0.0, 0.3, k, 1.7, 0.5).x / k;
    let (a, b) = (per_kappa(1e-3), per_kappa(1e-4));
    assert!((a - b).abs() < 1e-5, "{a} vs {b}");
}

#[test]
fn passing_through_theta_zero_agrees_with_quadrature() {
    // Segment 1 bends to θ = +0.6, segment 2 back through θ = 0 to −0.4 with azimuth turning.
    let bb = Backbone::new(&[0.5, 0.5], &[Vector2::new(1.2, 0.9), Vector2::new(-2.0, -1.4)]).unwrap();
    for k in 0..=20 {
        let s = k as f64 / 20.0;
        let d = (bb.position(s).unwrap() - bb.position_quadrature(s, 16, 4).unwrap()).norm();
        assert!(d < 1e-15, "s = {s}: {d:e}");
    }
}

#[test]
fn long_arm_tip_in_linear_time_agrees_with_quadrature() {
    let n = 1000;
    let lengths = vec![0.01; n];
    let kappa: Vec<Vector2<f64>> = (0..n).map(|i| Vector2::new((i as f64 * 0.01).sin(), 0.5)).collect();
    let bb = Backbone::new(&lengths, &kappa).unwrap();
    let d = (bb.tip().position - bb.position_quadrature(bb.total_length(), 8, 1).unwrap()).norm();
    assert!(d < 1e-12, "{d:e}");
}

#[test]
fn invalid_inputs_are_typed_errors() {
    use flexarm::Error;
    assert!(matches!(Backbone::new(&[], &[]), Err(Error::NoSegments)));
    assert!(matches!(Backbone::new(&[0.5], &[]), Err(Error::DimensionMismatch { .. })));
    assert!(matches!(Backbone::new(&[-0.5], &[Vector2::zeros()]), Err(Error::InvalidParameter { .. })));
    assert!(matches!(Backbone::new(&[0.5], &[Vector2::new(f64::NAN, 0.0)]), Err(Error::InvalidParameter { .. })));
    let bb = Backbone::new(&[0.5], &[Vector2::zeros()]).unwrap();
    assert!(matches!(bb.position(0.6), Err(Error::InvalidParameter { .. })));
    assert!(matches!(bb.position(f64::NAN), Err(Error::InvalidParameter { .. })));
    assert!(matches!(bb.points(0), Err(Error::InvalidParameter { .. })));
    assert!(matches!(bb.position_quadrature(0.5, 0, 1), Err(Error::InvalidParameter { .. })));
}
