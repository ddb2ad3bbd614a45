//! Dynamics Jacobians of the generated robots: the generated `step_derivatives` (fx, fu), the
//! generated `step`, and the native central finite differences, `cargo bench --bench derivatives`;
//! beside the first, the same function's portable build (`generated_step_derivatives_portable`),
//! which CPUs with AVX2 do not run (`build.rs`).
//!
//! State (shared with `codegen/hddp_codegen/bench_pinocchio.py`): `q_i = 0.3 sin(1.7 i)`,
//! `v_i = 0.5 cos(0.9 i)`, `u = g(q) + sin(2.3 i)`.

use criterion::{criterion_group, criterion_main, Criterion};
use hddp::dynamics::{self, DiscreteDynamics, SemiImplicitEuler};
use hddp::robots;
use nalgebra::DMatrix;
use std::hint::black_box;

fn bench_robot(c: &mut Criterion, name: &str) {
    let robot = robots::robot(name).unwrap();
    let model = robot.native_model().unwrap();
    let n = model.nv();
    let q: Vec<f64> = (0..n).map(|i| 0.3 * (i as f64 * 1.7).sin()).collect();
    let v = (0..n).map(|i| 0.5 * (i as f64 * 0.9).cos());
    let g = dynamics::gravity_torques(&model, &mut model.create_data(), &q).unwrap().clone();
    let u: Vec<f64> = (0..n).map(|i| g[i] + (i as f64 * 2.3).sin()).collect();
    let x: Vec<f64> = q.iter().copied().chain(v).collect();
    let (mut x_next, mut fx, mut fu) = (vec![0.0; 2 * n], DMatrix::zeros(2 * n, 2 * n), DMatrix::zeros(2 * n, n));

    let gen = robot.dynamics();
    let mut gws = gen.workspace().unwrap();
    let native = SemiImplicitEuler::new(model, robot.dt()).unwrap();
    let mut nws = native.workspace().unwrap();
    let mut group = c.benchmark_group(format!("{name}_derivatives"));
    group.bench_function("generated_step_derivatives", |b| {
        b.iter(|| gen.derivatives(&mut gws, black_box(&x), black_box(&u), &mut x_next, &mut fx, &mut fu).unwrap())
    });
    let symbol = format!("{name}_step_derivatives");
    let spec = robot.functions().into_iter().find(|f| f.symbol == symbol).unwrap();
    let mut portable = spec.portable_workspace().unwrap();
    group.bench_function("generated_step_derivatives_portable", |b| {
        b.iter(|| {
            spec.call(
                &mut portable,
                &[black_box(&x), black_box(&u)],
                &mut [&mut x_next, fx.as_mut_slice(), fu.as_mut_slice()],
            )
            .unwrap()
        })
    });
    group.bench_function("generated_step", |b| {
        b.iter(|| gen.step(&mut gws, black_box(&x), black_box(&u), &mut x_next).unwrap())
    });
    group.bench_function("native_fd_derivatives", |b| {
        b.iter(|| native.derivatives(&mut nws, black_box(&x), black_box(&u), &mut x_next, &mut fx, &mut fu).unwrap())
    });
    group.finish();
}

fn bench(c: &mut Criterion) {
    for name in ["coman", "panda"] {
        bench_robot(c, name);
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
