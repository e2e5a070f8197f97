//! The `flexarm` binary: every subcommand and every class of bad input, run as a user
//! would (exit status, the one-line message, the files written).

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

use flexarm::scenario::{Format, Scenario};

pub(crate) fn flexarm(args: &[&str], stdin: Option<&str>) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_flexarm"))
        .args(args)
        .stdin(if stdin.is_some() { Stdio::piped() } else { Stdio::null() })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary runs");
    if let Some(text) = stdin {
        child.stdin.take().unwrap().write_all(text.as_bytes()).unwrap();
    }
    child.wait_with_output().unwrap()
}

pub(crate) fn scratch(name: &str, contents: &str) -> PathBuf {
    crate::common::scratch_file("cli", name, contents)
}

pub(crate) fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts exit status 2 and a single stderr line containing every `needle`.
pub(crate) fn assert_bad_input(o: &Output, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "stderr: {err}");
    assert_eq!(err.lines().count(), 1, "one line expected: {err}");
    assert!(!err.contains("panicked") && !err.contains("backtrace"), "{err}");
    for n in needles {
        assert!(err.contains(n), "`{n}` missing from: {err}");
    }
}

#[test]
fn scenarios_lists_every_built_in() {
    let o = flexarm(&["scenarios"], None);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    let names: Vec<&str> = text.lines().filter_map(|l| l.split_whitespace().next()).collect();
    for required in ["fig5", "fig5-caption", "fig6", "fig6-caption", "platform", "fig5-bench"] {
        assert!(names.contains(&required), "{required} missing: {names:?}");
    }
}

#[test]
fn scenario_prints_a_template_that_parses_back_to_the_built_in() {
    let o = flexarm(&["scenario", "fig6"], None);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    assert_eq!(Scenario::parse(&text, Format::Toml).unwrap(), Scenario::built_in("fig6").unwrap());
    assert_bad_input(&flexarm(&["scenario", "fig7"], None), &["fig7", "fig5"]);
}

#[test]
fn simulate_writes_the_contracted_csv() {
    let o = flexarm(&["simulate", "fig5"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = String::from_utf8(o.stdout).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t,kappa_theta_1,kappa_q_1,dkappa_theta_1,dkappa_q_1,tau_theta_1,tau_q_1,\
         kappa_theta_2,kappa_q_2,dkappa_theta_2,dkappa_q_2,tau_theta_2,tau_q_2,tip_x,tip_y,tip_z"
    );
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 1001);
    let last = rows.last().unwrap();
    assert_eq!(last[0], 10.0);
    assert!(
        (last[1] + std::f64::consts::PI / 14.0).abs() < 1e-6 && (last[8] + std::f64::consts::PI / 24.0).abs() < 1e-6
    );
    // Bent arm: the tip has left the vertical axis but is still below the straight height 1 m.
    assert!(last[15].hypot(last[14]) > 0.01 && last[15] < 1.0 && rows[0][15] == 1.0);
}

#[test]
fn template_piped_back_reproduces_every_built_in_run_bit_for_bit() {
    for name in Scenario::BUILT_IN {
        let template = String::from_utf8(flexarm(&["scenario", name], None).stdout).unwrap();
        let direct = flexarm(&["simulate", name], None);
        let piped = flexarm(&["simulate", "-"], Some(&template));
        assert!(direct.status.success() && piped.status.success(), "{name}: {}", stderr(&piped));
        assert!(direct.stdout == piped.stdout, "{name}: piped run differs");
    }
}

#[test]
fn simulate_out_writes_a_file_and_json_scenarios_work() {
    let json = scratch("bench.json", &Scenario::built_in("fig5-bench").unwrap().to_json());
    let out = json.with_extension("csv");
    let o = flexarm(&["simulate", json.to_str().unwrap(), "--out", out.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(o.stdout.is_empty());
    let csv = std::fs::read_to_string(&out).unwrap();
    let last: Vec<f64> = csv.lines().last().unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    // fig5-bench reference: the loop's rest point (theory.md §7.4).
    assert!((last[1] - -0.208397863149).abs() < 1e-9 && (last[2] - -0.121555060172).abs() < 1e-9);
}

const TEMPLATE: &str = "segments = 2\nt_end = 1.0\noutput_dt = 0.1\n[plant]\ninertia = 0.05\n[target]\n\
kappa = [[-0.2, -0.1], [-0.2, -0.1]]\n[controller]\nlaw = \"pd-feedforward\"\nk1 = 20.0\nk2 = 8.0\n\
[h]\nmodel = \"sine-viscous\"\na = -0.3\nmu = -0.1\n[integrator]\nmethod = \"dopri5\"\n";

fn run_toml(name: &str, text: &str) -> (Output, String) {
    let path = scratch(name, text);
    let p = path.to_str().unwrap().to_owned();
    (flexarm(&["simulate", &p], None), p)
}

#[test]
fn the_test_template_is_valid() {
    let (o, _) = run_toml("ok.toml", TEMPLATE);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn missing_empty_and_unparsable_files_are_one_line_errors() {
    assert_bad_input(&flexarm(&["simulate", "/nonexistent/x.toml"], None), &["/nonexistent/x.toml", "cannot read"]);
    assert_bad_input(&flexarm(&["simulate", "nosuchname"], None), &["nosuchname", "built-in"]);
    let (o, p) = run_toml("empty.toml", "  \n");
    assert_bad_input(&o, &[&p, "empty"]);
    let (o, p) = run_toml("garbage.toml", "this is not [ toml or json\n");
    assert_bad_input(&o, &[&p, "line 1"]);
    let json = scratch("broken.json", "{\"segments\": 2,");
    assert_bad_input(&flexarm(&["simulate", json.to_str().unwrap()], None), &["broken.json"]);
}

#[test]
fn structural_errors_name_key_and_line() {
    let cases = [
        ("inertia = 0.05", "inertia = 0.05\nmass = 1.0", &["plant.mass", "line 6", "unknown field"][..]),
        ("k1 = 20.0", "k1 = \"twenty\"", &["controller.k1", "line 10", "invalid type"]),
        ("method = \"dopri5\"", "method = \"euler\"", &["integrator.method", "line 17", "euler"]),
        ("law = \"pd-feedforward\"", "law = \"pid\"", &["controller.law", "line 9", "pid"]),
        ("model = \"sine-viscous\"", "model = \"coulomb\"", &["h.model", "line 13", "coulomb"]),
        ("segments = 2", "segments = 2.5", &["segments", "line 1"]),
    ];
    for (from, to, needles) in cases {
        let (o, p) = run_toml("structural.toml", &TEMPLATE.replacen(from, to, 1));
        let mut all = vec![p.as_str()];
        all.extend_from_slice(needles);
        assert_bad_input(&o, &all);
    }
    let (o, _) =
        run_toml("class.toml", &format!("{TEMPLATE}[uncertainty]\nclass = \"either\"\neta1 = 1.0\neta2 = 0.3\n"));
    assert_bad_input(&o, &["uncertainty.class", "either"]);
}

#[test]
fn json_errors_name_the_key_as_toml_errors_do() {
    let mut doc: serde_json::Value = serde_json::from_str(&Scenario::built_in("fig5").unwrap().to_json()).unwrap();
    doc["controller"]["k1"] = serde_json::json!("high");
    let json = scratch("k1-high.json", &serde_json::to_string_pretty(&doc).unwrap());
    let o = flexarm(&["simulate", json.to_str().unwrap()], None);
    assert_bad_input(&o, &["k1-high.json", "controller.k1 (line ", "invalid type: string \"high\""]);
    let mut doc: serde_json::Value = serde_json::from_str(&Scenario::built_in("fig5").unwrap().to_json()).unwrap();
    doc["plant"]["mass"] = serde_json::json!(1.0);
    let json = scratch("mass.json", &serde_json::to_string_pretty(&doc).unwrap());
    assert_bad_input(&flexarm(&["simulate", json.to_str().unwrap()], None), &["plant.mass", "unknown field"]);
    let mut doc: serde_json::Value = serde_json::from_str(&Scenario::built_in("fig5").unwrap().to_json()).unwrap();
    doc["plant"]["inertia"] = serde_json::json!(-1.0);
    let json = scratch("inertia.json", &serde_json::to_string_pretty(&doc).unwrap());
    assert_bad_input(&flexarm(&["simulate", json.to_str().unwrap()], None), &["plant.inertia", "(got -1)"]);
}

#[test]
fn invalid_values_name_key_and_line() {
    let cases = [
        ("inertia = 0.05", "inertia = -0.05", "plant.inertia (line 5)"),
        ("inertia = 0.05", "inertia = nan", "plant.inertia (line 5)"),
        ("segments = 2", "segments = 0", "segments (line 1)"),
        ("segments = 2", "segments = 1000000000000", "segments (line 1)"),
        ("t_end = 1.0", "t_end = -1.0", "t_end (line 2)"),
        ("output_dt = 0.1", "output_dt = 0.0", "output_dt (line 3)"),
        ("k2 = 8.0", "k2 = -8.0", "controller.k2 (line 11)"),
        ("a = -0.3", "a = inf", "h.a (line 14)"),
        ("kappa = [[-0.2, -0.1], [-0.2, -0.1]]", "kappa = [[-0.2, -0.1]]", "target.kappa (line 7)"),
        ("kappa = [[-0.2, -0.1], [-0.2, -0.1]]", "kappa = [[-0.2, nan], [-0.2, -0.1]]", "target.kappa[0][1] (line 7)"),
        ("method = \"dopri5\"", "method = \"dopri5\"\nrtol = 0.0", "integrator.rtol (line 18)"),
        ("method = \"dopri5\"", "method = \"rk4\"\ndt = -1e-3", "integrator.dt (line 18)"),
    ];
    for (from, to, needle) in cases {
        let (o, p) = run_toml("value.toml", &TEMPLATE.replacen(from, to, 1));
        assert_bad_input(&o, &[&p, needle]);
    }
    let (o, _) = run_toml("initial.toml", &format!("{TEMPLATE}[initial]\ndkappa = [[0.0, 0.0]]\n"));
    assert_bad_input(&o, &["initial.dkappa", "expected 2"]);
}

#[test]
fn a_diverging_run_exits_3_and_keeps_the_csv_up_to_then() {
    let text = TEMPLATE
        .replace("inertia = 0.05", "inertia = 1e-6\ndamping = 0.0\nstiffness = 1e-3\nlength = 10.0")
        .replace("model = \"sine-viscous\"\na = -0.3\nmu = -0.1", "model = \"none\"")
        .replace("k1 = 20.0", "k1 = 0.0")
        .replace("k2 = 8.0", "k2 = 0.0")
        .replace("output_dt = 0.1", "output_dt = 0.01")
        + "[initial]\nkappa = [[0.1, 0.0], [0.0, 0.0]]\n";
    let path = scratch("diverge.toml", &text);
    let out = path.with_extension("csv");
    let o = flexarm(&["simulate", path.to_str().unwrap(), "--out", out.to_str().unwrap()], None);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("diverged at t = 0.3"), "{err}");
    let csv = std::fs::read_to_string(&out).unwrap();
    let last_t: f64 = csv.lines().last().unwrap().split(',').next().unwrap().parse().unwrap();
    assert!(
        csv.lines().count() > 30 && (0.3..0.4).contains(&last_t),
        "{} rows, last t = {last_t}",
        csv.lines().count()
    );
}

const SANITY: &str = "segments = 2\nt_end = 10.0\n[target]\nkappa = [[-0.2244, -0.1309], [-0.2244, -0.1309]]\n\
[controller]\nlaw = \"pd-feedforward\"\nk1 = 20.0\nk2 = 8.0\n[uncertainty]\nclass = \"both\"\neta1 = 1.0\neta2 = 0.3\n";

#[test]
fn certify_json_has_the_contracted_fields_and_the_model_md_figures() {
    let path = scratch("sanity.toml", SANITY);
    let o = flexarm(&["certify", path.to_str().unwrap(), "--json"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // The printed conditions hold (as they do for any gains) and come with a witness.
    assert_eq!(doc["printed"]["holds"], true);
    for k in ["alpha", "beta", "gamma"] {
        assert!(doc["printed"][k].as_f64().unwrap() > 0.0, "{k}");
    }
    // theory.md §5.5: tight V-rate 2σ ≈ 4.91; corrected ≈ 2 × 0.107 with the sharper envelope.
    let tight = doc["tight"]["rate"].as_f64().unwrap();
    assert!((tight - 4.91).abs() < 0.01 * 4.91, "{tight}");
    let corrected = doc["corrected"]["rate"].as_f64().unwrap();
    assert!((corrected - 0.214).abs() < 0.01 * 0.214, "{corrected}");
    for check in ["corrected", "tight"] {
        assert_eq!(doc[check]["certified"], true);
        let p = doc[check]["p"].as_array().unwrap();
        let (a, b, d) = (p[0][0].as_f64().unwrap(), p[0][1].as_f64().unwrap(), p[1][1].as_f64().unwrap());
        assert_eq!(p[1][0].as_f64().unwrap(), b, "{check}: P symmetric");
        assert!(a > 0.0 && a * d - b * b > 0.0, "{check}: P positive definite");
    }
}

#[test]
fn certify_reports_why_nothing_certifies_and_prints_text() {
    // Zero gains on an open-loop unstable plant: the printed conditions still "hold".
    let unstable = SANITY
        .replace("[target]", "[plant]\nstiffness = 0.1\nlength = 1.0\n[target]")
        .replace("k1 = 20.0", "k1 = 0.0")
        .replace("k2 = 8.0", "k2 = 0.0");
    let path = scratch("unstable.toml", &unstable);
    let o = flexarm(&["certify", path.to_str().unwrap(), "--json"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(doc["printed"]["holds"], true);
    for check in ["corrected", "tight"] {
        assert_eq!(doc[check]["certified"], false);
        assert!(doc[check]["rate"].is_null() && doc[check]["p"].is_null());
        assert_eq!(doc[check]["failure"]["kind"], "nominal-unstable", "{}", doc[check]["failure"]);
    }
    let text = flexarm(&["certify", path.to_str().unwrap()], None);
    let out = String::from_utf8(text.stdout).unwrap();
    assert!(out.contains("not a guarantee") && out.contains("tight: not certified"), "{out}");
}

#[test]
fn gain_map_writes_one_row_per_grid_point() {
    let path = scratch("map.toml", SANITY);
    let o = flexarm(&["gain-map", path.to_str().unwrap(), "--k1", "0:40:3", "--k2", "0:10:2"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert!(lines[0].starts_with("k1,k2,printed,"));
    assert_eq!(lines.len(), 1 + 3 * 2);
    assert!(lines[1].starts_with("0,0,"), "{}", lines[1]);
    let json = path.with_extension("json");
    let o = flexarm(
        &["gain-map", path.to_str().unwrap(), "--k1", "20:20:1", "--k2", "8:8:1", "--out", json.to_str().unwrap()],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rate = doc["points"][0]["tight_rate"].as_f64().unwrap();
    assert!((rate - 4.91).abs() < 0.05, "{rate}");
    let bad = flexarm(&["gain-map", path.to_str().unwrap(), "--k1", "0:40", "--k2", "0:1:2"], None);
    assert_eq!(bad.status.code(), Some(2));
    assert!(stderr(&bad).contains("MIN:MAX:STEPS"));
}

#[test]
fn over_long_curvature_rows_are_rejected_with_key_and_line() {
    // These used to run: toml dropped every entry after the second.
    let junk = TEMPLATE.replacen(
        "kappa = [[-0.2, -0.1], [-0.2, -0.1]]",
        "kappa = [[0.5, 0.25, 99, \"junk\", [1]], [-0.2, -0.1]]",
        1,
    );
    let (o, p) = run_toml("junk-row.toml", &junk);
    assert_bad_input(&o, &[&p, "line 7", "target.kappa[0]", "expected 2 numbers", "found 5"]);
    assert!(o.stdout.is_empty());
    let fig5 = String::from_utf8(flexarm(&["scenario", "fig5"], None).stdout).unwrap();
    let (line, row) = fig5.lines().enumerate().find(|(_, l)| l.starts_with("kappa = [[")).unwrap();
    let three = fig5.replacen(row, &row.replacen("], [", ", 3.0], [", 1), 1);
    let (o, p) = run_toml("fig5-three.toml", &three);
    assert_bad_input(&o, &[&p, &format!("line {}", line + 1), "target.kappa[0]", "found 3"]);
    // JSON: the same message, with the key and the line, not just "trailing characters".
    let mut doc: serde_json::Value = serde_json::from_str(&Scenario::built_in("fig5").unwrap().to_json()).unwrap();
    doc["target"]["kappa"][1] = serde_json::json!([0.1, 0.2, 0.3]);
    let json = scratch("long-row.json", &serde_json::to_string_pretty(&doc).unwrap());
    let o = flexarm(&["simulate", json.to_str().unwrap()], None);
    assert_bad_input(&o, &["long-row.json", "line ", "target.kappa[1]", "found 3"]);
}

#[test]
fn zero_elastic_is_blamed_on_plant_elastic_with_its_line() {
    let text = TEMPLATE.replacen("inertia = 0.05", "inertia = 0.05\nelastic = 0.0", 1);
    let (o, p) = run_toml("elastic.toml", &text);
    assert_bad_input(&o, &[&p, "plant.elastic (line 6)", "c* = 0"]);
    let o = flexarm(&["certify", &p], None);
    assert_bad_input(&o, &[&p, "plant.elastic (line 6)"]);
}

#[test]
fn gain_map_accepts_a_grid_whose_span_times_index_overflows() {
    // (hi - lo) * i = 2e308 overflowed to inf before the division by STEPS - 1.
    let o = flexarm(&["gain-map", "fig5", "--k1", "0:1e308:3", "--k2", "8:8:1"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = String::from_utf8(o.stdout).unwrap();
    let k1: Vec<f64> = csv.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    assert_eq!(k1, [0.0, 5e307, 1e308]);
    // Right at the top of the range the values stay finite and ordered, ends exact.
    let o = flexarm(&["gain-map", "fig5", "--k1", "1e308:1.7976931348623157e308:4", "--k2", "8:8:1"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = String::from_utf8(o.stdout).unwrap();
    let k1: Vec<f64> = csv.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    assert!(k1.windows(2).all(|w| w[0] < w[1]) && k1[0] == 1e308 && k1[3] == f64::MAX, "{k1:?}");
    // Ordinary grids keep their exact values.
    let o = flexarm(&["gain-map", "fig5", "--k1", "0:30:4", "--k2", "0:3:4"], None);
    let csv = String::from_utf8(o.stdout).unwrap();
    let k: Vec<String> = csv.lines().skip(1).map(|l| l.split(',').take(2).collect::<Vec<_>>().join(",")).collect();
    assert_eq!(k[..4], ["0,0", "0,1", "0,2", "0,3"]);
    assert_eq!(k[4], "10,0");
    assert_eq!(k[8..], ["20,0", "20,1", "20,2", "20,3", "30,0", "30,1", "30,2", "30,3"]);
}

#[test]
fn command_line_errors_are_one_line_and_help_and_version_are_not_errors() {
    let cases: [&[&str]; 7] = [
        &["gain-map", "fig5", "--k1", "-1:2:3", "--k2", "8:8:1"],
        &["gain-map", "fig5", "--k1=-1:2:3", "--k2", "8:8:1"],
        &["gain-map", "fig5", "--k1", "0:1:0", "--k2", "8:8:1"],
        &["simulate", "fig5", "--bogus"],
        &["certify"],
        &["frobnicate"],
        &[],
    ];
    for args in cases {
        assert_bad_input(&flexarm(args, None), &["flexarm: error: "]);
    }
    for k1 in [&["--k1=-1:2:3"][..], &["--k1", "-1:2:3"]] {
        let args: Vec<&str> = ["gain-map", "fig5"].iter().chain(k1).chain(&["--k2", "8:8:1"]).copied().collect();
        assert_bad_input(&flexarm(&args, None), &["--k1", "-1:2:3", "MIN <= MAX"]);
    }
    assert_bad_input(&flexarm(&["simulate", "fig5", "--bogus"], None), &["--bogus"]);
    assert_bad_input(&flexarm(&["certify"], None), &["<SCENARIO>"]);
    assert_bad_input(&flexarm(&[], None), &["subcommand", "simulate", "gain-map"]);
    for args in [&["--help"][..], &["--version"], &["simulate", "--help"], &["help", "gain-map"]] {
        let o = flexarm(args, None);
        assert!(o.status.success() && o.stderr.is_empty(), "{args:?}: {}", stderr(&o));
        assert!(!o.stdout.is_empty(), "{args:?}");
    }
    let help = String::from_utf8(flexarm(&["--help"], None).stdout).unwrap();
    assert!(help.contains("Usage:") && help.lines().count() > 5, "{help}");
}

/// Runs the binary, killing it (and failing) if it has not finished within `secs`.
fn flexarm_within(args: &[&str], secs: u64) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_flexarm"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary runs");
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed().as_secs() >= secs {
            child.kill().unwrap();
            let _ = child.wait();
            panic!("{args:?} still running after {secs} s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

#[test]
fn an_unwritable_out_path_fails_before_the_work() {
    let missing = std::env::temp_dir().join("flexarm-no-such-dir").join("sub").join("x.csv");
    let missing = missing.to_str().unwrap();
    // 5e8 fixed steps: minutes of work if the path were only tried afterwards.
    let long = TEMPLATE
        .replace("t_end = 1.0", "t_end = 500000.0")
        .replace("output_dt = 0.1", "output_dt = 50000.0")
        .replace("method = \"dopri5\"", "method = \"rk4\"\ndt = 1e-3");
    let path = scratch("long.toml", &long);
    let o = flexarm_within(&["simulate", path.to_str().unwrap(), "--out", missing], 20);
    assert_bad_input(&o, &[missing, "cannot write"]);
    // 1e8 grid points.
    let o = flexarm_within(&["gain-map", "fig5", "--k1", "0:100:10000", "--k2", "0:10:10000", "--out", missing], 20);
    assert_bad_input(&o, &[missing, "cannot write"]);
    // A bad scenario is reported as such and leaves an existing --out file alone.
    let kept = scratch("kept.csv", "old contents\n");
    let bad = TEMPLATE.replace("t_end = 1.0", "t_end = -1.0");
    let path = scratch("bad-t.toml", &bad);
    let o = flexarm(&["simulate", path.to_str().unwrap(), "--out", kept.to_str().unwrap()], None);
    assert_bad_input(&o, &["t_end (line 2)"]);
    assert_eq!(std::fs::read_to_string(&kept).unwrap(), "old contents\n");
}

#[test]
fn simulate_summarises_every_built_in_on_stderr_without_a_warning() {
    for name in Scenario::BUILT_IN {
        let o = flexarm(&["simulate", name], None);
        let err = stderr(&o);
        assert!(o.status.success(), "{name}: {err}");
        assert_eq!(err.lines().count(), 1, "{name}: one paragraph: {err}");
        let n = Scenario::built_in(name).unwrap().segments;
        for i in 0..n {
            assert!(err.contains(&format!("segment[{i}] settled (2%) at ")) || name == "fig5-bench", "{name}: {err}");
            assert!(err.contains(&format!("segment[{i}] ")) && err.contains("final error"), "{name}: {err}");
        }
        assert!(err.contains("tip at (") && !err.contains("warning"), "{name}: {err}");
        let quiet = flexarm(&["simulate", name, "--quiet"], None);
        assert!(quiet.status.success() && quiet.stderr.is_empty(), "{name}: {}", stderr(&quiet));
        assert!(quiet.stdout == o.stdout, "{name}: --quiet changes the CSV");
    }
    // fig5: the closed-form 2% settling time of the slowest pole is 0.98 s (tests/it/figures.rs),
    // and the tip of the arm is the CSV's last tip.
    let o = flexarm(&["simulate", "fig5"], None);
    let err = stderr(&o);
    let csv = String::from_utf8(o.stdout).unwrap();
    let last: Vec<f64> = csv.lines().last().unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    let tip = format!("tip at ({:.4}, {:.4}, {:.4}) m.", last[13], last[14], last[15]);
    assert!(err.contains("segment[0] settled (2%) at 0.98 s") && err.ends_with(&format!("{tip}\n")), "{err}");
}

#[test]
fn simulate_warns_when_gravity_flips_the_default_arm_over() {
    // h.g = 9.81 on the default arm: kappa_theta of segment 0 ends near 3.9 against -0.2.
    let text = String::from_utf8(flexarm(&["scenario", "fig5"], None).stdout)
        .unwrap()
        .replace("model = \"none\"", "model = \"gravity\"\ng = 9.81");
    let (o, _) = run_toml("gravity.toml", &text);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("warning: segment[0] ends ") && err.contains("of the commanded step"), "{err}");
    let csv = String::from_utf8(o.stdout).unwrap();
    let last: Vec<f64> = csv.lines().last().unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    let (theta, q) = (last[1], last[2]);
    let error = (theta + std::f64::consts::PI / 14.0).hypot(q + std::f64::consts::PI / 24.0);
    assert!(error > 0.1 * (std::f64::consts::PI / 14.0).hypot(std::f64::consts::PI / 24.0), "{theta}, {q}");
    assert!(err.contains(&format!("segment[0] ends {error:.3} 1/m")), "{err}");
    let quiet = flexarm(&["simulate", "-", "--quiet"], Some(&text));
    assert!(quiet.status.success() && quiet.stderr.is_empty(), "{}", stderr(&quiet));
}

#[test]
fn simulate_warns_when_the_fixed_step_is_unstable_and_reports_the_blown_up_error() {
    // fig5-bench with k2 = 64 and rk4 at dt = 0.01 s: the PD loop's fast pole lies outside
    // rk4's stability region at this step (one step grows the error by 1.67), so the state
    // reaches ~10²¹⁸ by t = 10 s, still finite. The summary names the
    // certifier's reason and prints the error the CSV's last row gives (its Euclidean
    // norm overflows a naive sum of squares).
    let text = String::from_utf8(flexarm(&["scenario", "fig5-bench"], None).stdout)
        .unwrap()
        .replace("k2 = 8.0", "k2 = 64.0")
        .replace("mu = -0.1", "mu = -0.6")
        .replace("method = \"dopri5\"", "method = \"rk4\"\ndt = 0.01")
        .replace("rtol = 1e-8\n", "")
        .replace("atol = 1e-10\n", "");
    let (o, _) = run_toml("unstable-rk4.toml", &text);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("warning: the configured fixed step (rk4 at dt = 0.01 s) does not follow the loop's flow")
            && err.contains("one step grows the error by "),
        "{err}"
    );
    let csv = String::from_utf8(o.stdout).unwrap();
    let last: Vec<f64> = csv.lines().last().unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    let target = Scenario::built_in("fig5-bench").unwrap().target.kappa;
    let error = (last[1] - target[0][0]).hypot(last[2] - target[0][1]);
    assert!(error.is_finite() && error > 1e100, "{error}");
    assert!(err.contains(&format!("segment[0] not settled (2%), final error {error:.3e} 1/m")), "{err}");
    assert!(err.contains(&format!("segment[0] ends {error:.3e} 1/m from its target")) && !err.contains("inf"), "{err}");
    // The same loop at dt = 1e-3 is inside rk4's stability interval: no such warning.
    let (o, _) = run_toml("stable-rk4.toml", &text.replace("dt = 0.01", "dt = 1e-3"));
    let err = stderr(&o);
    assert!(o.status.success() && !err.contains("warning"), "{err}");
}

#[test]
fn montecarlo_warns_once_when_the_fixed_step_leaves_the_flow_of_its_box() {
    // The loop of the test above at dt = 4 ms: the nominal loop is inside rk4's stability
    // interval, a corner of the ±20 % box is not (tests/it/sweeps.rs simulates it).
    let text = String::from_utf8(flexarm(&["scenario", "fig5-bench"], None).stdout)
        .unwrap()
        .replace("k2 = 8.0", "k2 = 64.0")
        .replace("mu = -0.1", "mu = -0.6")
        .replace("method = \"dopri5\"", "method = \"rk4\"\ndt = 0.004")
        .replace("rtol = 1e-8\n", "")
        .replace("atol = 1e-10\n", "");
    for (name, text, warned) in
        [("edge-rk4.toml", text.clone(), true), ("small-rk4.toml", text.replace("0.004", "1e-3"), false)]
    {
        let path = scratch(name, &text);
        let o = flexarm(&["montecarlo", path.to_str().unwrap(), "--runs", "3", "--seed", "1"], None);
        let err = stderr(&o);
        assert!(o.status.success(), "{err}");
        let warnings: Vec<&str> = err.lines().filter(|l| l.contains("warning")).collect();
        if warned {
            assert_eq!(warnings.len(), 1, "{err}");
            assert!(
                warnings[0].contains("the configured fixed step (rk4 at dt = 0.004 s) does not follow the loop's flow")
                    && warnings[0].contains(" of the study's 128 corners, the first I_p × ")
                    && warnings[0]
                        .ends_with("such a run's row shows the method's instability, not the loop's response"),
                "{err}"
            );
        } else {
            assert!(warnings.is_empty() && !err.contains("note:"), "{err}");
        }
    }
    // Gravity couples the segments, which the check does not see (found by review: rk4 at
    // dt = 0.02 s with g = −1000 carried every run off, with no word): a note.
    let gravity = text
        .replace("model = \"sine-viscous\"\na = -0.3\nmu = -0.6", "model = \"gravity\"\ng = -1000.0")
        .replace("0.004", "1e-3");
    assert!(gravity.contains("gravity"), "{gravity}");
    let path = scratch("gravity-rk4.toml", &gravity);
    let o = flexarm(&["montecarlo", path.to_str().unwrap(), "--runs", "3", "--seed", "1"], None);
    let err = stderr(&o);
    assert!(
        o.status.success() && err.contains("note: the fixed-step check passed") && !err.contains("warning"),
        "{err}"
    );
}

#[test]
fn a_closed_standard_output_ends_quietly_with_status_0() {
    use std::io::Read;
    for args in [
        &["simulate", "fig5", "--quiet"][..],
        &["gain-map", "fig5", "--k1", "0:40:30", "--k2", "0:10:30"],
        &["montecarlo", "fig5-bench", "--runs", "2000", "--seed", "1"],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_flexarm"))
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Read one line's worth, as `head -1` does, and close the pipe. The CSV is far
        // larger than a pipe's buffer, so the tool is still writing when it closes.
        let mut first = [0u8; 64];
        child.stdout.take().unwrap().read_exact(&mut first).unwrap();
        let o = child.wait_with_output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(0), "{args:?}: {err}");
        assert!(err.is_empty(), "{args:?}: {err}");
    }
}

#[test]
fn simulate_stats_count_the_fixed_step_work_exactly() {
    // rk4 with dt = 1e-3 over 1 s: 1000 steps of 4 stages. Each step's first stage is the
    // derivative at its start, evaluated once at t0 and then at the end of every step:
    // 3 * 1000 + 1000 + 1 evaluations.
    let text = TEMPLATE.replace("method = \"dopri5\"", "method = \"rk4\"\ndt = 1e-3");
    let path = scratch("stats.toml", &text);
    let o = flexarm(&["simulate", path.to_str().unwrap(), "--stats", "--quiet"], None);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with(
            "flexarm: rk4: 1000 steps (1000 accepted, 0 rejected), 4001 right-hand-side evaluations, wall time "
        ),
        "{err}"
    );
    assert!(err.trim_end().ends_with(" ms"), "{err}");
    // An adaptive method reports its own (rejected steps included), with the summary after it.
    let o = flexarm(&["simulate", "fig5", "--stats"], None);
    let err = stderr(&o);
    assert!(
        err.lines().count() == 2 && err.starts_with("flexarm: dopri5: ") && err.contains("right-hand-side"),
        "{err}"
    );
}

#[test]
fn simulate_backbone_writes_the_backbone_at_every_output_time() {
    let out = crate::common::scratch_dir("cli").join("backbone.csv");
    let o = flexarm(&["simulate", "platform", "--quiet", "--backbone", out.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = String::from_utf8(o.stdout).unwrap();
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,s,x,y,z"));
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    // 401 samples of 3 segments x 8 points + the base.
    assert_eq!(rows.len(), 401 * (3 * 8 + 1));
    // At t = 0 the arm is straight and vertical: (0, 0, s).
    for r in &rows[..25] {
        assert!(r[0] == 0.0 && r[2] == 0.0 && r[3] == 0.0 && (r[4] - r[1]).abs() < 1e-15, "{r:?}");
    }
    // Each sample's last point is the tip column of the trajectory CSV, at the same time.
    let traj: Vec<Vec<f64>> = csv.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    for (k, sample) in traj.iter().enumerate() {
        let tip = &rows[k * 25 + 24];
        assert_eq!(tip[0], sample[0]);
        assert!((tip[1] - 1.5).abs() < 1e-15);
        let n = sample.len();
        assert!((0..3).all(|c| (tip[2 + c] - sample[n - 3 + c]).abs() < 1e-15), "{tip:?} vs {:?}", &sample[n - 3..]);
    }
    // Consecutive points are never farther apart than the arc between them.
    for w in rows.windows(2).filter(|w| w[0][0] == w[1][0]) {
        let d = ((w[1][2] - w[0][2]).powi(2) + (w[1][3] - w[0][3]).powi(2) + (w[1][4] - w[0][4]).powi(2)).sqrt();
        assert!(d <= w[1][1] - w[0][1] + 1e-12, "{w:?}");
    }
}

#[test]
fn simulate_plots_writes_the_four_figures_as_svg_and_png() {
    let dir = crate::common::scratch_dir("cli").join("plots");
    let _ = std::fs::remove_dir_all(&dir);
    let o = flexarm(&["simulate", "fig6", "--quiet", "--plots", dir.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    for stem in ["curvature", "torque", "backbone", "tip_path"] {
        let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("fig6") && svg.len() > 5_000, "{stem}.svg");
        let png =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(dir.join(format!("{stem}.png"))).unwrap()));
        let info = png.read_info().unwrap().info().clone();
        assert!(info.width >= 800 && info.height >= 600, "{stem}.png: {}x{}", info.width, info.height);
    }
    let o = flexarm(&["simulate", "fig6", "--plots", "/proc/no-such-dir/x"], None);
    assert_bad_input(&o, &["/proc/no-such-dir/x", "cannot create"]);
}

#[test]
fn scenarios_describes_each_built_in_on_one_line() {
    let o = flexarm(&["scenarios"], None);
    let text = String::from_utf8(o.stdout).unwrap();
    assert_eq!(text.lines().count(), Scenario::BUILT_IN.len());
    for (line, name) in text.lines().zip(Scenario::BUILT_IN) {
        let description = Scenario::describe_built_in(name).unwrap();
        assert!(line.starts_with(name) && line.ends_with(description), "{line}");
    }
}

#[test]
fn a_tapered_arm_certifies_with_every_distinct_p_and_its_limiting_segment() {
    // Four segments, two of them equal: three distinct P; the softest, longest segment
    // has the slowest closed loop and limits the rate.
    let text = "segments = 4\nt_end = 1.0\n[plant]\nstiffness = 2.0\n[[segment]]\nlength = 0.8\nstiffness = 1.0\n\
                [[segment]]\n[[segment]]\nlength = 0.4\n[[segment]]\nlength = 0.4\n[target]\n\
                kappa = [[-0.2, -0.1], [-0.2, -0.1], [-0.2, -0.1], [-0.2, -0.1]]\n[controller]\n\
                law = \"pd-feedforward\"\nk1 = 20.0\nk2 = 8.0\n[uncertainty]\nclass = \"both\"\neta1 = 0.5\neta2 = 0.2\n";
    let path = scratch("tapered.toml", text);
    let o = flexarm(&["certify", path.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8(o.stdout).unwrap();
    assert!(out.contains("tight: certified") && out.contains(", limited by segment[0]\n"), "{out}");
    for p in [
        "    segment[0]: P/lambda_max = [[",
        "    segment[1]: P/lambda_max",
        "    segment[2], segment[3]: P/lambda_max",
    ] {
        assert!(out.contains(p), "`{p}` missing: {out}");
    }
    // The limiting segment is the one whose own loop certifies the lowest rate alone.
    let alone = |length: &str, stiffness: &str| {
        let one = format!(
            "segments = 1\nt_end = 1.0\n[plant]\nlength = {length}\nstiffness = {stiffness}\n[target]\nkappa = [[-0.2, -0.1]]\n\
             [controller]\nlaw = \"pd-feedforward\"\nk1 = 20.0\nk2 = 8.0\n[uncertainty]\nclass = \"both\"\neta1 = 0.5\neta2 = 0.2\n"
        );
        let o = flexarm(&["certify", "-", "--json"], Some(&one));
        let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        doc["tight"]["rate"].as_f64().unwrap()
    };
    let rates = [alone("0.8", "1.0"), alone("0.5", "2.0"), alone("0.4", "2.0")];
    assert!(rates[0] < rates[1] && rates[0] < rates[2], "{rates:?}");
    // JSON keeps its shape.
    let o = flexarm(&["certify", path.to_str().unwrap(), "--json"], None);
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(doc["tight"]["rate"].as_f64().unwrap() <= rates[0] * (1.0 + 1e-6), "{}", doc["tight"]["rate"]);
}
