//! Fig. 5 of the paper: a 2-segment arm driven to `κ_θd = −π/14`, `κ_qd = −π/24` on both
//! segments with `k1 = 20`, `k2 = 8` (docs/theory.md §7, default plant, `h = 0`).
//!
//! Run with `cargo run --release --example fig5`. Pass `--caption` for the captions'
//! `κ_qd = −π/64`, `--out DIR` to choose the output folder (default `out/fig5-text` or
//! `out/fig5-caption`). Writes `run.csv` and `curvature`, `torque`, `backbone`, `tip_path`
//! as SVG and PNG, and prints the final curvatures and a step-response summary.

#[path = "common/mod.rs"]
mod common;

use common::{AnyError, PALETTE, Run};
use flexarm::paper::{KappaQ, PaperScenario};
use flexarm::prelude::*;

fn main() -> Result<(), AnyError> {
    let variant = if common::has_flag("--caption") { KappaQ::Caption } else { KappaQ::Text };
    let sc = PaperScenario::fig5(variant)?;
    let (arm, target) = (sc.arm(), sc.target());

    let with_ff = sc.simulate(0.01)?;
    let last = with_ff.len() - 1;
    println!("Fig. 5 ({}), PD with feedforward (eq. 11 + 15):", variant.label());
    print!("{}", common::final_curvatures(&with_ff, target));

    let mut literal = sc.literal_controller()?;
    let offset = literal.offset_equilibrium(arm, &NoH)?;
    let literal_run = Simulation::new(arm, &NoH, &mut literal).time_span(0.0, sc.t_end()).run()?.completed()?;
    println!("Literal PD (eq. 15, no feedforward) settles off target:");
    for (i, eq) in offset.iter().enumerate() {
        let k = literal_run.kappa(literal_run.len() - 1, i);
        println!(
            "  segment {}: kappa = ({:+.9}, {:+.9}) 1/m, offset equilibrium ({:+.9}, {:+.9})",
            i + 1,
            k.x,
            k.y,
            eq.x,
            eq.y
        );
    }

    print!("{}", common::summary("Step response, PD with feedforward", &with_ff, target)?);
    let tip = flexarm::kinematics::Backbone::from_flat(arm, &with_ff.state(last)[..4])?.tip();
    println!(
        "Final tip: r = ({:+.6}, {:+.6}, {:+.6}) m, θ = {:+.6} rad, q = {:+.6} rad",
        tip.position.x, tip.position.y, tip.position.z, tip.theta, tip.q
    );

    let dir = common::output_dir(sc.name())?;
    let runs = [
        Run { label: "PD + feedforward (eqs. 11, 15)".into(), trajectory: &with_ff, color: PALETTE[0], width: 2 },
        Run { label: "literal PD (eq. 15)".into(), trajectory: &literal_run, color: PALETTE[1], width: 2 },
    ];
    let title = format!("Fig. 5, κ_qd = {:.4} 1/m ({})", variant.value(), variant.label());
    common::write_all(&dir, &title, arm, &runs, target, &[0.0, 0.1, 0.2, 0.4, 0.7, 1.2, 10.0])?;
    for copy in common::docs_copies(&dir, sc.name(), &["curvature", "backbone"], 760)? {
        println!("Docs copy: {}", copy.display());
    }
    println!("Output written to {}", dir.canonicalize()?.display());
    Ok(())
}
