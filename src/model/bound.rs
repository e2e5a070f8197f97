//! The uncertainty classes of eqs. (8)–(9), as [theory §2](crate::theory#2-uncertainty-classes) reads them.

use serde::{Deserialize, Serialize};

use crate::error::{Result, require_non_negative};

/// Which inequality an h-model satisfies, on `Δh = h(κ, κ̇) − h(κ_d, 0)`, `e = κ − κ_d`:
/// with stacked (whole-arm) Euclidean norms (`Both`, `Sum`), or component by component
/// (`ComponentBoth`, `ComponentSum`, for models that act on each curvature component on
/// its own; coupling models such as gravity are stacked).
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
    /// `|Δh_k| ≤ η1|e_k|` and `|Δh_k| ≤ η2|ė_k|` for every component `k`. Implies
    /// [`UncertaintyClass::Both`] with the same constants.
    ComponentBoth,
    /// `|Δh_k| ≤ η1|e_k| + η2|ė_k|` for every component `k`: what an elastic nonlinearity
    /// plus viscous friction acting on each component obeys ([`SineViscous`](crate::model::SineViscous)).
    /// Implies [`UncertaintyClass::Sum`] with the same constants (triangle inequality).
    ComponentSum,
}

impl UncertaintyClass {
    /// `true` for the per-component classes.
    pub fn is_componentwise(self) -> bool {
        matches!(self, UncertaintyClass::ComponentBoth | UncertaintyClass::ComponentSum)
    }

    /// The class as scenario files and JSON spell it (`[uncertainty] class`).
    pub fn key(self) -> &'static str {
        match self {
            UncertaintyClass::Both => "both",
            UncertaintyClass::Sum => "sum",
            UncertaintyClass::ComponentBoth => "component-both",
            UncertaintyClass::ComponentSum => "component-sum",
        }
    }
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

    /// Class [`UncertaintyClass::ComponentBoth`] with constants `η1, η2`.
    ///
    /// # Errors
    /// As [`UncertaintyBound::new`].
    pub fn component_both(eta1: f64, eta2: f64) -> Result<Self> {
        Self::new(UncertaintyClass::ComponentBoth, eta1, eta2)
    }

    /// Class [`UncertaintyClass::ComponentSum`] with constants `η1, η2`.
    ///
    /// # Errors
    /// As [`UncertaintyBound::new`].
    pub fn component_sum(eta1: f64, eta2: f64) -> Result<Self> {
        Self::new(UncertaintyClass::ComponentSum, eta1, eta2)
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

    /// The largest `‖Δh‖` the stacked bound admits at error norms `‖e‖`, `‖ė‖`:
    /// `min(η1‖e‖, η2‖ė‖)` for `Both`, `η1‖e‖ + η2‖ė‖` for `Sum`. For a per-component
    /// class, that of its stacked implication ([`UncertaintyBound::stacked`]); the
    /// per-component limit is [`UncertaintyBound::component_max_magnitude`].
    pub fn max_magnitude(&self, e_norm: f64, de_norm: f64) -> f64 {
        match self.class {
            UncertaintyClass::Both | UncertaintyClass::ComponentBoth => (self.eta1 * e_norm).min(self.eta2 * de_norm),
            UncertaintyClass::Sum | UncertaintyClass::ComponentSum => self.eta1 * e_norm + self.eta2 * de_norm,
        }
    }

    /// For a per-component class, the largest `|Δh_k|` at `|e_k|`, `|ė_k|`:
    /// `min(η1|e_k|, η2|ė_k|)` or `η1|e_k| + η2|ė_k|`. For a stacked class the same formula
    /// bounds `‖Δh‖` (see [`UncertaintyBound::max_magnitude`]).
    pub fn component_max_magnitude(&self, e: f64, de: f64) -> f64 {
        self.max_magnitude(e.abs(), de.abs())
    }

    /// The stacked class this bound implies with the same constants: itself for `Both`
    /// and `Sum`; `ComponentBoth(η1, η2)` ⟹ `Both(η1, η2)` (`|Δh_k| ≤ η1|e_k|` for every
    /// `k` gives `‖Δh‖ ≤ η1‖e‖`); `ComponentSum(η1, η2)` ⟹ `Sum(η1, η2)`
    /// (`‖Δh‖ ≤ ‖η1|e| + η2|ė|‖ ≤ η1‖e‖ + η2‖ė‖`). A sound fallback for every check that only
    /// handles stacked classes.
    pub fn stacked(&self) -> Self {
        let class = match self.class {
            UncertaintyClass::Both | UncertaintyClass::ComponentBoth => UncertaintyClass::Both,
            UncertaintyClass::Sum | UncertaintyClass::ComponentSum => UncertaintyClass::Sum,
        };
        UncertaintyBound { class, ..*self }
    }

    /// The same bound expressed in a `Sum` class (stacked or per-component, as it was).
    /// `min(a, b) ≤ (a + b)/2`, so `Both(η1, η2)` becomes `Sum(η1/2, η2/2)` and
    /// `ComponentBoth(η1, η2)` becomes `ComponentSum(η1/2, η2/2)`.
    pub fn as_sum(&self) -> Self {
        let half = |class| UncertaintyBound { class, eta1: 0.5 * self.eta1, eta2: 0.5 * self.eta2 };
        match self.class {
            UncertaintyClass::Sum | UncertaintyClass::ComponentSum => *self,
            UncertaintyClass::Both => half(UncertaintyClass::Sum),
            UncertaintyClass::ComponentBoth => half(UncertaintyClass::ComponentSum),
        }
    }

    /// The bound satisfied by the sum of two models satisfying `self` and `other`
    /// (triangle inequality, per component or stacked): constants add within a class; a
    /// mixed pair is first brought to a `Sum` class with [`UncertaintyBound::as_sum`],
    /// stacked ([`UncertaintyBound::stacked`]) unless both are per-component. A zero bound
    /// is neutral.
    pub fn plus(&self, other: &UncertaintyBound) -> Self {
        if self.is_zero() {
            return *other;
        }
        if other.is_zero() {
            return *self;
        }
        let (a, b) = if self.class == other.class {
            (*self, *other)
        } else if self.class.is_componentwise() && other.class.is_componentwise() {
            (self.as_sum(), other.as_sum())
        } else {
            (self.stacked().as_sum(), other.stacked().as_sum())
        };
        UncertaintyBound { class: a.class, eta1: a.eta1 + b.eta1, eta2: a.eta2 + b.eta2 }
    }

    /// `true` when the bound forces `Δh ≡ 0`.
    pub fn is_zero(&self) -> bool {
        match self.class {
            UncertaintyClass::Both | UncertaintyClass::ComponentBoth => self.eta1 == 0.0 || self.eta2 == 0.0,
            UncertaintyClass::Sum | UncertaintyClass::ComponentSum => self.eta1 == 0.0 && self.eta2 == 0.0,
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
