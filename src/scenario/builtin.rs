//! The paper's runs as scenarios.

use nalgebra::Vector2;

use super::schema::{
    ControllerSpec, Feedforward, HSpec, InitialSpec, IntegratorSpec, Law, Scenario, SegmentSpec, TargetSpec,
    default_output_dt,
};
use crate::paper::{KappaQ, PaperScenario};

/// Sampling period of the `platform` built-in's controller, s (500 Hz, as the emulated rig).
pub const PLATFORM_SAMPLE_PERIOD: f64 = 0.002;

impl Scenario {
    /// The names of the built-in scenarios.
    pub const BUILT_IN: [&'static str; 6] = ["fig5", "fig5-caption", "fig6", "fig6-caption", "platform", "fig5-bench"];

    /// A built-in scenario by name (see [`Scenario::BUILT_IN`] and
    /// [`Scenario::describe_built_in`]).
    pub fn built_in(name: &str) -> Option<Scenario> {
        // The paper's set-ups live in one place, `crate::paper`; these are their file form.
        let paper = match name {
            "fig5" | "fig5-bench" => PaperScenario::fig5(KappaQ::Text),
            "fig5-caption" => PaperScenario::fig5(KappaQ::Caption),
            "fig6" => PaperScenario::fig6(KappaQ::Text),
            "fig6-caption" => PaperScenario::fig6(KappaQ::Caption),
            "platform" => PaperScenario::platform(),
            _ => return None,
        };
        // The paper's set-ups are valid by construction (tests/it/figures.rs builds each).
        let mut s = Scenario::from(&paper.ok()?);
        match name {
            "platform" => s.controller.sample_period = Some(PLATFORM_SAMPLE_PERIOD),
            "fig5-bench" => {
                s.h = HSpec::SineViscous { a: -0.3, mu: -0.1 };
                s.controller.feedforward = Some(Feedforward::Linear);
            }
            _ => {}
        }
        Some(s)
    }

    /// One line saying what built-in `name` runs, or `None` for an unknown name.
    pub fn describe_built_in(name: &str) -> Option<&'static str> {
        Some(match name {
            "fig5" => "Fig. 5: two segments to (-pi/14, -pi/24) 1/m (the text's target), k1 = 20, k2 = 8, h = 0",
            "fig5-caption" => "Fig. 5 with the caption's target (-pi/14, -pi/64) 1/m",
            "fig6" => "Fig. 6: segment 1 to (-pi/14, -pi/24), segment 2 to (+pi/14, -pi/24) 1/m",
            "fig6-caption" => "Fig. 6 with the caption's kappa_q = -pi/64 1/m",
            "platform" => {
                "Section VI: segment 3 of 3 to (-1.2, 1.8) 1/m over 4 s, a 500 Hz digital controller \
                 (no sensor or motor models)"
            }
            "fig5-bench" => {
                "the benchmark: Fig. 5 with h = -0.3 sin(l kappa) - 0.1 dkappa (SineViscous) and \
                 linear feedforward"
            }
            _ => return None,
        })
    }
}

impl From<&PaperScenario> for Scenario {
    /// The file form of one of the paper's runs: PD with feedforward from the plant's
    /// model (`h = 0`), the crate's default integrator and 0.01 s output. Segments that
    /// differ from the first get a `[[segment]]` table each.
    fn from(p: &PaperScenario) -> Self {
        let arm = p.arm();
        let plant = arm.segments()[0].params();
        let mut segment: Vec<SegmentSpec> =
            arm.segments().iter().map(|s| SegmentSpec::between(plant, s.params())).collect();
        while segment.last().is_some_and(|s| *s == SegmentSpec::default()) {
            segment.pop();
        }
        let (k1, k2) = p.gains();
        let pair = |v: Vector2<f64>| [v.x, v.y];
        let initial = p.initial();
        let n = arm.n_segments();
        let at_rest = initial.as_slice().iter().all(|v| *v == 0.0);
        Scenario {
            segments: n,
            t_end: p.t_end(),
            output_dt: default_output_dt(),
            plant,
            segment,
            target: TargetSpec { kappa: p.target().iter().copied().map(pair).collect() },
            initial: (!at_rest).then(|| InitialSpec {
                kappa: Some((0..n).map(|i| pair(initial.kappa(i))).collect()),
                dkappa: Some((0..n).map(|i| pair(initial.dkappa(i))).collect()),
            }),
            controller: ControllerSpec {
                law: Law::PdFeedforward,
                feedforward: Some(Feedforward::Model),
                k1: k1.into(),
                k2: k2.into(),
                torque_limit: None,
                sample_period: None,
            },
            h: HSpec::None,
            uncertainty: None,
            integrator: IntegratorSpec::default(),
            excitation: None,
        }
    }
}
