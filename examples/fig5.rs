//! Fig. 5 of the paper: a 2-segment arm driven to `κ_θd = −π/14`, `κ_qd = −π/24` on both
//! segments with `k1 = 20`, `k2 = 8` (MODEL.md §7, default plant, `h = 0`).
//!
//! Run with `cargo run --release --example fig5`. Pass `--caption` for the captions'
//! `κ_qd = −π/64`.

use flexarm::prelude::*;

fn main() -> Result<()> {
    let caption = std::env::args().any(|a| a == "--caption");
    let kappa_q = if caption { -PI / 64.0 } else { -PI / 24.0 };
    let arm = Arm::paper(2)?;
    let target = [Vector2::new(-PI / 14.0, kappa_q); 2];

    let mut with_ff = PdFeedforward::linear(&arm, 20.0, 8.0, &target)?;
    let traj = Simulation::new(&arm, &NoH, &mut with_ff).time_span(0.0, 10.0).run()?;
    let last = traj.len() - 1;
    println!("Fig. 5 ({}), PD with feedforward (eq. 11 + 15):", if caption { "caption" } else { "text" });
    for (i, goal) in target.iter().enumerate() {
        let k = traj.kappa(last, i);
        println!(
            "  segment {}: kappa = ({:+.9}, {:+.9}) 1/m, target ({:+.9}, {:+.9})",
            i + 1,
            k.x,
            k.y,
            goal.x,
            goal.y
        );
    }

    let mut literal = Pd::new(20.0, 8.0, &target)?;
    let offset = literal.offset_equilibrium(&arm, &NoH)?;
    let traj = Simulation::new(&arm, &NoH, &mut literal).time_span(0.0, 10.0).run()?;
    println!("Literal PD (eq. 15, no feedforward) settles off target:");
    for (i, eq) in offset.iter().enumerate() {
        let k = traj.kappa(last, i);
        println!(
            "  segment {}: kappa = ({:+.9}, {:+.9}) 1/m, offset equilibrium ({:+.9}, {:+.9})",
            i + 1,
            k.x,
            k.y,
            eq.x,
            eq.y
        );
    }
    println!("stats: {:?}", traj.stats());
    Ok(())
}
