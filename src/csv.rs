//! The trajectory CSV format shared by the command-line tool and the examples.
//!
//! Columns, in this order (a contract: tools parse them by name and position):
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
