//! Criterion benchmark of one transport step (paper B §7; the paper reports ~15 µs in C).

use controllers::model::Joints;
use controllers::pinv::pinv;
use controllers::transport::{TransportController, TransportInput, TransportParams};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::SMatrix;
use std::hint::black_box;

fn bench_transport(c: &mut Criterion) {
    let p = TransportParams::default();
    let q0 = Joints::from(p.q0);
    // Level 2 active (force above threshold), level 1 inactive: the common case in §8.3.
    let active = TransportInput {
        dt: 0.02,
        q: q0,
        dq: Joints::from([0.01, -0.02, 0.03, 0.01, -0.01, 0.02, 0.01]),
        wrench: [3.0, -2.0, 0.5, 0.0, 0.0, 0.3],
        wrench_seq: None,
    };
    let idle = TransportInput {
        wrench: [0.1, 0.0, 0.0, 0.0, 0.0, 0.0],
        ..active
    };
    let mut ctl = TransportController::new(p);
    c.bench_function("transport_step_level2_active", |b| {
        b.iter(|| ctl.step(black_box(&active)))
    });
    let mut ctl = TransportController::new(p);
    c.bench_function("transport_step_idle", |b| {
        b.iter(|| ctl.step(black_box(&idle)))
    });
    // Levels 1 and 2 both fully active (roll and pitch past a 0.01° band): 2 + 2 rows.
    let mut tight = p;
    tight.roll.max_deviation = 0.01f64.to_radians();
    tight.pitch.max_deviation = 0.01f64.to_radians();
    let mut ctl = TransportController::new(tight);
    let probe = ctl.step(&active).diagnostics;
    assert!(probe.active1[0] && probe.active1[1] && probe.active2[0] && probe.active2[1]);
    c.bench_function("transport_step_levels_1_2_active", |b| {
        b.iter(|| ctl.step(black_box(&active)))
    });
    let m = SMatrix::<f64, 6, 7>::from_fn(|i, j| ((i * 7 + j) as f64 * 0.37).sin());
    c.bench_function("pinv_6x7", |b| b.iter(|| pinv(black_box(&m), 1e-3)));
    let n = SMatrix::<f64, 7, 7>::from_fn(|i, j| ((i * 7 + j) as f64 * 0.37).sin());
    c.bench_function("pinv_7x7", |b| b.iter(|| pinv(black_box(&n), 1e-3)));
    // Reference points for reading the figures on a loaded machine.
    c.bench_function("nalgebra_svd_7x7", |b| {
        b.iter(|| black_box(&n).svd(true, true))
    });
    c.bench_function("sawyer_kinematics", |b| {
        b.iter(|| controllers::model::sawyer::kinematics(black_box(&q0)))
    });
    let j = controllers::model::sawyer::jacobian_base(&q0);
    c.bench_function("pinv_sawyer_j_q0", |b| b.iter(|| pinv(black_box(&j), 1e-3)));
    c.bench_function("matmul_7x7", |b| b.iter(|| black_box(&n) * black_box(&n)));
}

criterion_group!(benches, bench_transport);
criterion_main!(benches);
