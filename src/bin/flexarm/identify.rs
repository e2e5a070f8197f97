//! `identify`: fit the per-segment coefficients of eq. (2) to a logged run (the CSV of
//! `simulate`, or a rig's log with the same columns) and print them with their
//! simultaneous box; `--out` writes a scenario holding the estimates and the box.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use flexarm::identify::{self, Identification, IdentifyError, Known, Options, Record, column_name};
use flexarm::scenario::Scenario;

use crate::{Failure, bad, create, load, to_stdout};

/// What `identify` was asked.
pub(crate) struct Request {
    pub(crate) run: PathBuf,
    pub(crate) segments: usize,
    pub(crate) length: Vec<f64>,
    pub(crate) inertia: Vec<f64>,
    pub(crate) confidence: f64,
    pub(crate) json: bool,
    pub(crate) out: Option<PathBuf>,
    pub(crate) template: Option<String>,
}

/// `--length 0.5` or `--length 0.5,0.45`: one value for every segment or one per segment.
pub(crate) fn parse_list(flag: &str, text: Option<&str>) -> Result<Vec<f64>, Failure> {
    let Some(text) = text else { return Ok(Vec::new()) };
    text.split(',')
        .map(|v| v.trim().parse::<f64>().map_err(|e| bad(format!("{flag}: `{v}` is not a number ({e})"))))
        .collect()
}

pub(crate) fn identify(request: &Request) -> Result<(), Failure> {
    let origin = request.run.display().to_string();
    let record = read_run(&request.run, request.segments)?;
    if request.length.len() != request.inertia.len() {
        return Err(bad(format!(
            "--length has {} values and --inertia {}: give one value for all segments or one per segment to each",
            request.length.len(),
            request.inertia.len()
        )));
    }
    let known =
        request.length.iter().zip(&request.inertia).map(|(&length, &inertia)| Known { inertia, length }).collect();
    let options = Options { confidence: request.confidence, known, ..Options::default() };
    let fit = identify::identify(&record, &options).map_err(|e| bad(format!("{origin}: {e}")))?;
    if let Some(path) = &request.out {
        let scenario = scenario_of(&fit, request)?;
        let file = create(path)?;
        std::io::Write::write_all(&mut std::io::BufWriter::new(file), scenario.as_bytes())
            .map_err(|e| bad(format!("{}: cannot write: {e}", path.display())))?;
    }
    if request.json {
        let text = serde_json::to_string_pretty(&fit).map_err(|e| bad(format!("<stdout>: {e}")))?;
        return to_stdout(|out| writeln!(out, "{text}"));
    }
    let text = report_text(&origin, &fit);
    to_stdout(|out| out.write_all(text.as_bytes()))
}

/// Reads the columns `t` and, per segment, `kappa_*`, `dkappa_*`, `tau_*` by name; other
/// columns are ignored. Errors name the column or the line (1-based, the header is line 1).
fn read_run(path: &Path, segments: usize) -> Result<Record, Failure> {
    let origin = path.display();
    let text = std::fs::read_to_string(path).map_err(|e| bad(format!("{origin}: cannot read: {e}")))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').map(str::trim).collect();
    let find = |name: &str| {
        header.iter().position(|h| *h == name).ok_or_else(|| {
            bad(format!("{origin}: no column {name} (a run needs t, then kappa_*, dkappa_*, tau_* for each of the {segments} segments)"))
        })
    };
    let time = find("t")?;
    let mut wanted = Vec::new();
    for kind in ["kappa", "dkappa", "tau"] {
        for j in 0..2 * segments {
            wanted.push(find(&column_name(kind, j))?);
        }
    }
    let mut columns = vec![Vec::new(); wanted.len()];
    let mut times = Vec::new();
    for (k, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let cell = |c: usize| -> Result<f64, Failure> {
            let name = header[c];
            let v = cells.get(c).ok_or_else(|| bad(format!("{origin}: line {}: no value in column {name}", k + 2)))?;
            v.parse::<f64>().map_err(|_| bad(format!("{origin}: line {}, column {name}: `{v}` is not a number", k + 2)))
        };
        times.push(cell(time)?);
        for (column, &c) in columns.iter_mut().zip(&wanted) {
            column.push(cell(c)?);
        }
    }
    let n2 = 2 * segments;
    let tau = columns.split_off(2 * n2);
    let dkappa = columns.split_off(n2);
    Record::new(times, columns, dkappa, tau).map_err(|e| match e {
        IdentifyError::NotFinite { column, row, value } => {
            bad(format!("{origin}: line {}, column {column}: the value {value} is not finite; remove or repair that row", row + 2))
        }
        IdentifyError::NonMonotoneTime { row, t, previous } => bad(format!(
            "{origin}: line {}, column t: time {t} does not increase past {previous}; the samples must be in time order",
            row + 2
        )),
        other => bad(format!("{origin}: {other}")),
    })
}

fn report_text(origin: &str, fit: &Identification) -> String {
    let mut s = format!(
        "{origin}: identified {} segment(s); simultaneous box at confidence {} over all coefficients; window {} s\n",
        fit.estimates.len(),
        fit.confidence,
        fit.window
    );
    for (i, ((e, b), f)) in fit.estimates.iter().zip(&fit.bounds).zip(&fit.segments).enumerate() {
        let _ = writeln!(
            s,
            "segment[{i}]: condition number {:.3e}, effective sample count {:.1} of {} equations, residual lag-1 correlation {:.3}",
            f.condition_number, f.effective_sample_count, f.equations, f.residual_lag1_correlation
        );
        for (name, v, r) in [("p1 = c*/I_p", e.p1, b.p1), ("p2 = b/I_p", e.p2, b.p2), ("p3 = EI*/I_p", e.p3, b.p3)] {
            let _ = writeln!(s, "  {name:<13} {v:.6e}  [{:.6e}, {:.6e}]", r[0], r[1]);
        }
        if let (Some(p), Some(pb)) = (e.physical, b.physical) {
            for (name, v, r) in [
                ("c*", p.input_gain, pb.input_gain),
                ("b", p.damping, pb.damping),
                ("EI*", p.effective_stiffness, pb.effective_stiffness),
                ("EI", p.stiffness, pb.stiffness),
                ("c", p.elastic, pb.elastic),
            ] {
                let _ = writeln!(s, "  {name:<13} {v:.6e}  [{:.6e}, {:.6e}]", r[0], r[1]);
            }
        }
    }
    let eta = &fit.eta;
    let _ = writeln!(
        s,
        "uncertainty bound ({} units): class component-sum, eta0 = {:.6e} (noise floor {:.3e}), eta1 = {:.6e}, eta2 = {:.6e}; covers {} (e_max = {:.4e}, de_max = {:.4e}; residual window {} s)",
        eta.units,
        eta.eta0,
        eta.noise_floor,
        eta.eta1,
        eta.eta2,
        eta.covers,
        eta.e_max,
        eta.de_max,
        eta.residual_window
    );
    s
}

/// The scenario `--out` writes: the template made [`Scenario::identified`].
fn scenario_of(fit: &Identification, request: &Request) -> Result<String, Failure> {
    if request.length.is_empty() {
        return Err(bad("--out needs --length and --inertia: the physical parameters need I_p and l"));
    }
    let scenario = match &request.template {
        Some(spec) => load(spec)?.scenario,
        None => {
            let mut s = Scenario::built_in("fig5").ok_or_else(|| bad("built-in fig5 missing"))?;
            let rows = s.target.kappa.clone();
            s.segments = request.segments;
            s.target.kappa = (0..request.segments).map(|i| rows[i % rows.len()]).collect();
            s.initial = None;
            s
        }
    };
    if scenario.segments != request.segments {
        return Err(bad(format!(
            "--template has {} segments, the run {}: use a template with segments = {}",
            scenario.segments, request.segments, request.segments
        )));
    }
    let scenario = Scenario::identified(&scenario, fit).map_err(|e| bad(format!("{}: {}", e.key, e.message)))?;
    let text = scenario.to_toml();
    Ok(format!(
        "# Identified by `flexarm identify` at confidence {}: [plant] holds the estimates, [uncertainty] the\n# simultaneous box (hull over the segments) and the residual bound, which covers the visited state range only.\n{text}",
        fit.confidence
    ))
}
