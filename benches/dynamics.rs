//! Native rigid-body algorithms on the CoMan upper body (11 DoF): `cargo bench --bench dynamics`.

use criterion::{criterion_group, criterion_main, Criterion};
use hddp::dynamics::{self, DiscreteDynamics, SemiImplicitEuler};
use hddp::{LoadOptions, Model};
use nalgebra::DMatrix;
use std::hint::black_box;

fn coman() -> Model {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/models/coman.urdf");
    Model::from_urdf_file(path, &LoadOptions::default()).expect("models/coman.urdf")
}

fn state(n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let q = (0..n).map(|i| 0.3 * (i as f64 * 1.7).sin()).collect();
    let v = (0..n).map(|i| 0.5 * (i as f64 * 0.9).cos()).collect();
    let tau = (0..n).map(|i| (i as f64 * 2.3).sin()).collect();
    (q, v, tau)
}

fn bench(c: &mut Criterion) {
    let model = coman();
    let mut data = model.create_data();
    let (q, v, tau) = state(model.nv());
    let wrist = model.frame_id("l_wrist").unwrap();
    let mut g = c.benchmark_group("coman");
    g.bench_function("rnea", |b| b.iter(|| dynamics::rnea(&model, &mut data, black_box(&q), &v, &tau).map(|t| t[0])));
    g.bench_function("aba", |b| b.iter(|| dynamics::aba(&model, &mut data, black_box(&q), &v, &tau).map(|t| t[0])));
    g.bench_function("crba", |b| b.iter(|| dynamics::crba(&model, &mut data, black_box(&q)).map(|m| m[(0, 0)])));
    g.bench_function("frame_jacobian", |b| {
        b.iter(|| dynamics::frame_jacobian(&model, &mut data, black_box(&q), wrist).map(|j| j[(0, 0)]))
    });
    let euler = SemiImplicitEuler::new(model.clone(), 0.005).unwrap();
    let mut ws = euler.workspace().unwrap();
    let x: Vec<f64> = q.iter().chain(&v).copied().collect();
    let mut x_next = vec![0.0; x.len()];
    let (mut fx, mut fu) = (DMatrix::zeros(22, 22), DMatrix::zeros(22, 11));
    g.bench_function("euler_step", |b| b.iter(|| euler.step(&mut ws, black_box(&x), &tau, &mut x_next)));
    g.bench_function("euler_derivatives_fd", |b| {
        b.iter(|| euler.derivatives(&mut ws, black_box(&x), &tau, &mut x_next, &mut fx, &mut fu))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
