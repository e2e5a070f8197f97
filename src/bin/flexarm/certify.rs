//! `certify`: the printed, corrected and tight checks of a scenario's gains.

use std::fmt::Write as _;

use flexarm::control::Gains;
use flexarm::model::Arm;
use flexarm::report::CertifyReport;
use flexarm::scenario::Prepared;
use flexarm::stability::{Certificate, Certifier, LoopCertificate, RobustCertificate};

use crate::{Failure, Loaded, bad, load, to_stdout};

/// The certifier of a scenario: its arm, gains and uncertainty bound.
pub(crate) fn certifier(loaded: &Loaded) -> Result<(Certifier, Prepared), Failure> {
    let prepared = loaded.scenario.prepare().map_err(|e| loaded.invalid(&e.key, &e.message))?;
    let certifier = prepared.certifier().map_err(|e| bad(format!("{}: {e}", loaded.origin)))?;
    Ok((certifier, prepared))
}

/// `rate`: the V-rate the robust certificate must reach (`--rate`), which also asks for
/// it on a scenario without a parameter box (a box of one plant).
pub(crate) fn certify(spec: &str, json: bool, rate: Option<f64>) -> Result<(), Failure> {
    let loaded = load(spec)?;
    if let Some(r) = rate.filter(|r| !(r.is_finite() && *r > 0.0)) {
        return Err(bad(format!("{}: --rate: must be finite and > 0 (got {r})", loaded.origin)));
    }
    let (certifier, prepared) = certifier(&loaded)?;
    crate::gain_map::note_a_fixed_step(&loaded.origin, &loaded.scenario, &prepared);
    let failed = |e: flexarm::Error| bad(format!("{}: {e}", loaded.origin));
    let loop_certifier = prepared.loop_certifier().map_err(failed)?;
    let looped = loop_certifier.certify().map_err(failed)?;
    let checks = loop_certifier.idealised().map_err(failed)?;
    let robust = prepared.robust_certificate_for(rate).map_err(failed)?;
    if json {
        let mut report = CertifyReport::new(&certifier, &checks).with_loop(&looped);
        if let Some(r) = &robust {
            report = report.with_robust(r);
        }
        return to_stdout(|out| writeln!(out, "{}", report.to_json()));
    }
    let mut text = report_text(&loaded.origin, &certifier, &looped, &checks);
    if let Some(r) = &robust {
        robust_text(&mut text, r);
    }
    if let (Some(required), Some(r)) = (rate, &robust) {
        let verdict = if r.certified { "certified over the box" } else { "NOT certified" };
        let _ = writeln!(text, "  required rate {required}: {verdict}");
    }
    to_stdout(|out| out.write_all(text.as_bytes()))
}

/// The robust certificate's lines: the verdict, the rate and the worst plant.
pub(crate) fn robust_text(s: &mut String, r: &RobustCertificate) {
    let worst = r.worst_plant.map_or_else(String::new, |w| {
        format!(
            "; worst plant inertia = {}, damping = {}, elastic = {}, stiffness = {}, length = {}",
            w.inertia, w.damping, w.elastic, w.stiffness, w.length
        )
    });
    if r.certified {
        // A saturated loop's one cell may be a local certificate.
        let region =
            r.cells.iter().find_map(|c| c.region).map_or_else(String::new, |g| format!(" for V(0) <= {g:.6e}"));
        let _ = writeln!(
            s,
            "  robust (every plant in the parameter box): certified, V(t) <= {} exp(-{:.6} t) V(0) + {:.6e}{region} over {} cells{worst}",
            gain_text(r.gain),
            r.rate,
            r.v_inf,
            r.cells.len()
        );
    } else {
        let why = r.reason.as_deref().unwrap_or("no certificate");
        let _ = writeln!(s, "  robust (every plant in the parameter box): NOT certified: {why}{worst}");
    }
}

/// The text report: the gains and bound, then one paragraph per check. A certified check
/// of an arm whose segments differ lists `P` of every distinct segment and, where the
/// check reports it, the segment that limits the rate.
fn report_text(
    origin: &str,
    certifier: &Certifier,
    looped: &LoopCertificate,
    [printed, corrected, tight]: &[Certificate; 3],
) -> String {
    let mut s = String::new();
    let bound = certifier.bound();
    let class = bound.class().key();
    let gains = certifier.gains();
    let (k1, k2) = match gains.as_uniform() {
        Some((k1, k2)) => (k1.to_string(), k2.to_string()),
        None => (format!("{:?}", gains.k1_rows()), format!("{:?}", gains.k2_rows())),
    };
    let _ = writeln!(
        s,
        "{origin}: k1 = {k1}, k2 = {k2}, uncertainty class {class}, eta1 = {}, eta2 = {}",
        bound.eta1(),
        bound.eta2()
    );
    loop_text(&mut s, looped);
    let not_evaluated = match &printed.failure {
        Some(flexarm::stability::Failure::NotApplicable { reason }) => Some(reason),
        _ => None,
    };
    let _ = match (not_evaluated, printed.paper.filter(|_| printed.certified)) {
        (Some(why), _) => writeln!(s, "  printed (16)-(18): not evaluated: {why}"),
        (None, Some(p)) => writeln!(
            s,
            "  printed (16)-(18): hold with alpha = {:.6}, beta = {:.6}, gamma = {:.6} -- not a guarantee: as printed they hold for any gains (see flexarm::stability)",
            p.alpha, p.beta, p.gamma
        ),
        (None, None) => writeln!(s, "  printed (16)-(18): no (alpha, beta, gamma) satisfies them"),
    };
    let _ = writeln!(s, "    {}", scope_line(printed, "margin"));
    let groups = distinct_segments(certifier.arm(), &certifier.gains());
    for (name, c) in [("corrected", corrected), ("tight", tight)] {
        let lower = name == "corrected" && c.margin.is_finite();
        let scope = scope_line(c, if lower { "margin >=" } else { "margin" });
        if !c.is_guarantee() {
            let why = c.failure.as_ref().map_or_else(|| "no certificate".into(), |f| format!("{f:?}"));
            let _ = writeln!(s, "  {name}: not certified ({why})");
            let _ = writeln!(s, "    {scope}");
            continue;
        }
        let ps = c.normalized_lyapunov();
        let _ = write!(s, "  {name}: certified, V(t) <= V(0) exp(-{:.6} t) ({:.6} /s on |x|)", c.rate, c.state_rate());
        if groups.len() == 1 {
            let _ = writeln!(s, ", P/lambda_max = {}", pair(ps.first().copied().unwrap_or_default()));
            let _ = writeln!(s, "    {scope}");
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
            let _ = writeln!(s, "    {}: P/lambda_max = {}", names.join(", "), pair(p));
        }
        let _ = writeln!(s, "    {scope}");
    }
    s
}

/// A certificate's gain on `V(0)` as printed: whole gains (1, 2 from the offset bound) stay
/// short; a hold's factor gets 6 places.
fn gain_text(g: f64) -> String {
    if g.fract() == 0.0 { format!("{g}") } else { format!("{g:.6}") }
}

/// A margin as printed: a number or "unbounded".
fn margin_text(m: f64) -> String {
    if m == f64::INFINITY { "unbounded".into() } else { format!("{m:.6}") }
}

/// The margin of an idealised check and whether it applies to the configured loop.
fn scope_line(c: &Certificate, margin: &str) -> String {
    let applies = if c.applies_to_configured_loop {
        "applies to the configured loop".to_owned()
    } else {
        format!("does NOT apply to the configured loop (violated: {})", c.violated.join(", "))
    };
    format!("{margin} {}; idealised check, {applies}", margin_text(c.margin))
}

/// The loop certificate's lines: the verdict first, then the bound and its scope.
fn loop_text(s: &mut String, c: &LoopCertificate) {
    if !c.certified {
        let _ =
            writeln!(s, "  loop (as configured): NOT certified: {}", c.reason.as_deref().unwrap_or("no certificate"));
        let _ = writeln!(s, "    margin {}", margin_text(c.margin));
        return;
    }
    let center: Vec<String> = c.center.iter().map(|r| format!("[{:.6}, {:.6}]", r[0], r[1])).collect();
    let _ = writeln!(
        s,
        "  loop (as configured): certified, V(t) <= {} exp(-{:.6} t) V(0) + {:.6e} around center [{}]",
        gain_text(c.gain),
        c.rate,
        c.v_inf,
        center.join(", ")
    );
    let region = c.region.map_or_else(|| "every initial state".to_owned(), |r| format!("V(0) <= {r:.6e}"));
    let applies = if c.applies_to_configured_loop {
        "applies to the configured loop".to_owned()
    } else {
        format!("violated: {}", c.violated.join(", "))
    };
    let _ = writeln!(s, "    {region}; margin {}; {applies}", margin_text(c.margin));
}

/// The segments of `arm` grouped by equal parameters and equal gains (each is its own
/// problem with its own `P` otherwise), each group in order, groups in the order of their
/// first segment.
fn distinct_segments(arm: &Arm, gains: &Gains) -> Vec<Vec<usize>> {
    let segments = arm.segments();
    let same = |i: usize, j: usize| segments[i] == segments[j] && gains.components(i) == gains.components(j);
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for i in 0..segments.len() {
        match groups.iter_mut().find(|g| same(g[0], i)) {
            Some(group) => group.push(i),
            None => groups.push(vec![i]),
        }
    }
    groups
}

/// A segment's `[P_θ, P_q]`: one matrix when the components share it, else both, named.
fn pair(p: [[[f64; 2]; 2]; 2]) -> String {
    if p[0] == p[1] { matrix(p[0]) } else { format!("theta {}, q {}", matrix(p[0]), matrix(p[1])) }
}

fn matrix(p: [[f64; 2]; 2]) -> String {
    format!("[[{:.6}, {:.6}], [{:.6}, {:.6}]]", p[0][0], p[0][1], p[1][0], p[1][1])
}
