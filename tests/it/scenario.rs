//! Scenario files: parsing, validation with key names, built-ins and exact round trips.

use flexarm::Outcome;
use flexarm::scenario::{Format, Scenario};

fn parse_toml(text: &str) -> Scenario {
    Scenario::parse(text, Format::Toml).unwrap_or_else(|e| panic!("{e}\n{text}"))
}

const FIG5: &str = r#"
segments = 2
t_end = 10.0
output_dt = 0.01
[plant]
inertia = 0.05
damping = 0.5
elastic = 0.8
stiffness = 2.0
length = 0.5
[target]
kappa = [[-0.2243994752564138, -0.1308996938995747], [-0.2243994752564138, -0.1308996938995747]]
[initial]
kappa = [[0.0, 0.0], [0.0, 0.0]]
dkappa = [[0.0, 0.0], [0.0, 0.0]]
[controller]
law = "pd-feedforward"
feedforward = "model"
k1 = 20.0
k2 = 8.0
[h]
model = "sine-viscous"
a = -0.3
mu = -0.1
[uncertainty]
class = "both"
eta1 = 1.0
eta2 = 0.3
[integrator]
method = "dopri5"
rtol = 1e-8
atol = 1e-10
dt = 1e-3
"#;

#[test]
fn the_issue_template_parses_and_runs() {
    let s = parse_toml(FIG5);
    let traj = s.run().unwrap().completed().unwrap();
    assert_eq!(traj.len(), 1001);
    assert_eq!(traj.times().last(), Some(&10.0));
    // Feedforward from the plant's own model: on target.
    let k = traj.kappa(1000, 1);
    assert!((k.x + std::f64::consts::PI / 14.0).abs() < 1e-6 && (k.y + std::f64::consts::PI / 24.0).abs() < 1e-6);
}

#[test]
fn every_built_in_round_trips_through_toml_and_json_bit_for_bit() {
    for name in Scenario::BUILT_IN {
        let s = Scenario::built_in(name).unwrap();
        let toml = s.to_toml();
        assert_eq!(parse_toml(&toml), s, "{name}:\n{toml}");
        assert_eq!(Scenario::parse(&s.to_json(), Format::Json).unwrap(), s, "{name}");
    }
    assert!(Scenario::built_in("fig7").is_none());
}

#[test]
fn built_in_fig5_bench_reproduces_the_published_reference() {
    let traj = Scenario::built_in("fig5-bench").unwrap().run().unwrap().completed().unwrap();
    let k = traj.kappa(traj.len() - 1, 0);
    assert!((k.x - -0.208397863149).abs() < 1e-9 && (k.y - -0.121555060172).abs() < 1e-9, "{k}");
}

fn invalid_key(text: &str) -> String {
    match parse_toml(text).prepare() {
        Err(e) => e.key,
        Ok(_) => panic!("accepted:\n{text}"),
    }
}

#[test]
fn every_invalid_value_is_reported_with_its_key() {
    let cases = [
        ("inertia = 0.05", "inertia = -0.05", "plant.inertia"),
        ("inertia = 0.05", "inertia = nan", "plant.inertia"),
        ("length = 0.5", "length = 0.0", "plant.length"),
        ("stiffness = 2.0", "stiffness = inf", "plant.stiffness"),
        ("damping = 0.5", "damping = -1.0", "plant.damping"),
        ("elastic = 0.8", "elastic = -0.8", "plant.elastic"),
        ("segments = 2", "segments = 0", "segments"),
        ("segments = 2", "segments = 1000000000000", "segments"),
        ("t_end = 10.0", "t_end = 0.0", "t_end"),
        ("t_end = 10.0", "t_end = -inf", "t_end"),
        ("output_dt = 0.01", "output_dt = 0.0", "output_dt"),
        ("output_dt = 0.01", "output_dt = 1e-12", "output_dt"),
        ("k1 = 20.0", "k1 = -20.0", "controller.k1"),
        ("k2 = 8.0", "k2 = nan", "controller.k2"),
        ("rtol = 1e-8", "rtol = 0.0", "integrator.rtol"),
        ("atol = 1e-10", "atol = -1e-10", "integrator.atol"),
        ("eta1 = 1.0", "eta1 = -1.0", "uncertainty.eta1"),
        ("a = -0.3", "a = inf", "h.a"),
        (
            "kappa = [[-0.2243994752564138, -0.1308996938995747], [-0.2243994752564138, -0.1308996938995747]]",
            "kappa = [[-0.2243994752564138, -0.1308996938995747]]",
            "target.kappa",
        ),
        (
            "kappa = [[-0.2243994752564138, -0.1308996938995747], [-0.2243994752564138, -0.1308996938995747]]",
            "kappa = [[-0.2243994752564138, nan], [-0.2243994752564138, -0.1308996938995747]]",
            "target.kappa[0][1]",
        ),
        ("dkappa = [[0.0, 0.0], [0.0, 0.0]]", "dkappa = [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]", "initial.dkappa"),
    ];
    for (from, to, key) in cases {
        assert!(FIG5.contains(from), "{from}");
        let text = FIG5.replacen(from, to, 1);
        assert_eq!(invalid_key(&text), key, "{to}");
        // Every key can be located for the one-line message.
        assert!(Format::Toml.line_of(&text, key).is_some(), "{key}");
    }
    let fixed = FIG5.replace("method = \"dopri5\"", "method = \"rk4\"");
    assert_eq!(invalid_key(&fixed.replace("dt = 1e-3", "dt = 0.0")), "integrator.dt");
    assert_eq!(invalid_key(&fixed.replace("dt = 1e-3", "dt = 1e-12")), "integrator.dt");
    let sampled = FIG5.replace("k2 = 8.0", "k2 = 8.0\nsample_period = 1e-300");
    assert_eq!(invalid_key(&sampled), "controller.sample_period");
    let pd = FIG5.replace("law = \"pd-feedforward\"", "law = \"pd\"");
    assert_eq!(invalid_key(&pd), "controller.feedforward");
}

#[test]
fn structural_errors_name_the_key_and_line() {
    let unknown = FIG5.replace("damping = 0.5", "dampening = 0.5");
    let err = Scenario::parse(&unknown, Format::Toml).unwrap_err();
    assert!(err.message.contains("dampening") && err.line == Some(7), "{err:?}");
    assert_eq!(err.key.as_deref(), Some("plant.dampening"));
    let wrong_type = FIG5.replace("k1 = 20.0", "k1 = \"twenty\"");
    let err = Scenario::parse(&wrong_type, Format::Toml).unwrap_err();
    assert_eq!(err.line, Some(19), "{err:?}");
    assert_eq!(err.key.as_deref(), Some("controller.k1"), "{err:?}");
    assert_eq!(
        err.to_string(),
        "controller.k1 (line 19): invalid type: string \"twenty\", expected a number, or an array of [theta, q] rows (one per segment)"
    );
    for (from, to, word, key) in [
        ("method = \"dopri5\"", "method = \"euler\"", "euler", "integrator.method"),
        ("law = \"pd-feedforward\"", "law = \"pid\"", "pid", "controller.law"),
        ("model = \"sine-viscous\"", "model = \"coulomb\"", "coulomb", "h.model"),
        ("class = \"both\"", "class = \"either\"", "either", "uncertainty.class"),
    ] {
        let err = Scenario::parse(&FIG5.replace(from, to), Format::Toml).unwrap_err();
        assert!(err.message.contains(word) && err.line.is_some(), "{err:?}");
        assert_eq!(err.key.as_deref(), Some(key), "{err:?}");
    }
    assert!(Scenario::parse("", Format::Toml).unwrap_err().message.contains("empty"));
    assert!(Scenario::parse("segments = [", Format::Toml).is_err());
    assert!(Scenario::parse("{\"segments\": 2", Format::Json).is_err());
    let missing = FIG5.replace("t_end = 10.0\n", "");
    assert!(Scenario::parse(&missing, Format::Toml).unwrap_err().message.contains("t_end"));
}

#[test]
fn a_diverging_scenario_keeps_its_samples() {
    // Long, soft, light and undamped segments without feedback: EI* = EI/l − (l/2)c < 0 and
    // κ grows like e^{√(−EI*/I_p) t} = e^{2000 t} until it overflows.
    let text = FIG5
        .replace("inertia = 0.05", "inertia = 1e-6")
        .replace("damping = 0.5", "damping = 0.0")
        .replace("stiffness = 2.0", "stiffness = 1e-3")
        .replace("length = 0.5", "length = 10.0")
        .replace("model = \"sine-viscous\"\na = -0.3\nmu = -0.1", "model = \"none\"")
        .replace("k1 = 20.0", "k1 = 0.0")
        .replace("k2 = 8.0", "k2 = 0.0")
        .replace("[initial]\nkappa = [[0.0, 0.0], [0.0, 0.0]]", "[initial]\nkappa = [[0.1, 0.0], [0.0, 0.0]]")
        .replace("feedforward = \"model\"", "feedforward = \"linear\"");
    let s = parse_toml(&text);
    let run = s.run().unwrap();
    let Outcome::Diverged(source) = run.outcome else { panic!("expected a failed run, got {:?}", run.outcome) };
    // Overflow near t = ln(1e308 / 0.1) / 2000 ≈ 0.36 s.
    assert!(source.t > 0.2 && source.t < 0.5, "{source:?}");
    let trajectory = run.trajectory;
    assert!(!trajectory.is_empty() && *trajectory.times().last().unwrap() <= source.t);
}

#[test]
fn a_curvature_row_of_the_wrong_length_is_an_error_naming_key_row_and_line() {
    // toml reads a `[f64; 2]` from a longer array by dropping the rest: the junk row
    // below used to drive the arm to (0.5, 0.25) without a word.
    let junk = "segments = 1\nt_end = 1.0\n[target]\nkappa = [[0.5, 0.25, 99, \"junk\", [1]]]\n\
                [controller]\nlaw = \"pd-feedforward\"\nk1 = 20.0\nk2 = 8.0\n";
    let err = Scenario::parse(junk, Format::Toml).unwrap_err();
    assert_eq!(err.line, Some(4), "{err:?}");
    assert_eq!(err.key.as_deref(), Some("target.kappa[0]"), "{err:?}");
    assert_eq!(err.message, "expected 2 numbers [theta, q], found 5");
    let target = "kappa = [[-0.2243994752564138, -0.1308996938995747], [-0.2243994752564138, -0.1308996938995747]]";
    let cases = [
        (target, "kappa = [[-0.2243994752564138, -0.1308996938995747, 3.0], [0.0, 0.0]]", 12, "target.kappa[0]", 3),
        (target, "kappa = [[0.0, 0.0], [-0.2243994752564138]]", 12, "target.kappa[1]", 1),
        (target, "kappa = [[0.0, 0.0], []]", 12, "target.kappa[1]", 0),
        (
            "kappa = [[0.0, 0.0], [0.0, 0.0]]\ndkappa",
            "kappa = [[0.0, 0.0, 0.0], [0.0, 0.0]]\ndkappa",
            14,
            "initial.kappa[0]",
            3,
        ),
        (
            "dkappa = [[0.0, 0.0], [0.0, 0.0]]",
            "dkappa = [[0.0, 0.0], [0.0, 0.0, 1.0, 2.0]]",
            15,
            "initial.dkappa[1]",
            4,
        ),
        // A multi-line array: the line is the row's own.
        (target, "kappa = [\n  [0.0, 0.0],\n  [0.0, 0.0, 7.0],\n]", 14, "target.kappa[1]", 3),
    ];
    for (from, to, line, key, found) in cases {
        assert!(FIG5.contains(from), "{from}");
        let text = FIG5.replacen(from, to, 1);
        let err = Scenario::parse(&text, Format::Toml).unwrap_err();
        assert_eq!(err.line, Some(line), "{to}: {err:?}");
        assert_eq!(err.key.as_deref(), Some(key), "{to}: {err:?}");
        assert_eq!(err.message, format!("expected 2 numbers [theta, q], found {found}"), "{to}");
    }
    // A non-number inside a row, and a flat array, name the key too.
    let err = Scenario::parse(&FIG5.replacen(target, "kappa = [[0.0, \"x\"], [0.0, 0.0]]", 1), Format::Toml);
    let err = err.unwrap_err();
    assert!(err.line == Some(12) && err.message.starts_with("invalid type"), "{err:?}");
    assert_eq!(err.key.as_deref(), Some("target.kappa[0][1]"), "{err:?}");
    let err = Scenario::parse(&FIG5.replacen(target, "kappa = [0.1, 0.2]", 1), Format::Toml).unwrap_err();
    assert!(err.line == Some(12) && err.key.as_deref() == Some("target.kappa[0]"), "{err:?}");
}

#[test]
fn json_rows_of_the_wrong_length_name_the_key_and_line() {
    let json = "{\n  \"segments\": 1,\n  \"t_end\": 1.0,\n  \"target\": {\"kappa\": [[0.5, 0.25, 99, \"junk\", [1]]]},\n  \
                \"controller\": {\"law\": \"pd-feedforward\", \"k1\": 20.0, \"k2\": 8.0}\n}\n";
    let err = Scenario::parse(json, Format::Json).unwrap_err();
    assert_eq!(err.line, Some(4), "{err:?}");
    assert_eq!(err.to_string(), "target.kappa[0] (line 4): expected 2 numbers [theta, q], found 5");
    let short = json
        .replace("[[0.5, 0.25, 99, \"junk\", [1]]]", "[[0.5, 0.25]]")
        .replace("\"controller\"", "\"initial\": {\"dkappa\": [[0.0]]},\n  \"controller\"");
    let err = Scenario::parse(&short, Format::Json).unwrap_err();
    assert_eq!(err.key.as_deref(), Some("initial.dkappa[0]"), "{err:?}");
    assert_eq!(err.message, "expected 2 numbers [theta, q], found 1", "{err:?}");
    // Two-number rows and an explicit `null` for an optional array still read.
    let ok = short.replace("\"dkappa\": [[0.0]]", "\"kappa\": null, \"dkappa\": [[0.0, 1.0]]");
    let s = Scenario::parse(&ok, Format::Json).unwrap_or_else(|e| panic!("{e}\n{ok}"));
    assert_eq!(s.target.kappa, vec![[0.5, 0.25]]);
    let init = s.initial.unwrap();
    assert_eq!((init.kappa, init.dkappa), (None, Some(vec![[0.0, 1.0]])));
}

#[test]
fn zero_elastic_with_feedforward_is_blamed_on_plant_elastic() {
    let text = FIG5.replace("elastic = 0.8", "elastic = 0.0");
    let err = parse_toml(&text).prepare().unwrap_err();
    assert_eq!(err.key, "plant.elastic", "{err:?}");
    assert!(err.message.contains("c* = 0"), "{err:?}");
    assert_eq!(Format::Toml.line_of(&text, &err.key), Some(8));
    // Plain PD needs no feedforward torque: c* = 0 is a (useless) valid plant there.
    let pd = text.replace("law = \"pd-feedforward\"\nfeedforward = \"model\"", "law = \"pd\"");
    assert!(parse_toml(&pd).prepare().is_ok());
}

/// A tapered arm: each segment shorter, stiffer per length and lighter than the one below.
const TAPERED: &str = r#"
segments = 4
t_end = 4.0
[plant]
inertia = 0.05
stiffness = 2.0
length = 0.5
[[segment]]
length = 0.6
inertia = 0.08
[[segment]]
length = 0.5
[[segment]]
length = 0.4
inertia = 0.03
stiffness = 1.6
[[segment]]
length = 0.3
inertia = 0.02
stiffness = 1.2
damping = 0.3
[target]
kappa = [[-0.2, -0.1], [-0.3, 0.1], [0.2, 0.2], [0.4, -0.3]]
[controller]
law = "pd-feedforward"
k1 = 20.0
k2 = 8.0
"#;

#[test]
fn a_tapered_arm_in_toml_runs_bit_for_bit_as_the_same_arm_built_in_rust() {
    use flexarm::control::PdFeedforward;
    use flexarm::integrate::ExplicitRk;
    use flexarm::model::{Arm, NoH, Segment, SegmentParams};
    use flexarm::sim::Simulation;
    use nalgebra::Vector2;

    let from_file = parse_toml(TAPERED).run().unwrap().completed().unwrap();
    let base = SegmentParams::default();
    let params = [
        SegmentParams { length: 0.6, inertia_density: 0.08, ..base },
        SegmentParams { length: 0.5, ..base },
        SegmentParams { length: 0.4, inertia_density: 0.03, stiffness: 1.6, ..base },
        SegmentParams { length: 0.3, inertia_density: 0.02, stiffness: 1.2, damping: 0.3, ..base },
    ];
    let arm = Arm::new(params.iter().map(|p| Segment::new(*p).unwrap()).collect()).unwrap();
    assert!(!arm.is_uniform());
    let target = [Vector2::new(-0.2, -0.1), Vector2::new(-0.3, 0.1), Vector2::new(0.2, 0.2), Vector2::new(0.4, -0.3)];
    let mut law = PdFeedforward::new(&arm, 20.0, 8.0, &target, &NoH).unwrap();
    let in_rust = Simulation::new(&arm, &NoH, &mut law)
        .integrator(ExplicitRk::dopri5(1e-8, 1e-10).unwrap())
        .time_span(0.0, 4.0)
        .output_interval(0.01)
        .run()
        .unwrap()
        .completed()
        .unwrap();
    assert_eq!(from_file.len(), 401);
    assert_eq!(from_file.times(), in_rust.times());
    for k in 0..from_file.len() {
        let (a, b) = (from_file.state(k), in_rust.state(k));
        assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()), "sample {k} differs");
        assert_eq!(from_file.torques(k), in_rust.torques(k));
    }
}

#[test]
fn segment_tables_override_the_plant_per_segment_and_name_their_keys() {
    let s = parse_toml(TAPERED);
    assert_eq!(s.segment.len(), 4);
    let arm = s.prepare().unwrap().arm;
    let lengths: Vec<f64> = arm.segments().iter().map(|g| g.length()).collect();
    assert_eq!(lengths, [0.6, 0.5, 0.4, 0.3]);
    // Keys the tables leave out keep [plant]'s value.
    assert_eq!(arm.segments()[1].inertia_density(), 0.05);
    assert_eq!(arm.segments()[3].elastic(), 0.8);
    // Fewer tables than segments: the rest keep [plant].
    let three = TAPERED.replacen("segments = 4", "segments = 5", 1).replace(
        "[[-0.2, -0.1], [-0.3, 0.1], [0.2, 0.2], [0.4, -0.3]]",
        "[[-0.2, -0.1], [-0.3, 0.1], [0.2, 0.2], [0.4, -0.3], [0.0, 0.0]]",
    );
    assert_eq!(parse_toml(&three).prepare().unwrap().arm.segments()[4].length(), 0.5);
    // Bad values name the table by its 0-based index, and the line.
    let bad =
        TAPERED.replacen("length = 0.5\n[[segment]]\nlength = 0.4", "length = -0.5\n[[segment]]\nlength = 0.4", 1);
    let err = parse_toml(&bad).prepare().unwrap_err();
    assert_eq!(err.key, "segment[1].length", "{err}");
    assert_eq!(Format::Toml.line_of(&bad, &err.key), Some(12));
    let bad = TAPERED.replacen("inertia = 0.03", "inertia = 0.0", 1);
    assert_eq!(parse_toml(&bad).prepare().unwrap_err().key, "segment[2].inertia");
    let bad = TAPERED.replacen("damping = 0.3", "elastic = 0.0", 1);
    assert_eq!(parse_toml(&bad).prepare().unwrap_err().key, "segment[3].elastic");
    // A bad [plant] value inherited by a table is the [plant] key's fault.
    let bad = TAPERED.replacen("stiffness = 2.0", "stiffness = -2.0", 1);
    assert_eq!(parse_toml(&bad).prepare().unwrap_err().key, "plant.stiffness");
    // More tables than segments; an unknown key; a wrong type: each names its key.
    let err = parse_toml(&TAPERED.replacen("segments = 4", "segments = 3", 1)).prepare().unwrap_err();
    assert_eq!(err.key, "segment", "{err}");
    assert!(err.message.contains("4 tables") && err.message.contains("segments = 3"), "{err}");
    let err = Scenario::parse(&TAPERED.replacen("damping = 0.3", "dampng = 0.3", 1), Format::Toml).unwrap_err();
    assert_eq!((err.key.as_deref(), err.line), (Some("segment[3].dampng"), Some(21)), "{err}");
    let err = Scenario::parse(&TAPERED.replacen("length = 0.4", "length = \"short\"", 1), Format::Toml).unwrap_err();
    assert_eq!((err.key.as_deref(), err.line), (Some("segment[2].length"), Some(14)), "{err}");
    // The same in JSON, and a round trip keeps the tables.
    let json = s.to_json();
    assert_eq!(Scenario::parse(&json, Format::Json).unwrap(), s);
    assert_eq!(parse_toml(&s.to_toml()), s);
    let err = Scenario::parse(&json.replacen("\"length\": 0.4", "\"length\": \"short\"", 1), Format::Json).unwrap_err();
    assert_eq!(err.key.as_deref(), Some("segment[2].length"), "{err}");
}

#[test]
fn templates_show_only_the_keys_the_method_uses_in_readable_numbers() {
    let mut s = Scenario::built_in("fig5").unwrap();
    let adaptive = s.to_toml();
    assert!(adaptive.contains("rtol = 1e-8\n") && adaptive.contains("atol = 1e-10\n"), "{adaptive}");
    assert!(!adaptive.contains("0.00000001") && !adaptive.contains("\ndt ="), "{adaptive}");
    assert!(adaptive.contains("k1 = 20.0\n") && adaptive.contains("output_dt = 0.01\n"), "{adaptive}");
    s.integrator.method = flexarm::scenario::IntegratorKind::Rk4;
    s.integrator.dt = 2.5e-5;
    let fixed = s.to_toml();
    assert!(fixed.contains("dt = 2.5e-5\n") && !fixed.contains("rtol"), "{fixed}");
    assert_eq!(parse_toml(&fixed), s);
    // Readable numbers read back bit for bit, large and small.
    s.controller.k1 = 1.234e17.into();
    s.t_end = 12345.678;
    s.target.kappa[0][0] = -3.3e-7;
    assert_eq!(parse_toml(&s.to_toml()), s);
    for name in Scenario::BUILT_IN {
        assert!(Scenario::describe_built_in(name).is_some_and(|d| !d.is_empty() && !d.contains('\n')), "{name}");
    }
}
