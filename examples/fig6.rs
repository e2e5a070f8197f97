//! Fig. 6 of the paper: the 2-segment arm of Fig. 5 with segment 2 bent the other way,
//! `κ_1d = (−π/14, −π/24)`, `κ_2d = (+π/14, −π/24)`, `k1 = 20`, `k2 = 8` (docs/theory.md §7).
//!
//! Run with `cargo run --release --example fig6` (`--caption` for `κ_qd = −π/64`,
//! `--out DIR` for the output folder, default `out/fig6-text` or `out/fig6-caption`).

#[path = "common/mod.rs"]
mod common;

use common::{AnyError, PALETTE, Run};
use flexarm::kinematics::Backbone;
use flexarm::paper::{KappaQ, PaperScenario};

fn main() -> Result<(), AnyError> {
    let variant = if common::has_flag("--caption") { KappaQ::Caption } else { KappaQ::Text };
    let sc = PaperScenario::fig6(variant)?;
    let (arm, target) = (sc.arm(), sc.target());
    let run = sc.simulate(0.01)?;
    let last = run.len() - 1;
    println!("Fig. 6 ({}), PD with feedforward (eq. 11 + 15):", variant.label());
    print!("{}", common::final_curvatures(&run, target));
    print!("{}", common::summary("Step response", &run, target)?);
    let joints = Backbone::from_flat(arm, &run.state(last)[..4])?.joints();
    for (j, p) in joints.iter().enumerate().skip(1) {
        println!(
            "  joint {j}: r = ({:+.6}, {:+.6}, {:+.6}) m, θ = {:+.6} rad, q = {:+.6} rad",
            p.position.x, p.position.y, p.position.z, p.theta, p.q
        );
    }

    let dir = common::output_dir(sc.name())?;
    let runs = [Run { label: "PD + feedforward (eqs. 11, 15)".into(), trajectory: &run, color: PALETTE[0], width: 2 }];
    let title = format!("Fig. 6, κ_qd = {:.4} 1/m ({})", variant.value(), variant.label());
    common::write_all(&dir, &title, arm, &runs, target, &[0.0, 0.1, 0.2, 0.4, 0.7, 1.2, 10.0])?;
    for copy in common::docs_copies(&dir, sc.name(), &["curvature", "backbone"], 760)? {
        println!("Docs copy: {}", copy.display());
    }
    println!("Output written to {}", dir.canonicalize()?.display());
    Ok(())
}
