//! The integration tests, one binary with a module per topic (allocation.rs stays apart: it
//! installs a counting global allocator).

mod cli;
mod cli_robust;
mod common;
mod control;
mod design;
mod errors;
mod figures;
mod gain_map;
mod gains;
mod golden;
mod identify;
mod integrators;
mod kinematics;
mod model;
mod per_component;
mod platform;
mod review_attack;
mod scenario;
mod scenario_properties;
mod simulation;
mod stability_component;
mod stability_corrected;
mod stability_loop;
mod stability_lyapunov;
mod stability_printed;
mod stability_properties;
mod stability_robust;
mod stability_rules;
mod stability_sampled;
mod stability_tight;
mod sweeps;
