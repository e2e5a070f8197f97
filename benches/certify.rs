//! Certifying one plant/gain pair must take well under a millisecond (issue 3).
//! `cargo bench --bench certify -- certify/tight`.

use criterion::{Criterion, criterion_group, criterion_main};
use flexarm::prelude::*;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let arm = Arm::paper(2).expect("valid arm");
    let bound = UncertaintyBound::both(1.0, 0.3).expect("valid bound");
    let certifier = Certifier::with_bound(&arm, 20.0, 8.0, bound).expect("valid gains");
    let sum = certifier.rebound(UncertaintyBound::sum(1.0, 0.3).expect("valid bound"));
    let mut group = c.benchmark_group("certify");
    group.bench_function("tight", |b| b.iter(|| black_box(&certifier).tight().expect("eigen-solver")));
    group.bench_function("tight_sum", |b| b.iter(|| black_box(&sum).tight().expect("eigen-solver")));
    group.bench_function("corrected", |b| b.iter(|| black_box(&certifier).corrected()));
    group.bench_function("printed", |b| b.iter(|| black_box(&certifier).printed()));
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
