//! The CSV formats shared by the command-line tool and the examples: the trajectory
//! ([`write`](fn@write)) and the backbone shape over time ([`write_backbone`]).
//!
//! Trajectory columns, in this order (a contract: tools parse them by name and position):
//! `t`, then for each segment `i = 1..N`: `kappa_theta_i, kappa_q_i, dkappa_theta_i,
//! dkappa_q_i, tau_theta_i, tau_q_i`, then `tip_x, tip_y, tip_z` (the backbone's tip,
//! [`Backbone::tip`]). Numbers are written in Rust's shortest round-trip form, so a CSV
//! read back gives the same `f64`s bit for bit.

use std::io::{self, Write};

use crate::kinematics::Backbone;
use crate::model::Arm;
use crate::trajectory::Trajectory;

/// The header line (without the newline) for an arm of `n_segments` segments.
pub fn header(n_segments: usize) -> String {
    let mut h = String::from("t");
    for i in 1..=n_segments {
        for name in ["kappa_theta", "kappa_q", "dkappa_theta", "dkappa_q", "tau_theta", "tau_q"] {
            h.push_str(&format!(",{name}_{i}"));
        }
    }
    h.push_str(",tip_x,tip_y,tip_z");
    h
}

/// Writes `trajectory` of `arm` as CSV (header and one row per sample) to `out`.
///
/// # Errors
/// Any I/O error of `out`.
pub fn write(arm: &Arm, trajectory: &Trajectory, mut out: impl Write) -> io::Result<()> {
    let n = trajectory.n_segments();
    writeln!(out, "{}", header(n))?;
    for k in 0..trajectory.len() {
        write!(out, "{}", trajectory.times()[k])?;
        let state = trajectory.state(k);
        let tau = trajectory.torques(k);
        for i in 0..n {
            let (kt, kq) = (state[2 * i], state[2 * i + 1]);
            let (dt, dq) = (state[2 * n + 2 * i], state[2 * n + 2 * i + 1]);
            write!(out, ",{kt},{kq},{dt},{dq},{},{}", tau[2 * i], tau[2 * i + 1])?;
        }
        // Recorded samples are finite, so the backbone exists; NaN marks the impossible case.
        let tip = Backbone::from_flat(arm, &state[..2 * n]).map(|b| b.tip().position);
        match tip {
            Ok(p) => writeln!(out, ",{},{},{}", p.x, p.y, p.z)?,
            Err(_) => writeln!(out, ",NaN,NaN,NaN")?,
        }
    }
    out.flush()
}

/// The header line of [`write_backbone`] (without the newline).
pub const BACKBONE_HEADER: &str = "t,s,x,y,z";

/// Writes the backbone of `arm` at every sample of `trajectory` as CSV to `out`, for 3D
/// tools: columns `t, s, x, y, z` (arc length and position in m, base at the origin, `z`
/// up), `N·per_segment + 1` rows per sample from the base to the tip, joints included
/// ([`Backbone::points`]). Samples whose curvatures are not finite are left out.
///
/// # Errors
/// Any I/O error of `out`; [`io::ErrorKind::InvalidInput`] when `per_segment = 0`.
pub fn write_backbone(arm: &Arm, trajectory: &Trajectory, per_segment: usize, mut out: impl Write) -> io::Result<()> {
    if per_segment == 0 {
        return Err(io::Error::new(io::ErrorKind::InvalidInput, "per_segment must be at least 1"));
    }
    let n = trajectory.n_segments();
    // Arc length of every point, the same for every sample.
    let mut arc = vec![0.0];
    let mut s0 = 0.0;
    for segment in arm.segments() {
        let l = segment.length();
        arc.extend((1..=per_segment).map(|j| s0 + l * j as f64 / per_segment as f64));
        s0 += l;
    }
    writeln!(out, "{BACKBONE_HEADER}")?;
    for k in 0..trajectory.len() {
        let t = trajectory.times()[k];
        let Ok(points) = Backbone::from_flat(arm, &trajectory.state(k)[..2 * n]).and_then(|b| b.points(per_segment))
        else {
            continue;
        };
        for (s, p) in arc.iter().zip(&points) {
            writeln!(out, "{t},{s},{},{},{}", p.x, p.y, p.z)?;
        }
    }
    out.flush()
}
