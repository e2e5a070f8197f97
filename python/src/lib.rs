//! Python bindings of flexarm: the CLI's contracts (`simulate`, `certify --json`,
//! `gain-map`, `scenario`, `scenarios`) as functions returning numpy arrays and dicts.
//!
//! Every function takes a scenario as a dict (the scenario schema), a TOML or JSON string,
//! a path (`str` or `os.PathLike`) or a built-in name, exactly as the CLI takes a file or a
//! name. Bad input raises `ValueError` with the one line the CLI prints (without its
//! `flexarm: error: ` prefix), naming the key. Long computations run on a worker thread
//! with the GIL released; the calling thread wakes every few milliseconds to let Python
//! handle signals, so Ctrl-C raises `KeyboardInterrupt` at once.

use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{RecvTimeoutError, channel};
use std::time::Duration;

use flexarm::Outcome;
use flexarm::identify::{Known, Options, Record};
use flexarm::kinematics::Backbone;
use flexarm::model::Arm;
use flexarm::montecarlo::{MonteCarlo, Row, Summary};
use flexarm::observe::{Observer, Sample};
use flexarm::report::{CertifyReport, DesignReport};
use flexarm::scenario::{Format, ParseError, Scenario, ScenarioError, Source, SourceError};
use flexarm::stability::design::DesignOptions;
use flexarm::stability::{Certifier, ConfiguredCertificate, ConfiguredPoint, gain_grid};
use flexarm::study::{self, Shard, StudyError};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3};
use pyo3::exceptions::{PyKeyboardInterrupt, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

pyo3::create_exception!(
    flexarm,
    DivergedError,
    pyo3::exceptions::PyRuntimeError,
    "A run that failed part-way. `.t` is the time of failure, `.trajectory` the samples recorded before it."
);

/// The CLI's one line for a scenario that cannot be read or is refused, as `ValueError`.
fn value_error(e: SourceError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// `origin: key (line N): message`, the CLI's line for a validation error.
fn invalid(source: &Source, e: &ScenarioError) -> PyErr {
    value_error(source.refused(e))
}

/// `origin: message` for an error that is not about one key.
fn failed(source: &Source, e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{}: {e}", source.origin))
}

/// A dict, through its JSON text: errors name the key, but not a line of a text the
/// caller never saw.
fn parse_dict(dict: &Bound<'_, PyAny>) -> PyResult<Source> {
    let text: String = dict.py().import("json")?.call_method1("dumps", (dict,))?.extract()?;
    let origin = "<dict>";
    let scenario = Scenario::parse(&text, Format::Json).map_err(|error| {
        value_error(SourceError::Parse { origin: origin.to_owned(), error: ParseError { line: None, ..error } })
    })?;
    Ok(Source::value(scenario, origin))
}

/// Reads `spec`: a dict, a built-in name, TOML/JSON text, or a path, as the CLI reads a
/// name or a file.
fn load(spec: &Bound<'_, PyAny>) -> PyResult<Source> {
    if spec.is_instance_of::<PyDict>() {
        return parse_dict(spec);
    }
    if spec.is_instance_of::<PyString>() {
        let s: String = spec.extract()?;
        // A scenario text has a key (`=` in TOML, `{` in JSON); a name or a path has none.
        if Scenario::built_in(&s).is_none() && s.contains(['=', '{', '\n']) {
            let format = Format::detect(None, &s);
            return Source::text(s, format, "<string>").map_err(value_error);
        }
        return Source::built_in_or_file(&s).map_err(value_error);
    }
    if let Ok(path) = spec.extract::<PathBuf>() {
        return Source::file(&path).map_err(value_error);
    }
    Err(PyTypeError::new_err(format!(
        "a scenario is a dict, a TOML/JSON string, a path or a built-in name, not {}",
        spec.get_type().name()?
    )))
}

/// Runs `work` on a worker thread with the GIL released, waking every 20 ms to let Python
/// run its signal handlers. When one raises (Ctrl-C: `KeyboardInterrupt`), the stop flag
/// passed to `work` is set; work that `honours_stop` is waited for (a simulation ends at
/// its next step), other work is left to finish on its own and its result discarded.
fn interruptible<T: Send + 'static>(
    py: Python<'_>,
    honours_stop: bool,
    work: impl FnOnce(&AtomicBool) -> T + Send + 'static,
) -> PyResult<T> {
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, mut rx) = channel();
    let flag = Arc::clone(&stop);
    std::thread::spawn(move || {
        // The receiver is gone only after an interrupt; nobody wants the result then.
        let _ = tx.send(work(&flag));
    });
    loop {
        // The receiver moves into the GIL-free closure and back (it is `Send`, not `Sync`).
        let (back, waited) = py.detach(move || {
            let waited = rx.recv_timeout(Duration::from_millis(20));
            (rx, waited)
        });
        rx = back;
        match waited {
            Ok(result) => return Ok(result),
            Err(RecvTimeoutError::Timeout) => {
                if let Err(signal) = py.check_signals() {
                    stop.store(true, Ordering::Relaxed);
                    if honours_stop {
                        let _ = py.detach(move || rx.recv());
                    }
                    return Err(signal);
                }
            }
            Err(RecvTimeoutError::Disconnected) => {
                return Err(PyRuntimeError::new_err("flexarm: the computation panicked (a bug; please report it)"));
            }
        }
    }
}

/// Ends a run at its next step once the flag is set.
struct StopWhen<'f>(&'f AtomicBool);

impl Observer for StopWhen<'_> {
    fn on_sample(&mut self, _: &Sample<'_>) {}

    fn on_step(&mut self, _t: f64) -> ControlFlow<()> {
        if self.0.load(Ordering::Relaxed) { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    }
}

/// Sampled output of a run, as numpy arrays (`n` samples, `N` segments; the last axis of
/// `kappa`, `dkappa` and `tau` is `(θ, q)`).
#[pyclass(frozen, module = "flexarm")]
struct Trajectory {
    /// Sample times, shape `(n,)`.
    #[pyo3(get)]
    t: Py<PyArray1<f64>>,
    /// Curvatures `κ`, shape `(n, N, 2)`.
    #[pyo3(get)]
    kappa: Py<PyArray3<f64>>,
    /// Curvature rates `κ̇`, shape `(n, N, 2)`.
    #[pyo3(get)]
    dkappa: Py<PyArray3<f64>>,
    /// Cable torques `τ`, shape `(n, N, 2)`.
    #[pyo3(get)]
    tau: Py<PyArray3<f64>>,
    /// Tip position `(x, y, z)` of the backbone (eq. 1), shape `(n, 3)`.
    #[pyo3(get)]
    tip: Py<PyArray2<f64>>,
    /// The integrator's work counters.
    #[pyo3(get)]
    stats: Py<PyDict>,
    /// Number of samples `n`.
    samples: usize,
    /// Number of segments `N`.
    segments: usize,
    /// The last sample time.
    t_end: f64,
}

#[pymethods]
impl Trajectory {
    fn __len__(&self) -> usize {
        self.samples
    }

    fn __repr__(&self) -> String {
        format!("Trajectory(n={}, segments={}, t_end={})", self.samples, self.segments, self.t_end)
    }
}

impl Trajectory {
    fn new(py: Python<'_>, arm: &Arm, run: &flexarm::Trajectory) -> PyResult<Self> {
        let (n, segs) = (run.len(), run.n_segments());
        let mut kappa = Vec::with_capacity(n * 2 * segs);
        let mut dkappa = Vec::with_capacity(n * 2 * segs);
        let mut tau = Vec::with_capacity(n * 2 * segs);
        let mut tip = Vec::with_capacity(n * 3);
        for k in 0..n {
            let state = run.state(k);
            kappa.extend_from_slice(&state[..2 * segs]);
            dkappa.extend_from_slice(&state[2 * segs..]);
            tau.extend_from_slice(run.torques(k));
            // Recorded samples are finite, so the backbone exists; NaN marks the impossible
            // case, as in the CLI's CSV.
            match Backbone::from_flat(arm, &state[..2 * segs]) {
                Ok(b) => {
                    let p = b.tip().position;
                    tip.extend_from_slice(&[p.x, p.y, p.z]);
                }
                Err(_) => tip.extend_from_slice(&[f64::NAN; 3]),
            }
        }
        let cube = |v: Vec<f64>| -> PyResult<Py<PyArray3<f64>>> {
            let a = Array3::from_shape_vec((n, segs, 2), v).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
            Ok(a.into_pyarray(py).unbind())
        };
        let s = run.stats();
        let stats = PyDict::new(py);
        stats.set_item("rhs_evals", s.rhs_evals)?;
        stats.set_item("accepted_steps", s.accepted_steps)?;
        stats.set_item("rejected_steps", s.rejected_steps)?;
        stats.set_item("jacobian_evals", s.jacobian_evals)?;
        stats.set_item("lu_decompositions", s.lu_decompositions)?;
        stats.set_item("newton_iterations", s.newton_iterations)?;
        Ok(Trajectory {
            t: Array1::from(run.times().to_vec()).into_pyarray(py).unbind(),
            kappa: cube(kappa)?,
            dkappa: cube(dkappa)?,
            tau: cube(tau)?,
            tip: Array2::from_shape_vec((n, 3), tip)
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?
                .into_pyarray(py)
                .unbind(),
            stats: stats.unbind(),
            samples: n,
            segments: segs,
            t_end: run.times().last().copied().unwrap_or(f64::NAN),
        })
    }
}

/// Runs a scenario (as `flexarm simulate`) and returns its `Trajectory`.
///
/// Raises `ValueError` for bad input (naming the key) and `DivergedError` when the run
/// fails part-way; the error's `.trajectory` holds the samples up to then.
#[pyfunction]
fn simulate(py: Python<'_>, scenario: &Bound<'_, PyAny>) -> PyResult<Trajectory> {
    let loaded = load(scenario)?;
    let arm = loaded.scenario.prepare().map_err(|e| invalid(&loaded, &e))?.arm;
    // The prepared models are not `Send`: the worker prepares its own copy.
    let to_run = loaded.scenario.clone();
    let run =
        interruptible(py, true, move |stop| to_run.prepare().and_then(|p| p.run_observed(&mut [&mut StopWhen(stop)])))?
            .map_err(|e| invalid(&loaded, &e))?;
    match run.outcome {
        Outcome::Completed => Trajectory::new(py, &arm, &run.trajectory),
        Outcome::Diverged(source) => {
            let partial = &run.trajectory;
            let reached = partial.times().last().copied().unwrap_or(0.0);
            let message = format!(
                "{}: the run diverged at t = {}: {}; the trajectory holds the {} samples up to t = {reached}",
                loaded.origin,
                source.t,
                source.kind,
                partial.len()
            );
            let err = DivergedError::new_err(message);
            let value = err.value(py);
            value.setattr("t", source.t)?;
            value.setattr("trajectory", Trajectory::new(py, &arm, partial)?)?;
            Err(err)
        }
        // Only the stop flag ends a run early, and then `interruptible` raised already.
        Outcome::Interrupted { t } => Err(PyKeyboardInterrupt::new_err(format!("interrupted at t = {t}"))),
    }
}

/// The certifier of a scenario: its arm, gains and uncertainty bound.
fn certifier(loaded: &Source) -> PyResult<(Certifier, flexarm::scenario::Prepared)> {
    let prepared = loaded.scenario.prepare().map_err(|e| invalid(loaded, &e))?;
    let certifier = prepared.certifier().map_err(|e| failed(loaded, e))?;
    Ok((certifier, prepared))
}

/// Checks the scenario's gains (as `flexarm certify --json`) and returns the same document
/// as a dict: `printed`, `corrected`, `tight`, `k1`, `k2`, `bound`. With `rate`, the robust
/// certificate asks whether the parameter box certifies that V-rate (`certify --rate`).
#[pyfunction]
#[pyo3(signature = (scenario, *, rate = None))]
fn certify<'py>(py: Python<'py>, scenario: &Bound<'py, PyAny>, rate: Option<f64>) -> PyResult<Bound<'py, PyAny>> {
    let loaded = load(scenario)?;
    let (certifier, prepared) = certifier(&loaded)?;
    // The same calls as `flexarm certify --json`: the loop certificate, then the idealised
    // checks with their applicability to the configured loop.
    let loop_certifier = prepared.loop_certifier().map_err(|e| failed(&loaded, e))?;
    let looped = loop_certifier.certify().map_err(|e| failed(&loaded, e))?;
    let checks = loop_certifier.idealised().map_err(|e| failed(&loaded, e))?;
    let robust = prepared.robust_certificate_for(rate).map_err(|e| failed(&loaded, e))?;
    let mut report = CertifyReport::new(&certifier, &checks).with_loop(&looped);
    if let Some(r) = &robust {
        report = report.with_robust(r);
    }
    let json = report.to_json();
    py.import("json")?.call_method1("loads", (json,))
}

/// `(min, max, steps)` → the grid the CLI's `MIN:MAX:STEPS` gives; errors name the keyword.
fn grid(name: &str, spec: (f64, f64, usize)) -> PyResult<Vec<f64>> {
    gain_grid(spec.0, spec.1, spec.2).map_err(|e| PyValueError::new_err(format!("`{name}` = {spec:?}: {e}")))
}

/// Runs the three checks and the configured loop's certificate over a gain grid (as
/// `flexarm gain-map`). `k1` and `k2` are `(min, max, steps)`: `steps` values from `min`
/// to `max`, ends included.
///
/// Returns a dict of numpy arrays: `k1` (a,), `k2` (b,), and over the grid (a, b) the masks
/// `printed`, `corrected`, `tight` (certified) and the rates `printed_claimed_rate`,
/// `corrected_rate`, `tight_rate` (NaN where not certified), `best_rate` (0 where nothing
/// certifies) of the idealised checks; the mask `applies_to_configured_loop` (whether those
/// are about the loop as configured: not under a zero-order hold, saturation, an
/// unbalanced feedforward or an h outside the bound); the mask `configured` and the
/// arrays `configured_rate`, `configured_v_inf` (NaN where not certified) of the
/// certificate that covers the run as configured, which `configured_certificate` names
/// (`"loop"`, or `"robust"` over the scenario's parameter box), and `configured_refusal`,
/// a list of `a` lists of `b` reasons (`None` where certified).
#[pyfunction]
#[pyo3(signature = (scenario, *, k1, k2))]
fn gain_map<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    k1: (f64, f64, usize),
    k2: (f64, f64, usize),
) -> PyResult<Bound<'py, PyDict>> {
    let loaded = load(scenario)?;
    loaded.scenario.check_gain_map().map_err(|e| invalid(&loaded, &e))?;
    // The scenario's own errors name their key (and line) here, not as a grid point's.
    loaded.scenario.prepare().map_err(|e| invalid(&loaded, &e))?;
    let (k1, k2) = (grid("k1", k1)?, grid("k2", k2)?);
    let scenario = loaded.scenario.clone();
    let (rows, cols) = (k1.len(), k2.len());
    // Point by point through the study driver (on every core), so Ctrl-C ends it at the
    // next point instead of leaving it to run on.
    let points = interruptible(py, true, {
        let (k1, k2) = (k1.clone(), k2.clone());
        move |stop| {
            let mut points = Vec::with_capacity(rows * cols);
            let point = |i: usize| {
                if stop.load(Ordering::Relaxed) {
                    return Err(StudyError::Item { index: i, message: "interrupted".into() });
                }
                scenario
                    .gain_point(k1[i / cols], k2[i % cols])
                    .map_err(|e| StudyError::Item { index: i, message: e.to_string() })
            };
            study::run_items(
                Shard::new(0, 1)?,
                rows * cols,
                None,
                point,
                || {},
                |p| {
                    points.push(p);
                    Ok(())
                },
            )?;
            Ok::<_, StudyError>(points)
        }
    })?
    .map_err(|e| failed(&loaded, e))?;
    let out = PyDict::new(py);
    let plane = |v: Vec<f64>| Array2::from_shape_vec((rows, cols), v).map(|a| a.into_pyarray(py));
    let mask = |v: Vec<bool>| Array2::from_shape_vec((rows, cols), v).map(|a| a.into_pyarray(py));
    let shape_err = |e: numpy::ndarray::ShapeError| PyRuntimeError::new_err(e.to_string());
    let p = &points;
    let rate =
        |f: fn(&flexarm::stability::GainPoint) -> Option<f64>| p.iter().map(|q| f(q).unwrap_or(f64::NAN)).collect();
    out.set_item("k1", Array1::from(k1).into_pyarray(py))?;
    out.set_item("k2", Array1::from(k2).into_pyarray(py))?;
    out.set_item("printed", mask(p.iter().map(|q| q.printed).collect()).map_err(shape_err)?)?;
    out.set_item("corrected", mask(p.iter().map(|q| q.corrected_rate.is_some()).collect()).map_err(shape_err)?)?;
    out.set_item("tight", mask(p.iter().map(|q| q.tight_rate.is_some()).collect()).map_err(shape_err)?)?;
    out.set_item(
        "printed_claimed_rate",
        plane(p.iter().map(|q| if q.printed { q.printed_claimed_rate } else { f64::NAN }).collect())
            .map_err(shape_err)?,
    )?;
    out.set_item("corrected_rate", plane(rate(|q| q.corrected_rate)).map_err(shape_err)?)?;
    out.set_item("tight_rate", plane(rate(|q| q.tight_rate)).map_err(shape_err)?)?;
    out.set_item("best_rate", plane(p.iter().map(|q| q.best_rate).collect()).map_err(shape_err)?)?;
    // `gain_point` gives every point its configured loop.
    let configured: Vec<&ConfiguredPoint> = p.iter().filter_map(|q| q.configured.as_ref()).collect();
    let applies = configured.iter().map(|c| c.applies_to_configured_loop).collect();
    out.set_item("applies_to_configured_loop", mask(applies).map_err(shape_err)?)?;
    out.set_item("configured", mask(configured.iter().map(|c| c.rate.is_some()).collect()).map_err(shape_err)?)?;
    let or_nan = |v: Option<f64>| v.unwrap_or(f64::NAN);
    out.set_item("configured_rate", plane(configured.iter().map(|c| or_nan(c.rate)).collect()).map_err(shape_err)?)?;
    let floors = configured.iter().map(|c| or_nan(c.v_inf)).collect();
    out.set_item("configured_v_inf", plane(floors).map_err(shape_err)?)?;
    // One certificate covers every point: the scenario's box, or its absence, is the same.
    let certificate = configured.first().map_or(ConfiguredCertificate::Loop, |c| c.certificate);
    out.set_item("configured_certificate", certificate.name())?;
    let refusals: Vec<Vec<Option<String>>> =
        configured.chunks(cols.max(1)).map(|row| row.iter().map(|c| c.reason.clone()).collect()).collect();
    out.set_item("configured_refusal", refusals)?;
    Ok(out)
}

/// Runs `runs` perturbed copies of the scenario (as `flexarm montecarlo`): every plant
/// parameter and both gains scaled by factors drawn uniformly in `[1 − spread, 1 + spread]`,
/// run `i` seeded from `(seed, i)` only, on `threads` threads (all cores for `None`).
///
/// Returns a dict with one numpy array `(runs,)` per CSV column of `flexarm montecarlo`
/// (`index`, `seed`, `inertia`, `damping`, `elastic`, `stiffness`, `length`, `k1`, `k2`,
/// `final_error`, `settling_time` (NaN where a run never settles), `overshoot`,
/// `peak_torque`, `diverged`, `steps`) and `summary`, the document of `--summary FILE`.
/// With a fixed-step method whose step leaves the flow of the nominal loop or of a corner
/// of the spread box, it first warns (`RuntimeWarning`) as the command does, and notes
/// (also a `RuntimeWarning`) a fixed step under an h whose coupling the check does not see.
#[pyfunction]
#[pyo3(signature = (scenario, *, runs, seed, spread = 0.2, threads = None))]
fn montecarlo<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    runs: usize,
    seed: u64,
    spread: f64,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let loaded = load(scenario)?;
    let study = MonteCarlo::new(loaded.scenario.clone(), runs, seed)
        .map_err(|e| invalid(&loaded, &e))?
        .with_spread(spread)
        .map_err(|_| {
            PyValueError::new_err(format!("`spread` = {spread}: must be in [0, 1) (a factor must stay positive)"))
        })?;
    // As `flexarm montecarlo`: one warning when the fixed step leaves the flow of a loop
    // in the study's box (a run's row can then be finite and not diverged).
    if let Some(notice) = study.fixed_step_notice() {
        let message = std::ffi::CString::new(notice.message).unwrap_or_default();
        PyErr::warn(py, py.get_type::<pyo3::exceptions::PyRuntimeWarning>().as_any(), &message, 1)?;
    }
    let rows = interruptible(py, true, move |stop| {
        let mut rows = Vec::with_capacity(runs);
        let run = |i: usize| {
            if stop.load(Ordering::Relaxed) {
                return Err(StudyError::Item { index: i, message: "interrupted".into() });
            }
            study.run_one(i)
        };
        study::run_items(
            Shard::new(0, 1)?,
            runs,
            threads,
            run,
            || {},
            |r| {
                rows.push(r);
                Ok(())
            },
        )?;
        Ok::<_, StudyError>(rows)
    })?
    .map_err(|e| failed(&loaded, e))?;
    let out = PyDict::new(py);
    let column = |f: fn(&Row) -> f64| Array1::from_iter(rows.iter().map(f)).into_pyarray(py);
    out.set_item("index", Array1::from_iter(rows.iter().map(|r| r.index as u64)).into_pyarray(py))?;
    out.set_item("seed", Array1::from_iter(rows.iter().map(|r| r.draw.seed)).into_pyarray(py))?;
    out.set_item("inertia", column(|r| r.draw.plant.inertia_density))?;
    out.set_item("damping", column(|r| r.draw.plant.damping))?;
    out.set_item("elastic", column(|r| r.draw.plant.elastic))?;
    out.set_item("stiffness", column(|r| r.draw.plant.stiffness))?;
    out.set_item("length", column(|r| r.draw.plant.length))?;
    out.set_item("k1", column(|r| r.draw.k1))?;
    out.set_item("k2", column(|r| r.draw.k2))?;
    out.set_item("final_error", column(|r| r.final_error))?;
    out.set_item("settling_time", column(|r| r.settling_time.unwrap_or(f64::NAN)))?;
    out.set_item("overshoot", column(|r| r.overshoot))?;
    out.set_item("peak_torque", column(|r| r.peak_torque))?;
    out.set_item("diverged", Array1::from_iter(rows.iter().map(|r| r.diverged)).into_pyarray(py))?;
    out.set_item("steps", Array1::from_iter(rows.iter().map(|r| r.steps)).into_pyarray(py))?;
    let summary =
        serde_json::to_string(&Summary::of(&rows).report()).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    out.set_item("summary", py.import("json")?.call_method1("loads", (summary,))?)?;
    Ok(out)
}

/// Designs gains for the scenario (as `flexarm design --json`): the smallest `k1` (within
/// 2 %) with `k1 <= k1_max`, and at it the `k2 <= k2_max` of the highest rate, that certify
/// the V-rate `rate` for every plant of the scenario's `[uncertainty]` box (the scenario's
/// own plant when it has no intervals).
///
/// A non-uniform arm gets one pair per segment, minimising the largest `k1`;
/// `per_component=True` asks for one per component (as `--per-component`).
///
/// Returns the CLI's document as a dict: `k1` and `k2` as `[θ, q]` per segment, `rate`, and
/// `certificate` (the robust certificate). Raises `ValueError` when no gains within the
/// limits reach `rate`, with the largest certifiable rate in the message.
#[pyfunction]
#[pyo3(signature = (scenario, *, rate, k1_max = 200.0, k2_max = 100.0, per_component = false))]
fn design<'py>(
    py: Python<'py>,
    scenario: &Bound<'py, PyAny>,
    rate: f64,
    k1_max: f64,
    k2_max: f64,
    per_component: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let loaded = load(scenario)?;
    for (name, v) in [("rate", rate), ("k1_max", k1_max), ("k2_max", k2_max)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(PyValueError::new_err(format!("`{name}` = {v}: must be finite and > 0")));
        }
    }
    let to_design = loaded.scenario.clone();
    let options = DesignOptions::new(rate, k1_max, k2_max).per_component(per_component);
    let found = interruptible(py, false, move |_| to_design.design(&options))?.map_err(|e| invalid(&loaded, &e))?;
    let d = found.map_err(|refusal| failed(&loaded, refusal.message(&options)))?;
    let json = DesignReport::new(&d).to_json();
    py.import("json")?.call_method1("loads", (json,))
}

/// One `(n, N, 2)` array of `run` (a `Trajectory` or a dict of arrays) as the record's
/// columns: `columns[j][k]` is component `j` (`θ1, q1, θ2, …`) at sample `k`.
fn components(run: &Bound<'_, PyAny>, name: &str, n: usize) -> PyResult<Vec<Vec<f64>>> {
    let value = if run.is_instance_of::<PyDict>() { run.get_item(name) } else { run.getattr(name) }.map_err(|_| {
        PyValueError::new_err(format!("`{name}`: the run has no `{name}` array (a run needs t, kappa, dkappa and tau)"))
    })?;
    let array: numpy::PyReadonlyArray3<'_, f64> = value.extract().map_err(|_| {
        PyValueError::new_err(format!("`{name}`: expected a float array of shape (n, N, 2), as Trajectory.{name}"))
    })?;
    let a = array.as_array();
    let (rows, segments, two) = a.dim();
    if rows != n || two != 2 {
        return Err(PyValueError::new_err(format!(
            "`{name}`: shape ({rows}, {segments}, {two}), expected ({n}, N, 2)"
        )));
    }
    Ok((0..2 * segments).map(|j| (0..n).map(|k| a[[k, j / 2, j % 2]]).collect()).collect())
}

/// Fits the per-segment coefficients of eq. (2) to a measured run, as `flexarm identify
/// --json`: `run` is a `Trajectory` (or a dict with `t` `(n,)` and `kappa`, `dkappa`, `tau`
/// `(n, N, 2)`; `tau` the torque actually applied). With `length` and `inertia` (one value
/// for every segment, or one per segment) the physical parameters are reported too.
///
/// Returns the CLI's JSON document as a dict: `estimates`, `box`, `confidence`,
/// `condition_number`, `effective_sample_count`, `eta`, `segments`, `window`.
#[pyfunction]
#[pyo3(signature = (run, *, length = None, inertia = None, confidence = 0.95))]
fn identify<'py>(
    py: Python<'py>,
    run: &Bound<'py, PyAny>,
    length: Option<Vec<f64>>,
    inertia: Option<Vec<f64>>,
    confidence: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let t = if run.is_instance_of::<PyDict>() { run.get_item("t") } else { run.getattr("t") }
        .map_err(|_| PyValueError::new_err("`t`: the run has no `t` array (a run needs t, kappa, dkappa and tau)"))?;
    let t: Vec<f64> = t.extract().map_err(|_| PyValueError::new_err("`t`: expected a float array of shape (n,)"))?;
    let n = t.len();
    let (kappa, dkappa, tau) =
        (components(run, "kappa", n)?, components(run, "dkappa", n)?, components(run, "tau", n)?);
    let record = Record::new(t, kappa, dkappa, tau).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let (length, inertia) = (length.unwrap_or_default(), inertia.unwrap_or_default());
    if length.len() != inertia.len() {
        return Err(PyValueError::new_err(format!(
            "`length` has {} values and `inertia` {}: give one value for all segments or one per segment to each",
            length.len(),
            inertia.len()
        )));
    }
    let known = length.iter().zip(&inertia).map(|(&length, &inertia)| Known { inertia, length }).collect();
    let options = Options { confidence, known, ..Options::default() };
    let fit = interruptible(py, false, move |_| flexarm::identify::identify(&record, &options))?
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let json = serde_json::to_string(&fit).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (json,))
}

/// A scenario as a dict of the scenario schema: a built-in by name, or any scenario
/// `simulate` accepts, read and normalised (every key present, defaults filled in).
#[pyfunction]
fn scenario<'py>(py: Python<'py>, spec: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let loaded = load(spec)?;
    py.import("json")?.call_method1("loads", (loaded.scenario.to_json(),))
}

/// A scenario as TOML text (what `flexarm scenario NAME` prints): a template to edit.
#[pyfunction]
fn to_toml(spec: &Bound<'_, PyAny>) -> PyResult<String> {
    Ok(load(spec)?.scenario.to_toml())
}

/// The names of the built-in scenarios.
#[pyfunction]
fn scenarios() -> Vec<&'static str> {
    Scenario::BUILT_IN.to_vec()
}

/// Simulate, control and certify continuum arms (Ivanescu et al.'s lumped curvature model).
#[pymodule(name = "flexarm")]
fn flexarm_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(certify, m)?)?;
    m.add_function(wrap_pyfunction!(gain_map, m)?)?;
    m.add_function(wrap_pyfunction!(montecarlo, m)?)?;
    m.add_function(wrap_pyfunction!(identify, m)?)?;
    m.add_function(wrap_pyfunction!(design, m)?)?;
    m.add_function(wrap_pyfunction!(scenario, m)?)?;
    m.add_function(wrap_pyfunction!(scenarios, m)?)?;
    m.add_function(wrap_pyfunction!(to_toml, m)?)?;
    m.add_class::<Trajectory>()?;
    m.add("DivergedError", m.py().get_type::<DivergedError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
