//! Frozen outputs of the command-line tool for every built-in scenario.
//!
//! The files in `tests/golden/` were written by the code as it stood before the
//! "one place for each thing" refactor and are frozen: they are not a reference for the
//! physics (other tests check that against closed forms), they guard refactors against
//! changing any byte of `simulate`. `gain-map` may gain columns after the frozen ones, and
//! `certify --json` fields; every frozen column and field must still be there with the
//! same value.

use std::path::PathBuf;
use std::process::Command;

const BUILTINS: [&str; 6] = ["fig5", "fig5-caption", "fig6", "fig6-caption", "platform", "fig5-bench"];

fn golden(name: &str) -> Vec<u8> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn flexarm(args: &[&str]) -> Vec<u8> {
    let out = Command::new(env!("CARGO_BIN_EXE_flexarm")).args(args).output().expect("run flexarm");
    assert!(out.status.success(), "flexarm {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    out.stdout
}

/// `sub` is contained in `full`: every object key of `sub` is in `full` with a contained
/// value, arrays and scalars are equal.
fn json_contained(sub: &serde_json::Value, full: &serde_json::Value, path: &str) -> Result<(), String> {
    match (sub, full) {
        (serde_json::Value::Object(s), serde_json::Value::Object(f)) => {
            for (k, v) in s {
                let p = format!("{path}.{k}");
                json_contained(v, f.get(k).ok_or_else(|| format!("{p} missing"))?, &p)?;
            }
            Ok(())
        }
        _ if sub == full => Ok(()),
        _ => Err(format!("{path}: frozen {sub}, now {full}")),
    }
}

#[test]
fn simulate_output_is_byte_identical_to_the_frozen_files() {
    for name in BUILTINS {
        let now = flexarm(&["simulate", name, "--quiet"]);
        assert!(now == golden(&format!("simulate-{name}.csv")), "simulate {name} changed");
    }
}

#[test]
fn gain_map_keeps_every_frozen_column_byte_for_byte() {
    // The map has since gained the configured loop's columns after the frozen ones: each
    // frozen line must be the start of its line now, up to a comma.
    for name in BUILTINS {
        let now = String::from_utf8(flexarm(&["gain-map", name, "--k1", "1:40:5", "--k2", "0.5:12:4"])).unwrap();
        let frozen = String::from_utf8(golden(&format!("gain-map-{name}.csv"))).unwrap();
        assert_eq!(now.lines().count(), frozen.lines().count(), "gain-map {name}: rows");
        for (k, (line, old)) in now.lines().zip(frozen.lines()).enumerate() {
            let kept = line.strip_prefix(old).is_some_and(|rest| rest.starts_with(','));
            assert!(kept, "gain-map {name} line {k}: frozen `{old}`, now `{line}`");
        }
    }
}

#[test]
fn certify_json_keeps_every_frozen_field_and_value() {
    for name in BUILTINS {
        let now: serde_json::Value = serde_json::from_slice(&flexarm(&["certify", name, "--json"])).unwrap();
        let frozen: serde_json::Value = serde_json::from_slice(&golden(&format!("certify-{name}.json"))).unwrap();
        if let Err(e) = json_contained(&frozen, &now, name) {
            panic!("certify --json {name}: {e}");
        }
    }
}

#[test]
fn certify_text_is_byte_identical_to_the_frozen_files() {
    for name in BUILTINS {
        let now = flexarm(&["certify", name]);
        assert!(now == golden(&format!("certify-{name}.txt")), "certify {name} changed");
    }
}
