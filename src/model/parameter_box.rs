//! Uncertain plant parameters: intervals `[lo, hi]` on `I_p, b, c, EI, l` (eqs. 2, 4, 5).
//!
//! A [`ParameterBox`] holds an interval for any of the five parameters of a segment. An
//! interval applies to every segment, and each segment's value lies anywhere in it,
//! independently of the other segments' (the parameters are constant but unknown). A
//! parameter without an interval keeps each segment's nominal value. The nominal arm (the
//! one `simulate` runs and the feedforward `τ_d` is computed on) must lie in the box.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::model::{Arm, SegmentParams};

/// The five segment parameters in the order of [`ParameterBox::intervals`], named by their
/// scenario keys.
pub const PARAMETER_NAMES: [&str; 5] = ["inertia", "damping", "elastic", "stiffness", "length"];

/// Whether parameter `k` (in [`PARAMETER_NAMES`] order) must be strictly positive
/// (`I_p`, `EI`, `l`) or only non-negative (`b`, `c`), as [`Segment::new`](crate::model::Segment::new) requires.
const MUST_BE_POSITIVE: [bool; 5] = [true, false, false, true, true];

/// Intervals `[lo, hi]` on the segment parameters `I_p, b, c, EI, l`. An interval applies to
/// every segment, and each segment's value lies anywhere in it, independently of the other
/// segments' (constant but unknown); `None` keeps a parameter at each segment's nominal
/// value. The nominal arm must lie in the box ([`ParameterBox::check_nominal`]). Built
/// validated by [`ParameterBox::new`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ParameterBox {
    intervals: [Option<[f64; 2]>; 5],
}

/// One segment's parameters as five intervals `[lo, hi]` in [`PARAMETER_NAMES`] order
/// (a degenerate `[v, v]` for a parameter known exactly).
pub type SegmentBox = [[f64; 2]; 5];

impl ParameterBox {
    /// Intervals on `I_p` (`inertia`), `b` (`damping`), `c` (`elastic`), `EI`
    /// (`stiffness`) and `l` (`length`); `None` leaves a parameter at each segment's nominal.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the parameter (by its scenario key) when a bound
    /// is not finite, `lo > hi`, or the lower bound is ≤ 0 for `inertia`, `stiffness`,
    /// `length` (< 0 for `damping`, `elastic`).
    pub fn new(
        inertia: Option<[f64; 2]>,
        damping: Option<[f64; 2]>,
        elastic: Option<[f64; 2]>,
        stiffness: Option<[f64; 2]>,
        length: Option<[f64; 2]>,
    ) -> Result<Self> {
        let intervals = [inertia, damping, elastic, stiffness, length];
        for (k, iv) in intervals.iter().enumerate() {
            let Some([lo, hi]) = *iv else { continue };
            let name = PARAMETER_NAMES[k];
            if !lo.is_finite() {
                return Err(Error::invalid(name, lo, "the lower bound must be finite"));
            }
            if !hi.is_finite() {
                return Err(Error::invalid(name, hi, "the upper bound must be finite"));
            }
            if lo > hi {
                return Err(Error::invalid(name, lo, format!("the lower bound exceeds the upper bound {hi}")));
            }
            if MUST_BE_POSITIVE[k] && lo <= 0.0 {
                return Err(Error::invalid(name, lo, "the lower bound must be > 0 (the parameter must be positive)"));
            }
            if !MUST_BE_POSITIVE[k] && lo < 0.0 {
                return Err(Error::invalid(name, lo, "the lower bound must be >= 0"));
            }
        }
        Ok(ParameterBox { intervals })
    }

    /// The intervals in [`PARAMETER_NAMES`] order.
    pub fn intervals(&self) -> [Option<[f64; 2]>; 5] {
        self.intervals
    }

    /// `true` when no parameter is uncertain.
    pub fn is_exact(&self) -> bool {
        self.intervals.iter().all(Option::is_none)
    }

    /// The box of one segment whose nominal parameters are `nominal`.
    pub fn segment_box(&self, nominal: SegmentParams) -> SegmentBox {
        let values = params_array(nominal);
        std::array::from_fn(|k| self.intervals[k].unwrap_or([values[k]; 2]))
    }

    /// Checks that every segment's nominal value lies in its interval.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the parameter (`stiffness`), with the nominal
    /// value and the segment that holds it.
    pub fn check_nominal(&self, arm: &Arm) -> Result<()> {
        for (i, s) in arm.segments().iter().enumerate() {
            let values = params_array(s.params());
            for (k, iv) in self.intervals.iter().enumerate() {
                let Some([lo, hi]) = *iv else { continue };
                if !(lo <= values[k] && values[k] <= hi) {
                    let reason = format!("the nominal value of segment {i} is outside the interval [{lo}, {hi}]");
                    return Err(Error::invalid(PARAMETER_NAMES[k], values[k], reason));
                }
            }
        }
        Ok(())
    }
}

/// `params` in [`PARAMETER_NAMES`] order.
pub fn params_array(p: SegmentParams) -> [f64; 5] {
    [p.inertia_density, p.damping, p.elastic, p.stiffness, p.length]
}

/// The parameters of [`PARAMETER_NAMES`]-ordered values.
pub fn params_from_array(v: [f64; 5]) -> SegmentParams {
    SegmentParams { inertia_density: v[0], damping: v[1], elastic: v[2], stiffness: v[3], length: v[4] }
}
