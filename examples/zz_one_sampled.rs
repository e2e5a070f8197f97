use flexarm::model::{UncertaintyBound, UncertaintyClass};
use flexarm::stability::{PlantCoefficients, SampledVerdict, certify_sampled};
fn main() {
    let pl = PlantCoefficients {
        inertia_density: 0.05,
        damping: 0.4,
        effective_stiffness: 1.7,
        input_gain: 1.0,
        length: 0.5,
    };
    let bound = UncertaintyBound::new(UncertaintyClass::ComponentSum, 0.15, 0.1).unwrap();
    match certify_sampled(&[pl], 20.0, 8.0, &bound, 1e-3, 0.02).unwrap() {
        SampledVerdict::Certified(c) => println!("{:e} {:e} {:e}", c.rate, c.gain, c.v_inf),
        other => println!("{other:?}"),
    }
}
