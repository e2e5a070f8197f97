//! `design`: the smallest `k1` (within 2 %) and the best `k2` that certify a V-rate over
//! the scenario's parameter box; `--out` writes the scenario back with them.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

use flexarm::report::DesignReport;
use flexarm::scenario::Format;
use flexarm::stability::design::DesignOptions;
use flexarm::stability::rules::TuningRules;

use crate::certify::robust_text;
use crate::{Failure, bad, create, load, to_stdout};

/// The limits and outputs of one `design` call.
pub(crate) struct Request<'a> {
    pub(crate) rate: f64,
    pub(crate) k1_max: f64,
    pub(crate) k2_max: f64,
    pub(crate) json: bool,
    pub(crate) out: Option<&'a Path>,
    pub(crate) per_component: bool,
}

pub(crate) fn design(spec: &str, r: &Request<'_>) -> Result<(), Failure> {
    let loaded = load(spec)?;
    for (flag, v) in [("--rate", r.rate), ("--k1-max", r.k1_max), ("--k2-max", r.k2_max)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(format!("{}: {flag}: must be finite and > 0 (got {v})", loaded.origin)));
        }
    }
    let file = r.out.map(create).transpose()?;
    let options = DesignOptions::new(r.rate, r.k1_max, r.k2_max).per_component(r.per_component);
    let found = loaded.scenario.design(&options).map_err(|e| loaded.invalid(&e.key, &e.message))?;
    let d = found.map_err(|refusal| bad(format!("{}: {}", loaded.origin, refusal.message(&options))))?;
    if let (Some(mut file), Some(path)) = (file, r.out) {
        let designed = loaded.scenario.with_gain_rows(&d.gains);
        let text = match Format::detect(Some(path), "") {
            Format::Json => designed.to_json(),
            _ => designed.to_toml(),
        };
        file.write_all(text.as_bytes()).map_err(|e| bad(format!("{}: cannot write: {e}", path.display())))?;
    }
    if r.json {
        let text = DesignReport::new(&d).to_json();
        return to_stdout(|out| writeln!(out, "{text}"));
    }
    let mut s = String::new();
    if d.gains.as_uniform().is_some() {
        let _ = writeln!(
            s,
            "{}: k1 = {:.6}, k2 = {:.6} certify rate {:.6} >= {}",
            loaded.origin, d.k1, d.k2, d.rate, r.rate
        );
    } else {
        let _ = writeln!(s, "{}: these gains certify rate {:.6} >= {}", loaded.origin, d.rate, r.rate);
        for (i, (k1, k2)) in d.gains.k1_rows().iter().zip(d.gains.k2_rows()).enumerate() {
            let _ = writeln!(
                s,
                "  segment {}: k1 = [{:.6}, {:.6}], k2 = [{:.6}, {:.6}] (theta, q)",
                i + 1,
                k1[0],
                k1[1],
                k2[0],
                k2[1]
            );
        }
    }
    robust_text(&mut s, &d.certificate);
    if let Some(rules) = &d.rules {
        rules_text(&mut s, rules);
    }
    to_stdout(|out| out.write_all(s.as_bytes()))
}

/// The tuning rules in a few lines: the bounds they put on the gains, and whether the
/// designed gains meet them.
fn rules_text(s: &mut String, r: &TuningRules) {
    let num = |v: Option<f64>| v.map_or_else(|| "none".to_owned(), |v| format!("{v:.6}"));
    let _ = writeln!(
        s,
        "tuning rules for rate {} ({}; nu = {:.6}, lambda = {:.6}): k1 > {}",
        r.rate,
        r.holds_for,
        r.nu,
        r.lambda,
        num(r.k1_min)
    );
    let _ = writeln!(
        s,
        "  at k1 = {:.6}: k2 in [{}, {}]; the designed gains {} them",
        r.k1,
        num(r.k2_min),
        num(r.k2_max),
        if r.satisfied { "satisfy" } else { "do not satisfy" }
    );
}
