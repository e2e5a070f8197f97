//! The `(K1, K2)` gain map: which check certifies where, and the best guaranteed rate.

use std::fmt::Write as _;
use std::io::Write;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, require_non_negative};
use crate::model::{Arm, UncertaintyBound};
use crate::stability::{Assumption, Certifier, Failure, LoopCertifier, Method, RobustCertifier};
use crate::study::{self, Shard, StudyError};

/// Most values on one axis of a gain grid.
pub const MAX_GRID_STEPS: usize = 10_000;

/// `steps` evenly spaced gains from `min` to `max`, ends included and exact: the grid of
/// the CLI's `MIN:MAX:STEPS` and of the Python `gain_map`'s `(min, max, steps)`.
///
/// Value `i` is `min + (max − min)·i/(steps − 1)` (one rounding when the product is exact);
/// where `(max − min)·i` would overflow (`0:1e308:3`) the fraction `i/(steps − 1)` is applied
/// first. No value leaves `[min, max]`.
///
/// # Errors
/// A one-line message unless `0 ≤ min ≤ max` are finite and `1 ≤ steps ≤`
/// [`MAX_GRID_STEPS`] (`steps = 1` only when `min = max`).
pub fn gain_grid(min: f64, max: f64, steps: usize) -> std::result::Result<Vec<f64>, String> {
    if !(min.is_finite() && max.is_finite() && min >= 0.0 && max >= min) {
        return Err(format!("need finite 0 <= MIN <= MAX, got {min}:{max}"));
    }
    if steps == 0 || steps > MAX_GRID_STEPS || (steps == 1 && max != min) {
        return Err(format!("STEPS must be 1..={MAX_GRID_STEPS} (1 only when MIN = MAX), got {steps}"));
    }
    let point = |i: usize| {
        if steps == 1 || i == 0 {
            return min;
        }
        if i == steps - 1 {
            return max;
        }
        let (d, i, m) = (max - min, i as f64, (steps - 1) as f64);
        let step = if (d * i).is_finite() { d * i / m } else { d * (i / m) };
        (min + step).clamp(min, max)
    };
    Ok((0..steps).map(point).collect())
}

/// One grid point of a [`GainMap`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GainPoint {
    /// `k1` (eq. 15).
    pub k1: f64,
    /// `k2` (eq. 15).
    pub k2: f64,
    /// Whether (16)–(18) as printed admit some `(α, β, γ)` (not a guarantee).
    pub printed: bool,
    /// The rate (34) claims at the printed witness.
    pub printed_claimed_rate: f64,
    /// Corrected V-rate, if certified.
    pub corrected_rate: Option<f64>,
    /// Tight V-rate, if certified.
    pub tight_rate: Option<f64>,
    /// Best sound V-rate (0 when nothing certifies).
    pub best_rate: f64,
    /// Which sound check gives it.
    pub best_method: Option<Method>,
    /// Why the tight check failed, if it did.
    pub tight_failure: Option<Failure>,
    /// The loop as configured at these gains, for a map of a scenario
    /// ([`Scenario::gain_map`](crate::scenario::Scenario::gain_map)); `None` for a map of
    /// the idealised checks alone ([`GainMap::compute`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub configured: Option<ConfiguredPoint>,
}

/// Which certificate covers the configured run at a grid point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ConfiguredCertificate {
    /// The loop certificate of the configured loop ([`LoopCertifier`]).
    Loop,
    /// The robust certificate over the scenario's parameter box ([`RobustCertifier`]).
    Robust,
}

impl ConfiguredCertificate {
    /// Its name in CSV and Python: `loop` or `robust` (as in JSON).
    pub fn name(self) -> &'static str {
        match self {
            ConfiguredCertificate::Loop => "loop",
            ConfiguredCertificate::Robust => "robust",
        }
    }
}

/// What the idealised columns of a [`GainPoint`] may not be about: the loop as the
/// scenario configures it at these gains (offsets, zero-order hold, saturation, the
/// configured h and start, and the parameter box when the scenario gives one).
///
/// The printed, corrected and tight checks are about the continuous, unsaturated loop
/// with exact feedforward and an h inside the bound ([`Assumption::IDEALISED`]). Where the
/// configured loop breaks one of those, `applies_to_configured_loop` is `false` and their
/// rates promise nothing about the run; `rate` is then the only figure that does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConfiguredPoint {
    /// Whether the idealised checks' assumptions hold for the configured loop at these
    /// gains (none of [`ConfiguredPoint::idealised_violations`]).
    pub applies_to_configured_loop: bool,
    /// The idealised checks' assumptions the configured loop breaks.
    pub violated: Vec<String>,
    /// The certificate that covers the configured run: the robust one when the scenario
    /// gives a parameter box, the loop certificate otherwise.
    pub certificate: ConfiguredCertificate,
    /// Its V-rate, if it certifies the run.
    pub rate: Option<f64>,
    /// The floor `v_inf` that offsets hold `V` at, if it certifies the run.
    pub v_inf: Option<f64>,
    /// Why it refused, if it did.
    pub reason: Option<String>,
}

impl ConfiguredPoint {
    /// The configured loop of `loop_certifier` (at the point's gains), covered by
    /// `robust` (the same loop over its parameter box) when given.
    ///
    /// # Errors
    /// As [`LoopCertifier::certify`] and [`RobustCertifier::certify`]. A law the idealised
    /// checks cannot see into is not an error: it breaks [`Assumption::PD_LAW`].
    pub fn of(loop_certifier: &LoopCertifier<'_>, robust: Option<&RobustCertifier<'_>>) -> Result<Self> {
        let violated = Self::idealised_violations(loop_certifier)?;
        let (certificate, certified, rate, v_inf, reason) = match robust {
            Some(r) => {
                let c = r.certify()?;
                (ConfiguredCertificate::Robust, c.certified, c.rate, c.v_inf, c.reason)
            }
            None => {
                let c = loop_certifier.certify()?;
                (ConfiguredCertificate::Loop, c.certified, c.rate, c.v_inf, c.reason)
            }
        };
        Ok(ConfiguredPoint {
            applies_to_configured_loop: violated.is_empty(),
            violated,
            certificate,
            rate: certified.then_some(rate),
            v_inf: certified.then_some(v_inf),
            reason: if certified { None } else { reason },
        })
    }

    /// [`LoopCertifier::idealised_violations`], with a law that does not describe itself
    /// as a PD law breaking [`Assumption::PD_LAW`] instead of failing.
    ///
    /// # Errors
    /// None at present; the `Result` keeps [`LoopCertifier::idealised_violations`]'s.
    pub fn idealised_violations(loop_certifier: &LoopCertifier<'_>) -> Result<Vec<String>> {
        match loop_certifier.idealised_violations() {
            Ok(v) => Ok(v.into_iter().map(str::to_owned).collect()),
            Err(Error::Unsupported(_)) => Ok(vec![Assumption::PD_LAW.to_owned()]),
            Err(e) => Err(e),
        }
    }
}

/// A `(K1, K2)` grid for one plant and uncertainty bound (serde data; see
/// `examples/gain_map.rs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GainMap {
    /// The bound assumed.
    pub bound: UncertaintyBound,
    /// Grid of `k1` values.
    pub k1: Vec<f64>,
    /// Grid of `k2` values.
    pub k2: Vec<f64>,
    /// Row-major points: `points[i * k2.len() + j]` is `(k1[i], k2[j])`.
    pub points: Vec<GainPoint>,
}

impl GainMap {
    /// Runs all three checks at every `(k1, k2)` of the grid.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for an empty grid or a negative or non-finite gain;
    /// [`Error::NoConvergence`] if an eigen-solve fails.
    pub fn compute(arm: &Arm, bound: UncertaintyBound, k1: &[f64], k2: &[f64]) -> Result<Self> {
        if k1.is_empty() || k2.is_empty() {
            return Err(Error::invalid("grid size", 0.0, "both gain grids need at least one value"));
        }
        for (name, g) in [("k1", k1), ("k2", k2)] {
            for (i, v) in g.iter().enumerate() {
                require_non_negative(&format!("{name}[{i}]"), *v)?;
            }
        }
        let mut points = Vec::with_capacity(k1.len() * k2.len());
        for &a in k1 {
            for &b in k2 {
                points.push(GainPoint::compute(arm, bound, a, b)?);
            }
        }
        Ok(GainMap { bound, k1: k1.to_vec(), k2: k2.to_vec(), points })
    }

    /// The points of `shard` of the grid `k1 × k2` (work item `i·k2.len() + j` is
    /// `(k1[i], k2[j])`, row-major) as CSV to `out`: [`GainMap::CSV_HEADER`], then one
    /// [`GainPoint::to_csv`] line per point in grid order, on `threads` threads (rayon's
    /// global pool for `None`), calling `on_point` after each, through
    /// [`study::write_csv`]. The bytes do not depend on `threads`; the shards
    /// `0/N … N−1/N`, merged (`study::merge`), give the bytes of shard `0/1`, which are
    /// those of [`GainMap::to_csv`].
    ///
    /// # Errors
    /// As [`GainMap::compute`] for a grid point, as [`StudyError::Item`] with its index;
    /// [`StudyError::Io`] (path `output`) if `out` fails.
    #[allow(clippy::too_many_arguments)]
    pub fn write_csv(
        arm: &Arm,
        bound: UncertaintyBound,
        k1: &[f64],
        k2: &[f64],
        shard: Shard,
        threads: Option<usize>,
        out: &mut dyn Write,
        output: &str,
        on_point: impl Fn() + Sync,
    ) -> std::result::Result<(), StudyError> {
        let point = |a, b| GainPoint::compute(arm, bound, a, b).map_err(|e| e.to_string());
        let grid = GridCsv { k1, k2, shard, threads, output };
        grid.write(Self::CSV_HEADER, point, on_point, out)
    }

    /// The point at `(k1[i], k2[j])`, if inside the grid.
    pub fn point(&self, i: usize, j: usize) -> Option<&GainPoint> {
        if i < self.k1.len() && j < self.k2.len() { self.points.get(i * self.k2.len() + j) } else { None }
    }

    /// The CSV header of a map of the idealised checks alone ([`GainMap::compute`]),
    /// without the newline.
    pub const CSV_HEADER: &'static str =
        "k1,k2,printed,printed_claimed_rate,corrected_rate,tight_rate,best_rate,best_method";

    /// The CSV header of a scenario's map ([`Scenario::gain_map`](crate::scenario::Scenario::gain_map)):
    /// [`GainMap::CSV_HEADER`], then the configured loop's columns ([`ConfiguredPoint`]):
    /// `applies_to_configured_loop` (whether the idealised columns are about the run),
    /// `configured_certificate` (`loop` or `robust`), `configured_rate` and
    /// `configured_v_inf` (empty when not certified), `configured_refusal` (the reason,
    /// quoted; empty when certified).
    pub const CONFIGURED_CSV_HEADER: &'static str = "k1,k2,printed,printed_claimed_rate,corrected_rate,tight_rate,best_rate,best_method,\
         applies_to_configured_loop,configured_certificate,configured_rate,configured_v_inf,configured_refusal";

    /// The header of this map's CSV: [`GainMap::CONFIGURED_CSV_HEADER`] when its points
    /// carry the configured loop, [`GainMap::CSV_HEADER`] otherwise.
    pub fn csv_header(&self) -> &'static str {
        if self.points.first().is_some_and(|p| p.configured.is_some()) {
            Self::CONFIGURED_CSV_HEADER
        } else {
            Self::CSV_HEADER
        }
    }

    /// CSV with a header ([`GainMap::csv_header`]; empty field for "not certified"), one
    /// [`GainPoint::to_csv`] line per point.
    pub fn to_csv(&self) -> String {
        let mut s = format!("{}\n", self.csv_header());
        for p in &self.points {
            s.push_str(&p.to_csv());
        }
        s
    }
}

impl GainPoint {
    /// All three checks at `(k1, k2)`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a negative or non-finite gain;
    /// [`Error::NoConvergence`] if an eigen-solve fails.
    pub fn compute(arm: &Arm, bound: UncertaintyBound, k1: f64, k2: f64) -> Result<Self> {
        let c = Certifier::with_bound(arm, k1, k2, bound)?;
        let [p, co, t] = c.all()?;
        let corrected_rate = co.is_guarantee().then_some(co.rate);
        let tight_rate = t.is_guarantee().then_some(t.rate);
        let (best_rate, best_method) = match (corrected_rate, tight_rate) {
            (Some(x), Some(y)) if x > y => (x, Some(Method::Corrected)),
            (_, Some(y)) => (y, Some(Method::Tight)),
            (Some(x), None) => (x, Some(Method::Corrected)),
            (None, None) => (0.0, None),
        };
        Ok(GainPoint {
            k1,
            k2,
            printed: p.certified,
            printed_claimed_rate: p.rate,
            corrected_rate,
            tight_rate,
            best_rate,
            best_method,
            tight_failure: t.failure,
            configured: None,
        })
    }

    /// The point as one line of [`GainMap::to_csv`], with its newline.
    pub fn to_csv(&self) -> String {
        let opt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x}"));
        let m = match self.best_method {
            Some(Method::Tight) => "tight",
            Some(Method::Corrected) => "corrected",
            Some(Method::Printed) => "printed",
            None => "",
        };
        let mut line = format!(
            "{},{},{},{},{},{},{},{}",
            self.k1,
            self.k2,
            self.printed,
            self.printed_claimed_rate,
            opt(self.corrected_rate),
            opt(self.tight_rate),
            self.best_rate,
            m
        );
        if let Some(c) = &self.configured {
            let certificate = c.certificate.name();
            // RFC 4180: a field with a comma or a quote is quoted, its quotes doubled.
            let refusal = c.reason.as_deref().map_or(String::new(), |r| format!("\"{}\"", r.replace('"', "\"\"")));
            let _ = write!(
                line,
                ",{},{certificate},{},{},{refusal}",
                c.applies_to_configured_loop,
                opt(c.rate),
                opt(c.v_inf)
            );
        }
        line.push('\n');
        line
    }
}

/// A gain grid written as CSV through [`study::write_csv`]: item `i·k2.len() + j` is
/// `(k1[i], k2[j])`; what is computed at a point is the caller's.
pub(crate) struct GridCsv<'a> {
    pub(crate) k1: &'a [f64],
    pub(crate) k2: &'a [f64],
    pub(crate) shard: Shard,
    pub(crate) threads: Option<usize>,
    /// The output's name, for errors.
    pub(crate) output: &'a str,
}

impl GridCsv<'_> {
    /// `header`, then `point(k1, k2)`'s [`GainPoint::to_csv`] line at each point of the
    /// shard, in grid order; a point's error becomes [`StudyError::Item`] with its index.
    pub(crate) fn write(
        &self,
        header: &str,
        point: impl Fn(f64, f64) -> std::result::Result<GainPoint, String> + Sync,
        on_point: impl Fn() + Sync,
        out: &mut dyn Write,
    ) -> std::result::Result<(), StudyError> {
        let n2 = self.k2.len();
        let work = |i: usize| {
            point(self.k1[i / n2], self.k2[i % n2]).map_err(|message| StudyError::Item { index: i, message })
        };
        let items = self.k1.len() * n2;
        study::write_csv(self.shard, items, self.threads, header, work, on_point, |p| p.to_csv(), out, self.output)
    }
}
