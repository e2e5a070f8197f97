//! The `(K1, K2)` gain map: which check certifies where, and the best guaranteed rate.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, require_non_negative};
use crate::model::{Arm, UncertaintyBound};
use crate::stability::{Certifier, Failure, Method};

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
                let c = Certifier::with_bound(arm, a, b, bound)?;
                let [p, co, t] = c.all()?;
                let corrected_rate = co.is_guarantee().then_some(co.rate);
                let tight_rate = t.is_guarantee().then_some(t.rate);
                let (best_rate, best_method) = match (corrected_rate, tight_rate) {
                    (Some(x), Some(y)) if x > y => (x, Some(Method::Corrected)),
                    (_, Some(y)) => (y, Some(Method::Tight)),
                    (Some(x), None) => (x, Some(Method::Corrected)),
                    (None, None) => (0.0, None),
                };
                points.push(GainPoint {
                    k1: a,
                    k2: b,
                    printed: p.certified,
                    printed_claimed_rate: p.rate,
                    corrected_rate,
                    tight_rate,
                    best_rate,
                    best_method,
                    tight_failure: t.failure,
                });
            }
        }
        Ok(GainMap { bound, k1: k1.to_vec(), k2: k2.to_vec(), points })
    }

    /// The point at `(k1[i], k2[j])`, if inside the grid.
    pub fn point(&self, i: usize, j: usize) -> Option<&GainPoint> {
        if i < self.k1.len() && j < self.k2.len() { self.points.get(i * self.k2.len() + j) } else { None }
    }

    /// CSV with a header: `k1,k2,printed,printed_claimed_rate,corrected_rate,tight_rate,best_rate,best_method`
    /// (empty field for "not certified").
    pub fn to_csv(&self) -> String {
        let mut s =
            String::from("k1,k2,printed,printed_claimed_rate,corrected_rate,tight_rate,best_rate,best_method\n");
        let opt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x}"));
        for p in &self.points {
            let m = match p.best_method {
                Some(Method::Tight) => "tight",
                Some(Method::Corrected) => "corrected",
                Some(Method::Printed) => "printed",
                None => "",
            };
            s.push_str(&format!(
                "{},{},{},{},{},{},{},{}\n",
                p.k1,
                p.k2,
                p.printed,
                p.printed_claimed_rate,
                opt(p.corrected_rate),
                opt(p.tight_rate),
                p.best_rate,
                m
            ));
        }
        s
    }
}
