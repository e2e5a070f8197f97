//! The uncertainty classes of eqs. (8)–(9), as [theory §2](crate::theory#2-uncertainty-classes) reads them.

use serde::{Deserialize, Serialize};

use crate::error::{Result, require_non_negative};

/// Which inequality an h-model satisfies, on `Δh = h(κ, κ̇) − h(κ_d, 0)` with stacked
/// (whole-arm) Euclidean norms, `e = κ − κ_d`.
///
/// The paper prints `‖h‖ ≤ η1‖κ‖` *and* `‖h‖ ≤ η2‖κ̇‖` (eqs. 8–9). Taken literally that
/// forbids any `h` that is non-zero at rest (gravity), and the error dynamics (12) only
/// need the bound on `Δh`; hence both classes apply to `Δh`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UncertaintyClass {
    /// `‖Δh‖ ≤ η1‖e‖` and `‖Δh‖ ≤ η2‖ė‖` at once: the paper's reading of (8)–(9).
    Both,
    /// `‖Δh‖ ≤ η1‖e‖ + η2‖ė‖`: a Lipschitz bound, what gravity plus viscous friction obeys.
    Sum,
}

/// The bound an h-model satisfies: a class and its constants `η1, η2 ≥ 0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawBound", into = "RawBound")]
pub struct UncertaintyBound {
    class: UncertaintyClass,
    eta1: f64,
    eta2: f64,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBound {
    class: UncertaintyClass,
    eta1: f64,
    eta2: f64,
}

impl UncertaintyBound {
    /// A bound of class `class` with constants `η1` (on `‖e‖`) and `η2` (on `‖ė‖`).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`](crate::Error::InvalidParameter) if either constant is
    /// negative or non-finite.
    pub fn new(class: UncertaintyClass, eta1: f64, eta2: f64) -> Result<Self> {
        require_non_negative("eta1", eta1)?;
        require_non_negative("eta2", eta2)?;
        Ok(UncertaintyBound { class, eta1, eta2 })
    }

    /// Class [`UncertaintyClass::Both`] with constants `η1, η2`.
    ///
    /// # Errors
    /// As [`UncertaintyBound::new`].
    pub fn both(eta1: f64, eta2: f64) -> Result<Self> {
        Self::new(UncertaintyClass::Both, eta1, eta2)
    }

    /// Class [`UncertaintyClass::Sum`] with constants `η1, η2`.
    ///
    /// # Errors
    /// As [`UncertaintyBound::new`].
    pub fn sum(eta1: f64, eta2: f64) -> Result<Self> {
        Self::new(UncertaintyClass::Sum, eta1, eta2)
    }

    /// `Δh ≡ 0`: the bound of the model without uncertainty.
    pub fn zero() -> Self {
        UncertaintyBound { class: UncertaintyClass::Both, eta1: 0.0, eta2: 0.0 }
    }

    /// The class.
    pub fn class(&self) -> UncertaintyClass {
        self.class
    }

    /// `η1`, the constant on `‖e‖` (eq. 8).
    pub fn eta1(&self) -> f64 {
        self.eta1
    }

    /// `η2`, the constant on `‖ė‖` (eq. 9).
    pub fn eta2(&self) -> f64 {
        self.eta2
    }

    /// The largest `‖Δh‖` the bound admits at error norms `‖e‖`, `‖ė‖`:
    /// `min(η1‖e‖, η2‖ė‖)` for `Both`, `η1‖e‖ + η2‖ė‖` for `Sum`.
    pub fn max_magnitude(&self, e_norm: f64, de_norm: f64) -> f64 {
        match self.class {
            UncertaintyClass::Both => (self.eta1 * e_norm).min(self.eta2 * de_norm),
            UncertaintyClass::Sum => self.eta1 * e_norm + self.eta2 * de_norm,
        }
    }

    /// The same bound expressed in class `Sum`. `Both` implies
    /// `‖Δh‖ ≤ min(a, b) ≤ (a + b)/2`, so `Both(η1, η2)` becomes `Sum(η1/2, η2/2)`.
    pub fn as_sum(&self) -> Self {
        match self.class {
            UncertaintyClass::Sum => *self,
            UncertaintyClass::Both => {
                UncertaintyBound { class: UncertaintyClass::Sum, eta1: 0.5 * self.eta1, eta2: 0.5 * self.eta2 }
            }
        }
    }

    /// The bound satisfied by the sum of two models satisfying `self` and `other`
    /// (triangle inequality): constants add within a class; a mixed pair is first brought
    /// to class `Sum` with [`UncertaintyBound::as_sum`]. A zero bound is neutral.
    pub fn plus(&self, other: &UncertaintyBound) -> Self {
        if self.is_zero() {
            return *other;
        }
        if other.is_zero() {
            return *self;
        }
        let (a, b) = if self.class == other.class { (*self, *other) } else { (self.as_sum(), other.as_sum()) };
        UncertaintyBound { class: a.class, eta1: a.eta1 + b.eta1, eta2: a.eta2 + b.eta2 }
    }

    /// `true` when the bound forces `Δh ≡ 0`.
    pub fn is_zero(&self) -> bool {
        match self.class {
            UncertaintyClass::Both => self.eta1 == 0.0 || self.eta2 == 0.0,
            UncertaintyClass::Sum => self.eta1 == 0.0 && self.eta2 == 0.0,
        }
    }
}

impl TryFrom<RawBound> for UncertaintyBound {
    type Error = crate::Error;
    fn try_from(raw: RawBound) -> Result<Self> {
        UncertaintyBound::new(raw.class, raw.eta1, raw.eta2)
    }
}

impl From<UncertaintyBound> for RawBound {
    fn from(b: UncertaintyBound) -> Self {
        RawBound { class: b.class, eta1: b.eta1, eta2: b.eta2 }
    }
}
