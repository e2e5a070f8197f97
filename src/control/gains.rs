//! The diagonal PD gains `K1 = diag(k_1θ^i, k_1q^i)`, `K2 = diag(k_2θ^i, k_2q^i)` of eq. (15).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, require_non_negative};

/// The gains of the PD law (15) per segment `i` and curvature component: `K1 =
/// diag(k_1θ^i, k_1q^i)` and `K2 = diag(k_2θ^i, k_2q^i)`, stored in the flat state layout
/// `[θ1, q1, θ2, q2, …]` of [`Arm`](crate::model::Arm).
///
/// One scalar `k1`, `k2` for every component ([`Gains::uniform`]) is the simple case the
/// paper's examples use; [`Gains::per_segment`] gives each segment its own pair and
/// [`Gains::per_component`] each component of each segment its own. All gains are finite and
/// `≥ 0`. In JSON the gains are `{"k1": [[θ, q], …], "k2": [[θ, q], …]}`, one row per
/// segment, as scenario files write them.
///
/// ```
/// use flexarm::control::Gains;
/// let g = Gains::per_component(&[[20.0, 20.0], [15.0, 18.0]], &[[8.0, 8.0], [6.0, 7.0]])?;
/// assert_eq!(g.k1(), &[20.0, 20.0, 15.0, 18.0]);
/// assert_eq!(g.as_uniform(), None);
/// assert_eq!(g.segment(0), Some((20.0, 8.0)));
/// assert_eq!(g.segment(1), None); // θ and q differ in segment 1
/// # Ok::<(), flexarm::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(try_from = "GainRows", into = "GainRows")]
pub struct Gains {
    /// `k1` per component (flat layout).
    k1: Vec<f64>,
    /// `k2` per component (flat layout).
    k2: Vec<f64>,
}

/// The component names of the flat layout, as error fields spell them (`k1[1].q`).
const COMPONENTS: [&str; 2] = ["theta", "q"];

impl Gains {
    /// `k1`, `k2` on every component of `n_segments` segments (`K_j = k_j·I`, eq. 15).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a negative or non-finite `k1` or `k2`.
    pub fn uniform(n_segments: usize, k1: f64, k2: f64) -> Result<Self> {
        require_non_negative("k1", k1)?;
        require_non_negative("k2", k2)?;
        Ok(Gains { k1: vec![k1; 2 * n_segments], k2: vec![k2; 2 * n_segments] })
    }

    /// One pair per segment: `K1 = k1[i]·I`, `K2 = k2[i]·I` on segment `i`.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] when `k1` and `k2` differ in length;
    /// [`Error::InvalidParameter`] for a negative or non-finite entry (field `k1[i]`).
    pub fn per_segment(k1: &[f64], k2: &[f64]) -> Result<Self> {
        let rows = |k: &[f64]| k.iter().map(|&v| [v, v]).collect::<Vec<_>>();
        Self::per_component(&rows(k1), &rows(k2)).map_err(|e| match e {
            // Both components of a row are the same entry: name the entry, not a component.
            Error::InvalidParameter { field, value, reason } => {
                let field = field.trim_end_matches(".theta").trim_end_matches(".q").to_owned();
                Error::InvalidParameter { field, value, reason }
            }
            e => e,
        })
    }

    /// One `[θ, q]` row per segment: `K1 = diag(k1[i][0], k1[i][1])` and likewise `K2` on
    /// segment `i`.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] (field `k2`) when `k1` and `k2` have different numbers of
    /// rows; [`Error::InvalidParameter`] for a negative or non-finite entry, naming it
    /// (`k1[1].q`).
    pub fn per_component(k1: &[[f64; 2]], k2: &[[f64; 2]]) -> Result<Self> {
        if k1.len() != k2.len() {
            return Err(Error::DimensionMismatch { field: "k2".into(), expected: k1.len(), found: k2.len() });
        }
        let flat = |name: &str, rows: &[[f64; 2]]| -> Result<Vec<f64>> {
            let mut out = Vec::with_capacity(2 * rows.len());
            for (i, row) in rows.iter().enumerate() {
                for (c, &v) in row.iter().enumerate() {
                    // The field's name is formatted only for an error: this runs for every
                    // Monte Carlo draw.
                    if !(v.is_finite() && v >= 0.0) {
                        require_non_negative(&format!("{name}[{i}].{}", COMPONENTS[c]), v)?;
                    }
                    out.push(v);
                }
            }
            Ok(out)
        };
        Ok(Gains { k1: flat("k1", k1)?, k2: flat("k2", k2)? })
    }

    /// The number of segments the gains are for.
    pub fn n_segments(&self) -> usize {
        self.k1.len() / 2
    }

    /// `k1` per component, flat layout `[k_1θ^1, k_1q^1, …]`.
    pub fn k1(&self) -> &[f64] {
        &self.k1
    }

    /// `k2` per component, flat layout.
    pub fn k2(&self) -> &[f64] {
        &self.k2
    }

    /// `k1` as one `[θ, q]` row per segment.
    pub fn k1_rows(&self) -> Vec<[f64; 2]> {
        rows(&self.k1)
    }

    /// `k2` as one `[θ, q]` row per segment.
    pub fn k2_rows(&self) -> Vec<[f64; 2]> {
        rows(&self.k2)
    }

    /// `(k1, k2)` when every component of every segment has the same pair (the scalar
    /// law of eq. 15 with `K_j = k_j·I`), `None` otherwise or for zero segments.
    pub fn as_uniform(&self) -> Option<(f64, f64)> {
        let (&k1, &k2) = (self.k1.first()?, self.k2.first()?);
        (self.k1.iter().all(|&v| v == k1) && self.k2.iter().all(|&v| v == k2)).then_some((k1, k2))
    }

    /// Segment `i`'s `(k1, k2)` when its θ and q components share them, `None` when they
    /// differ (or `i` is out of range).
    pub fn segment(&self, i: usize) -> Option<(f64, f64)> {
        let (a, b) = (self.k1.get(2 * i..2 * i + 2)?, self.k2.get(2 * i..2 * i + 2)?);
        (a[0] == a[1] && b[0] == b[1]).then_some((a[0], b[0]))
    }

    /// Segment `i`'s `(k1, k2)` per component: `[(k_1θ, k_2θ), (k_1q, k_2q)]`.
    ///
    /// # Panics
    /// If `i ≥ n_segments()`.
    pub fn components(&self, i: usize) -> [(f64, f64); 2] {
        [(self.k1[2 * i], self.k2[2 * i]), (self.k1[2 * i + 1], self.k2[2 * i + 1])]
    }

    /// The same gains scaled by `lambda ≥ 0` (`λK1`, `λK2`: a saturated loop's sector).
    pub(crate) fn scaled(&self, lambda: f64) -> Self {
        let scale = |g: &[f64]| g.iter().map(|v| lambda * v).collect();
        Gains { k1: scale(&self.k1), k2: scale(&self.k2) }
    }
}

/// The JSON form of [`Gains`]: one `[θ, q]` row per segment.
#[derive(Serialize, Deserialize)]
struct GainRows {
    k1: Vec<[f64; 2]>,
    k2: Vec<[f64; 2]>,
}

impl TryFrom<GainRows> for Gains {
    type Error = Error;
    fn try_from(r: GainRows) -> Result<Self> {
        Gains::per_component(&r.k1, &r.k2)
    }
}

impl From<Gains> for GainRows {
    fn from(g: Gains) -> Self {
        GainRows { k1: g.k1_rows(), k2: g.k2_rows() }
    }
}

fn rows(flat: &[f64]) -> Vec<[f64; 2]> {
    flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
}
