//! Criterion benchmark of identification, a group of `benches/integrators.rs`. Id:
//!
//! - `identify/platform-10s`: [`identify::identify`] with the default options on the log of
//!   a 10 s experiment on the emulated platform at 500 Hz (the `platform` paper arm, 3
//!   segments; its PD gains plus a chirp on every torque component; default rig: sensor
//!   noise, quantisation, zero-order hold, motor lag, saturation). The run and the log
//!   (5000 samples of 18 columns) are made once, outside the timing: the id measures the
//!   estimator alone (window integrals, per-segment least squares, covariance, box, η).
//!
//! Run it alone with `cargo bench --bench integrators -- identify/platform-10s`.

use criterion::Criterion;
use flexarm::Simulation;
use flexarm::control::PdFeedforward;
use flexarm::identify::{self, Excitation, Excited, Options, Record};
use flexarm::model::NoH;
use flexarm::paper::PaperScenario;
use flexarm::platform::{PlatformConfig, Rig};
use std::hint::black_box;

/// The log of a 10 s chirp experiment on the emulated platform.
fn platform_log() -> Record {
    let paper = PaperScenario::platform().expect("the paper's platform arm");
    let (arm, (k1, k2)) = (paper.arm(), paper.gains());
    let law = PdFeedforward::linear(arm, k1, k2, paper.target()).expect("valid law");
    let chirp = Excitation::Chirp { amplitude: 3.0, band: [0.2, 6.0], sweep: 10.0, seed: 1 };
    let experiment = Excited::new(law, chirp).expect("valid excitation");
    let config = PlatformConfig::default();
    let mut rig = Rig::new(arm, &experiment, config).expect("valid rig");
    let run = Simulation::new(arm, &NoH, &mut rig)
        .time_span(0.0, 10.0)
        .output_interval(config.sample_period)
        .run()
        .expect("valid run")
        .completed()
        .expect("the run completes");
    Record::from_rig(&run, rig.samples()).expect("samples on the output grid")
}

/// The `identify` group.
pub fn identify_group(c: &mut Criterion) {
    let record = platform_log();
    let options = Options::default();
    // The bench measures a successful identification, not an early refusal.
    identify::identify(&record, &options).expect("the experiment identifies");
    let mut g = c.benchmark_group("identify");
    g.bench_function("platform-10s", |b| {
        b.iter(|| identify::identify(black_box(&record), black_box(&options)).expect("identifies"))
    });
    g.finish();
}
