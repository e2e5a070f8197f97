//! Figs. 8–9 of the paper (Section VI): segment 3 of a 3-segment arm (`EI = 2`,
//! `c = k_el = 0.8`) driven to `κ_3θ = −1.2`, `κ_3q = 1.8` 1/m from the vertical, segments
//! 1–2 held straight, on the ideal closed loop and on the emulated rig (angle sensors with
//! noise and quantisation, filtered-difference rate, 500 Hz zero-order hold, torque
//! saturation, motor lag; see `flexarm::platform`).
//!
//! Run with `cargo run --release --example platform` (`--out DIR` for the output folder,
//! default `out/platform`; `--seed N` for another noise realisation).

#[path = "common/mod.rs"]
mod common;

use common::{AnyError, PALETTE, Run};
use flexarm::paper::PaperScenario;
use flexarm::platform::{PlatformConfig, RateEstimator, Rig};
use flexarm::prelude::*;

fn main() -> Result<(), AnyError> {
    let seed = common::flag_value("--seed")?.map(|s| s.parse()).transpose()?.unwrap_or(0);
    let sc = PaperScenario::platform()?;
    let (arm, target) = (sc.arm(), sc.target());
    let config = PlatformConfig { seed, ..PlatformConfig::default() };

    let ideal = sc.simulate(0.005)?;
    let law = sc.controller()?;
    let mut rig = Rig::new(arm, &law, config)?;
    let run = Simulation::new(arm, &NoH, &mut rig)
        .time_span(0.0, sc.t_end())
        .output_interval(0.005)
        .initial_state(sc.initial().clone())
        .run()?;
    let emulated = &run.trajectory;

    let filter = match config.rate {
        RateEstimator::Exact => "exact rate".to_string(),
        RateEstimator::FilteredDifference { time_constant } => {
            format!("filtered difference, T_f = {:.1} ms", 1e3 * time_constant)
        }
    };
    println!("Platform emulation (Section VI), seed {seed}:");
    println!(
        "  sampling {:.0} Hz, sensor noise σ = {:.1e} rad, resolution Δ = {:.3e} rad ({:.3e} 1/m on a {} m segment),",
        1.0 / config.sample_period,
        config.sensor_noise,
        config.sensor_resolution,
        config.curvature_resolution(arm.segments()[2].length()),
        arm.segments()[2].length()
    );
    println!(
        "  {filter}, torque limit {:?} N·m, motor lag T_m = {:.1} ms",
        config.torque_limit,
        1e3 * config.motor_time_constant
    );
    print!("{}", common::summary("Ideal continuous loop", &ideal, target)?);
    print!("{}", common::summary("Emulated rig", emulated, target)?);
    let mut band: f64 = 0.0;
    for k in 0..ideal.len().min(emulated.len()) {
        for i in 0..arm.n_segments() {
            band = band.max((ideal.kappa(k, i) - emulated.kappa(k, i)).abs().max());
        }
    }
    println!("Largest deviation of the emulated from the ideal curvature: {band:.4} 1/m");
    let saturated =
        rig.samples().iter().filter(|s| s.command.iter().any(|c| Some(c.abs()) == config.torque_limit)).count();
    println!("Samples with a saturated command: {saturated} of {}", rig.samples().len());

    let dir = common::output_dir(sc.name())?;
    let runs = [
        Run { label: "emulated rig".into(), trajectory: emulated, color: PALETTE[1], width: 1 },
        Run { label: "ideal continuous".into(), trajectory: &ideal, color: PALETTE[0], width: 2 },
    ];
    let title = "Figs. 8–9, platform: segment 3 to (−1.2, 1.8) 1/m";
    common::write_all(&dir, title, arm, &runs, target, &[0.0, 0.05, 0.1, 0.2, 0.4, 0.8, 4.0])?;
    for copy in common::docs_copies(&dir, sc.name(), &["curvature", "backbone"], 760)? {
        println!("Docs copy: {}", copy.display());
    }
    println!("Output written to {}", dir.canonicalize()?.display());
    Ok(())
}
