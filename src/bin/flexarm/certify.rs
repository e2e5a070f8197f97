//! `certify`: the printed, corrected and tight checks of a scenario's gains.

use std::fmt::Write as _;

use flexarm::model::Arm;
use flexarm::report::CertifyReport;
use flexarm::scenario::Prepared;
use flexarm::stability::{Certificate, Certifier};

use crate::{Failure, Loaded, bad, load, to_stdout};

/// The certifier of a scenario: its arm, gains and uncertainty bound.
pub(crate) fn certifier(loaded: &Loaded) -> Result<(Certifier, Prepared), Failure> {
    let prepared = loaded.scenario.prepare().map_err(|e| loaded.invalid(&e.key, &e.message))?;
    let c = &loaded.scenario.controller;
    let certifier = Certifier::with_bound(&prepared.arm, c.k1, c.k2, prepared.uncertainty)
        .map_err(|e| bad(format!("{}: {e}", loaded.origin)))?;
    Ok((certifier, prepared))
}

pub(crate) fn certify(spec: &str, json: bool) -> Result<(), Failure> {
    let loaded = load(spec)?;
    let (certifier, _) = certifier(&loaded)?;
    let checks = certifier.all().map_err(|e| bad(format!("{}: {e}", loaded.origin)))?;
    if json {
        let text = CertifyReport::new(&certifier, &checks).to_json();
        return to_stdout(|out| writeln!(out, "{text}"));
    }
    let text = report_text(&loaded.origin, &certifier, &checks);
    to_stdout(|out| out.write_all(text.as_bytes()))
}

/// The text report: the gains and bound, then one paragraph per check. A certified check
/// of an arm whose segments differ lists `P` of every distinct segment and, where the
/// check reports it, the segment that limits the rate.
fn report_text(origin: &str, certifier: &Certifier, [printed, corrected, tight]: &[Certificate; 3]) -> String {
    let mut s = String::new();
    let bound = certifier.bound();
    let class = match bound.class() {
        flexarm::model::UncertaintyClass::Both => "both",
        flexarm::model::UncertaintyClass::Sum => "sum",
    };
    let _ = writeln!(
        s,
        "{origin}: k1 = {}, k2 = {}, uncertainty class {class}, eta1 = {}, eta2 = {}",
        certifier.k1(),
        certifier.k2(),
        bound.eta1(),
        bound.eta2()
    );
    let _ = match printed.paper.filter(|_| printed.certified) {
        Some(p) => writeln!(
            s,
            "  printed (16)-(18): hold with alpha = {:.6}, beta = {:.6}, gamma = {:.6} -- not a guarantee: as printed they hold for any gains (see flexarm::stability)",
            p.alpha, p.beta, p.gamma
        ),
        None => writeln!(s, "  printed (16)-(18): no (alpha, beta, gamma) satisfies them"),
    };
    let groups = distinct_segments(certifier.arm());
    for (name, c) in [("corrected", corrected), ("tight", tight)] {
        if !c.is_guarantee() {
            let why = c.failure.as_ref().map_or_else(|| "no certificate".into(), |f| format!("{f:?}"));
            let _ = writeln!(s, "  {name}: not certified ({why})");
            continue;
        }
        let ps = c.normalized_lyapunov();
        let _ = write!(s, "  {name}: certified, V(t) <= V(0) exp(-{:.6} t) ({:.6} /s on |x|)", c.rate, c.state_rate());
        if groups.len() == 1 {
            let _ = writeln!(s, ", P/lambda_max = {}", matrix(ps.first().copied().unwrap_or_default()));
            continue;
        }
        match c.limiting_segment() {
            Some(i) => {
                let _ = writeln!(s, ", limited by segment[{i}]");
            }
            None => s.push('\n'),
        }
        for group in &groups {
            let names: Vec<String> = group.iter().map(|i| format!("segment[{i}]")).collect();
            let p = ps.get(group[0]).copied().unwrap_or_default();
            let _ = writeln!(s, "    {}: P/lambda_max = {}", names.join(", "), matrix(p));
        }
    }
    s
}

/// The segments of `arm` grouped by equal parameters, each group in order, groups in the
/// order of their first segment.
fn distinct_segments(arm: &Arm) -> Vec<Vec<usize>> {
    let segments = arm.segments();
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (i, segment) in segments.iter().enumerate() {
        match groups.iter_mut().find(|g| segments[g[0]] == *segment) {
            Some(group) => group.push(i),
            None => groups.push(vec![i]),
        }
    }
    groups
}

fn matrix(p: [[f64; 2]; 2]) -> String {
    format!("[[{:.6}, {:.6}], [{:.6}, {:.6}]]", p[0][0], p[0][1], p[1][0], p[1][1])
}
