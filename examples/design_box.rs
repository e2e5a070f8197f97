//! The README's worked example: gains for the default arm (fig5, `h = 0`) with ±20 % on EI
//! and c and `I_p` in `[0.04, 0.07]`, designed for a certified V-rate of 20, then every
//! corner of the box simulated with the nominal feedforward and checked against the bound
//! of its cell.
//!
//! ```text
//! cargo run --release --example design_box
//! ```

use flexarm::stability::design::DesignOptions;
use std::error::Error;

use flexarm::model::{PARAMETER_NAMES, params_array, params_from_array};
use flexarm::prelude::*;
use flexarm::scenario::{Scenario, UncertaintySpec};

fn main() -> Result<(), Box<dyn Error>> {
    let mut scenario = Scenario::built_in("fig5").ok_or("fig5 is built in")?;
    scenario.uncertainty = Some(UncertaintySpec {
        inertia: Some([0.04, 0.07]),
        elastic: Some([0.64, 0.96]),
        stiffness: Some([1.6, 2.4]),
        ..Default::default()
    });
    let rate = 20.0;
    let design = scenario
        .design(&DesignOptions::new(rate, 200.0, 100.0))?
        .map_err(|r| format!("refused: best rate {}", r.best_rate))?;
    let cert = &design.certificate;
    println!(
        "designed k1 = {:.4}, k2 = {:.4}: certified V-rate {:.4} over {} cells",
        design.k1,
        design.k2,
        design.rate,
        cert.cells.len()
    );
    println!("worst plant found: {:?}", cert.worst_plant);
    let designed = scenario.with_gains(design.k1, design.k2);
    let nominal = designed.prepare()?;
    let target: Vec<Vector2<f64>> = nominal.target.clone();
    let mut worst_ratio = 0.0f64;
    let mut slowest = (0.0, String::new());
    for mask in 0..8usize {
        let mut x = params_array(SegmentParams::default());
        for (bit, (k, iv)) in [(0, [0.04, 0.07]), (2, [0.64, 0.96]), (3, [1.6, 2.4])].into_iter().enumerate() {
            x[k] = iv[(mask >> bit) & 1];
        }
        let plant = Arm::uniform(2, Segment::new(params_from_array(x))?)?;
        // The controller of the nominal arm: its feedforward does not know the corner.
        let mut law = PdFeedforward::new(&nominal.arm, design.k1, design.k2, &target, &NoH)?;
        let run =
            Simulation::new(&plant, &NoH, &mut law).time_span(0.0, 2.0).output_interval(0.001).run()?.completed()?;
        let cell = cert
            .cells
            .iter()
            .find(|c| {
                c.cell.iter().all(|(name, [lo, hi])| {
                    let k = PARAMETER_NAMES.iter().position(|n| n == name).unwrap_or(0);
                    *lo <= x[k] && x[k] <= *hi
                })
            })
            .ok_or("a cell holds every corner")?;
        let v = |y: &[f64]| -> f64 {
            let n2 = y.len() / 2;
            (0..n2)
                .map(|k| {
                    let p = cell.p[k / 2][k % 2];
                    let (e, de) = (y[k] - cell.center[k / 2][k % 2], y[n2 + k]);
                    p[0][0] * e * e + 2.0 * p[0][1] * e * de + p[1][1] * de * de
                })
                .sum()
        };
        let v0 = v(run.state(0));
        let mut ratio = 0.0f64;
        let mut settle = 0.0;
        let end = run.state(run.len() - 1);
        for k in 0..run.len() {
            let t = run.times()[k];
            let y = run.state(k);
            ratio = ratio.max(v(y) / (cell.gain * (-cell.rate * t).exp() * v0 + cell.v_inf));
            let off = (0..4).map(|j| (y[j] - end[j]).abs()).fold(0.0, f64::max);
            if off > 0.02 * target[0].x.abs() {
                settle = t;
            }
        }
        worst_ratio = worst_ratio.max(ratio);
        let rest = end[0] / target[0].x;
        let name = format!("I_p = {}, c = {}, EI = {}", x[0], x[2], x[3]);
        println!(
            "corner {name}: rests at {rest:.3} kappa_d, within 2 % of rest after {settle:.3} s, max V/bound {ratio:.3}"
        );
        if settle > slowest.0 {
            slowest = (settle, name);
        }
    }
    println!(
        "slowest corner: {} ({:.3} s); every corner within its cell's bound: {}",
        slowest.1,
        slowest.0,
        worst_ratio <= 1.0 + 1e-6
    );
    Ok(())
}
