//! The plant: segment parameters (eqs. 2, 4, 5), the arm of `N` segments and its state
//! layout, and the uncertain nonlinear h-terms with the bounds they satisfy (eqs. 8–9).

mod arm;
mod bound;
mod h;
mod segment;

pub use arm::{Arm, ArmState};
pub use bound::{UncertaintyBound, UncertaintyClass};
pub use h::{Gravity, HModel, HSum, NoH, RandomAdmissible, SineViscous};
pub use segment::{Segment, SegmentParams};

pub(crate) use arm::flatten_finite;
