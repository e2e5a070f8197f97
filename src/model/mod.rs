//! The plant: segment parameters (eqs. 2, 4, 5), the arm of `N` segments and its state
//! layout, and the uncertain nonlinear h-terms with the bounds they satisfy (eqs. 8–9).

mod arm;
mod bound;
mod h;
mod parameter_box;
mod segment;

pub use arm::{Arm, ArmState};
pub use bound::{UncertaintyBound, UncertaintyClass};
pub use h::{Componentwise, Gravity, HModel, HSum, NoH, RandomAdmissible, SineViscous};
pub(crate) use h::{SIN_BLOCK, sin_block, sin_each};
pub use parameter_box::{PARAMETER_NAMES, ParameterBox, SegmentBox, params_array, params_from_array};
pub use segment::{Segment, SegmentParams};

pub(crate) use arm::flatten_finite;
