//! Criterion benches of the dynamics algorithms on the 6-DOF arm of thesis Tab. 3.4, over a ring of
//! varied states (so branch predictors and caches see realistic inputs).

use criterion::{criterion_group, criterion_main, Criterion};
use modrob::dynamics::{self, examples, DynModel};
use modrob::interval::Interval;
use modrob::model::MAX_DOF;
use std::hint::black_box;

const STATES: usize = examples::BENCH_STATES;

fn bench(c: &mut Criterion) {
    let mut model = examples::tab34();
    for l in model.links.iter_mut() {
        l.elastic = Some(protocol::Elasticity { stiffness: 5000.0, link_damping: 1.0 });
    }
    let dm = DynModel::new(&model);
    let n = dm.dof();
    let st = examples::bench_states(n);
    let mut k = 0usize;
    let mut next = || {
        k = (k + 1) % STATES;
        &st[k]
    };
    let mut t = [0.0; MAX_DOF];
    let mut ti = [Interval::point(0.0); MAX_DOF];
    let mut m = dynamics::joint_matrix();
    c.bench_function("nea", |b| {
        b.iter(|| {
            let s = next();
            dynamics::nea(&dm, &s[0][..n], &s[1][..n], &s[3][..n], &mut t);
            black_box(&t);
        })
    });
    c.bench_function("nea_star", |b| {
        b.iter(|| {
            let s = next();
            dynamics::nea_star(&dm, &s[0][..n], &s[1][..n], &s[2][..n], &s[3][..n], &mut t);
            black_box(&t);
        })
    });
    c.bench_function("mass_matrix", |b| {
        b.iter(|| {
            let s = next();
            dynamics::mass_matrix(&dm, &s[0][..n], &mut m);
            black_box(&m);
        })
    });
    c.bench_function("coriolis_matrix", |b| {
        b.iter(|| {
            let s = next();
            dynamics::coriolis_matrix(&dm, &s[0][..n], &s[1][..n], &mut m);
            black_box(&m);
        })
    });
    c.bench_function("forward_dynamics", |b| {
        b.iter(|| {
            let s = next();
            dynamics::forward_dynamics(&dm, &s[0][..n], &s[1][..n], &s[3][..n], &mut t).unwrap();
            black_box(&t);
        })
    });
    c.bench_function("ianea_star", |b| {
        b.iter(|| {
            let s = next();
            dynamics::ianea_star(&dm, &s[0][..n], &s[1][..n], &s[2][..n], &s[3][..n], &mut ti).unwrap();
            black_box(&ti);
        })
    });
    c.bench_function("ejnea", |b| {
        b.iter(|| {
            let s = next();
            dynamics::ejnea(&dm, &s[0][..n], &s[1][..n], &s[3][..n], &s[4][..n], &s[5][..n], &mut t);
            black_box(&t);
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
