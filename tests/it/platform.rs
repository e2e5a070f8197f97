//! Platform emulation (Section VI, Figs. 8–9): limits against the core loops, and the
//! scenario's physics on the emulated rig.

use flexarm::control::Sampled;
use flexarm::paper::PaperScenario;
use flexarm::platform::{ControllerSample, PlatformConfig, RateEstimator, Rig};
use flexarm::prelude::*;

/// A platform run: the true trajectory and the controller's sample records.
#[derive(Debug, PartialEq)]
struct PlatformRun {
    trajectory: Trajectory,
    samples: Vec<ControllerSample>,
}

fn platform_run(config: PlatformConfig, t_end: f64) -> PlatformRun {
    let sc = PaperScenario::platform().unwrap();
    let law = sc.controller().unwrap();
    let mut rig = Rig::new(sc.arm(), &law, config).unwrap();
    let run = Simulation::new(sc.arm(), &NoH, &mut rig).time_span(0.0, t_end).output_interval(0.01).run().unwrap();
    assert!(run.outcome.is_completed(), "{:?}", run.outcome);
    PlatformRun { trajectory: run.trajectory, samples: rig.into_samples() }
}

/// Largest `|κ_a − κ_b|` over all samples and components (same output grid).
fn max_deviation(a: &Trajectory, b: &Trajectory) -> f64 {
    assert_eq!(a.len(), b.len());
    let n2 = 2 * a.n_segments();
    (0..a.len()).flat_map(|k| (0..n2).map(move |j| (a.state(k)[j] - b.state(k)[j]).abs())).fold(0.0, f64::max)
}

#[test]
fn ideal_rig_reproduces_the_core_sampled_loop() {
    let sc = PaperScenario::platform().unwrap();
    let period = 0.01;
    let run = platform_run(PlatformConfig::ideal(period), 2.0);
    let mut law = Sampled::new(sc.controller().unwrap(), period).unwrap();
    let core = Simulation::new(sc.arm(), &NoH, &mut law)
        .time_span(0.0, 2.0)
        .output_interval(0.01)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let d = max_deviation(&run.trajectory, &core);
    eprintln!("platform vs core Sampled: {d:e}");
    assert!(d < 1e-7, "platform vs core Sampled: {d:e}");
}

#[test]
fn motor_lag_to_zero_approaches_the_ideal_sampled_run() {
    let period = 0.005;
    let reference = platform_run(PlatformConfig::ideal(period), 2.0);
    let devs: Vec<f64> = [1e-2, 1e-3, 1e-4]
        .iter()
        .map(|&tm| {
            let config = PlatformConfig { motor_time_constant: tm, ..PlatformConfig::ideal(period) };
            max_deviation(&platform_run(config, 2.0).trajectory, &reference.trajectory)
        })
        .collect();
    eprintln!("motor lag 1e-2, 1e-3, 1e-4: {devs:?}");
    // First order in T_m: each decade of T_m gains about a decade.
    assert!(devs[0] > 5.0 * devs[1] && devs[1] > 5.0 * devs[2], "{devs:?}");
    assert!(devs[2] < 5e-4, "{devs:?}");
}

#[test]
fn fast_ideal_sampling_approaches_the_continuous_run() {
    let sc = PaperScenario::platform().unwrap();
    let mut law = sc.controller().unwrap();
    let continuous = Simulation::new(sc.arm(), &NoH, &mut law)
        .time_span(0.0, 2.0)
        .output_interval(0.01)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    let devs: Vec<f64> = [4e-3, 1e-3, 2.5e-4]
        .iter()
        .map(|&t| max_deviation(&platform_run(PlatformConfig::ideal(t), 2.0).trajectory, &continuous))
        .collect();
    eprintln!("ZOH period 4e-3, 1e-3, 2.5e-4: {devs:?}");
    // Zero-order hold is a first-order approximation: quartering T quarters the error.
    assert!(devs[0] > 3.0 * devs[1] && devs[1] > 3.0 * devs[2], "{devs:?}");
    assert!(devs[2] < 1e-3, "{devs:?}");
}

#[test]
fn emulated_rig_stays_in_band_of_the_ideal_run_and_settles_within_sensor_resolution() {
    let sc = PaperScenario::platform().unwrap();
    let ideal = sc.simulate(0.01).unwrap();
    let (mut band, mut worst): (f64, f64) = (0.0, 0.0);
    let mut resolution = 0.0;
    for seed in 0..4 {
        let config = PlatformConfig { seed, ..PlatformConfig::default() };
        resolution = config.curvature_resolution(sc.arm().segments()[2].length());
        let run = platform_run(config, sc.t_end());
        band = band.max(max_deviation(&run.trajectory, &ideal));
        // After 3 s, every component of every segment is within the curvature resolution Δ/l.
        let traj = &run.trajectory;
        for k in 0..traj.len() {
            if traj.times()[k] < 3.0 {
                continue;
            }
            for (i, goal) in sc.target().iter().enumerate() {
                worst = worst.max((traj.kappa(k, i) - goal).abs().max());
            }
        }
    }
    eprintln!("band {band}, final error {worst}, resolution {resolution}");
    // Stated band: the delays of sampling, rate filter and motor lag, with noise and
    // quantisation, stay below 0.05 1/m against a 1.8 1/m step (measured: 0.033).
    assert!(band < 0.05, "deviation from the ideal run: {band}");
    assert!(worst <= resolution, "final error {worst} vs resolution {resolution}");
}

#[test]
fn runs_are_reproducible_from_the_seed() {
    let a = platform_run(PlatformConfig::default(), 0.5);
    let b = platform_run(PlatformConfig::default(), 0.5);
    assert_eq!(a, b);
    let c = platform_run(PlatformConfig { seed: 7, ..PlatformConfig::default() }, 0.5);
    assert_ne!(a.samples, c.samples);
}

#[test]
fn commands_and_motor_torques_respect_the_limit_and_readings_lie_on_the_encoder_grid() {
    let config = PlatformConfig { torque_limit: Some(30.0), ..PlatformConfig::default() };
    let run = platform_run(config, 1.0);
    let limit = 30.0;
    let mut saturated = false;
    for s in &run.samples {
        for &c in &s.command {
            assert!(c.abs() <= limit);
            saturated |= c.abs() == limit;
        }
        // Cumulative angles l·Σκ are multiples of Δ.
        let l = 0.5;
        let (mut theta, mut q) = (0.0, 0.0);
        for i in 0..3 {
            theta += l * s.measured[2 * i];
            q += l * s.measured[2 * i + 1];
            for a in [theta, q] {
                let steps = a / config.sensor_resolution;
                assert!((steps - steps.round()).abs() < 1e-6, "{a} is not on the grid");
            }
        }
    }
    assert!(saturated, "the 30 N·m limit is reached in this run");
    let traj = &run.trajectory;
    for k in 0..traj.len() {
        assert!(traj.torques(k).iter().all(|t| t.abs() <= limit + 1e-9));
    }
}

#[test]
fn filtered_difference_estimates_the_rate_of_a_clean_signal() {
    // Without noise and quantisation the filtered difference lags the true rate by about
    // T/2 + T_f: after the transient it tracks the decaying rate closely.
    let config = PlatformConfig {
        rate: RateEstimator::FilteredDifference { time_constant: 2e-3 },
        ..PlatformConfig::ideal(1e-3)
    };
    let run = platform_run(config, 1.0);
    let traj = &run.trajectory;
    // Output every 0.01 s, samples every 1e-3 s: sample 10k is at output k.
    for k in 20..traj.len() - 1 {
        let s = &run.samples[10 * k];
        assert!((s.t - traj.times()[k]).abs() < 1e-12);
        let truth = traj.dkappa(k, 2).y;
        assert!((s.rate_estimate[5] - truth).abs() < 0.05 + 0.01 * truth.abs(), "t = {}", s.t);
    }
}

#[test]
fn invalid_configurations_are_rejected_with_the_field_name() {
    let sc = PaperScenario::platform().unwrap();
    for (config, field) in [
        (PlatformConfig { sample_period: 0.0, ..PlatformConfig::default() }, "sample_period"),
        (PlatformConfig { sensor_noise: -1.0, ..PlatformConfig::default() }, "sensor_noise"),
        (PlatformConfig { sensor_resolution: f64::NAN, ..PlatformConfig::default() }, "sensor_resolution"),
        (PlatformConfig { torque_limit: Some(0.0), ..PlatformConfig::default() }, "torque_limit"),
        (PlatformConfig { motor_time_constant: -1e-3, ..PlatformConfig::default() }, "motor_time_constant"),
        (
            PlatformConfig {
                rate: RateEstimator::FilteredDifference { time_constant: f64::INFINITY },
                ..PlatformConfig::default()
            },
            "rate.time_constant",
        ),
    ] {
        let law = sc.controller().unwrap();
        match Rig::new(sc.arm(), &law, config) {
            Err(Error::InvalidParameter { field: f, .. }) => assert_eq!(f, field),
            Err(e) => panic!("{field}: unexpected error {e}"),
            Ok(_) => panic!("{field}: accepted"),
        }
    }
    let law = sc.controller().unwrap();
    let wrong_arm = Arm::paper(2).unwrap();
    assert!(matches!(Rig::new(&wrong_arm, &law, PlatformConfig::default()), Err(Error::DimensionMismatch { .. })));
}

#[test]
fn an_output_time_a_few_ulps_past_a_sample_instant_is_that_instant_after_its_update() {
    // 3·0.1 = 0.30000000000000004 lies 5.6e-17 s past the sample instant 1·0.3. It is
    // emitted at the instant, after the controller's update there, with the state the
    // controller sampled: the rate sensor is exact, so the recorded rate is bit for bit
    // the sampled one, and the torque is the new command. (Waiting for the next step
    // instead would, without dense output, force a step of 5.6e-17 s.)
    let sc = PaperScenario::platform().unwrap();
    for integ in [
        Box::new(ExplicitRk::dopri5(1e-8, 1e-10).unwrap()) as Box<dyn Integrator>,
        Box::new(SemiImplicitEuler::new(1e-3).unwrap()),
    ] {
        let name = integ.name().to_owned();
        let law = sc.controller().unwrap();
        let mut rig = Rig::new(sc.arm(), &law, PlatformConfig::ideal(0.3)).unwrap();
        let sim = Simulation::new(sc.arm(), &NoH, &mut rig).time_span(0.0, 0.9).output_interval(0.1);
        let run = sim.boxed_integrator(integ).run().unwrap();
        assert!(run.outcome.is_completed(), "{name}: {:?}", run.outcome);
        let traj = &run.trajectory;
        assert_eq!(traj.len(), 10, "{name}");
        let (k, sample) = (3, &rig.samples()[1]);
        assert!(traj.times()[k] > sample.t && traj.times()[k] - sample.t < 1e-15, "{name}");
        for i in 0..3 {
            assert_eq!([traj.dkappa(k, i).x, traj.dkappa(k, i).y], sample.rate_estimate[2 * i..2 * i + 2], "{name}");
            assert_eq!(traj.torques(k)[2 * i..2 * i + 2], sample.command[2 * i..2 * i + 2], "{name}");
        }
    }
}
