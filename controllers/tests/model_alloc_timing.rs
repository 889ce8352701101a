//! The model functions allocate nothing and are deterministic (bit-identical on repeat); the
//! timing test also prints how long they take (figures, not asserted; meaningful with
//! `--release`).

use assert_no_alloc::{AllocDisabler, assert_no_alloc, reset_violation_count, violation_count};
use std::hint::black_box;
use std::time::Instant;

use controllers::model::panda::{Frame, Panda, Payload};
use controllers::model::{Joints, RigidBodyInertia, sawyer};

/// Counts (de)allocations made by the current thread inside `assert_no_alloc` regions.
#[global_allocator]
static GLOBAL: AllocDisabler = AllocDisabler;

fn q_c() -> Joints {
    Joints::from_column_slice(&[0.1, -0.5, 0.3, -2.0, 0.4, 1.8, -0.6])
}

fn payload() -> Payload {
    Payload {
        body: RigidBodyInertia::new(0.5, [0.0, 0.0, 0.02], [1e-3, 0.0, 0.0, 1e-3, 0.0, 1e-3]),
        frame: Frame::Tcp,
    }
}

#[test]
fn model_functions_do_not_allocate() {
    let mut p = Panda::new(true);
    let q = q_c();
    let dq = Joints::from_element(0.3);
    let ddq = Joints::from_element(-1.0);
    let qs = Joints::from_column_slice(&sawyer::NEUTRAL);
    // Warm up lazily initialised constants.
    let _ = sawyer::forward_kinematics(&qs);
    reset_violation_count();
    assert_no_alloc(|| {
        for frame in [Frame::Flange, Frame::Hand, Frame::Tcp] {
            black_box(p.pose(black_box(&q), frame));
            black_box(p.jacobian(&q, frame));
            black_box(p.jacobian_tool(&q, frame));
            black_box(p.pose_and_jacobian(&q, frame));
        }
        black_box(p.mass_matrix(&q));
        black_box(p.gravity(&q));
        black_box(p.coriolis(&q, &dq));
        black_box(p.rnea(&q, &dq, &ddq));
        black_box(p.forward_dynamics(&q, &dq, &ddq));
        black_box(Panda::friction(&dq));
        black_box(Panda::limits());
        p.set_payload(Some(payload()));
        black_box(p.mass_matrix(&q));
        p.set_payload(None);
        black_box(sawyer::forward_kinematics(black_box(&qs)));
        black_box(sawyer::jacobian_base(&qs));
        black_box(sawyer::jacobian_tool(&qs));
        black_box(sawyer::kinematics(&qs));
        black_box(sawyer::limits());
    });
    assert_eq!(violation_count(), 0, "model functions (de)allocated");
    // The counter works: a Vec does allocate.
    assert_no_alloc(|| drop(black_box(Vec::<u8>::with_capacity(16))));
    assert!(violation_count() > 0);
}

/// Runs `f` in 10 batches of `n` calls; returns the best batch's ns per call (the machine is
/// shared, so the minimum is the least noisy figure) and the last result.
fn time<T>(n: u32, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut last = f();
    let mut best = f64::INFINITY;
    for _ in 0..10 {
        let t0 = Instant::now();
        for _ in 0..n {
            last = black_box(f());
        }
        best = best.min(t0.elapsed().as_nanos() as f64 / f64::from(n));
    }
    (best, last)
}

#[test]
fn model_timing_figures_and_determinism() {
    let p = Panda::new(true);
    let q = q_c();
    let dq = Joints::from_element(0.3);
    let qs = Joints::from_column_slice(&sawyer::NEUTRAL);
    let n = 5_000;
    let (t_fkj, (t, j)) = time(n, || p.pose_and_jacobian(black_box(&q), Frame::Tcp));
    let (t_m, m) = time(n, || p.mass_matrix(black_box(&q)));
    let (t_g, g) = time(n, || p.gravity(black_box(&q)));
    let (t_c, c) = time(n, || p.coriolis(black_box(&q), black_box(&dq)));
    let (t_s, (ts, jb, jt)) = time(n, || sawyer::kinematics(black_box(&qs)));
    println!(
        "panda FK+J(tcp) {t_fkj:.0} ns, M(q) {t_m:.0} ns, g(q) {t_g:.0} ns, C(q,dq)dq {t_c:.0} ns; \
         sawyer FK+J_base+J_tool {t_s:.0} ns"
    );
    // Bit-identical results on every call.
    assert_eq!((t, j), p.pose_and_jacobian(&q, Frame::Tcp));
    assert_eq!(m, p.mass_matrix(&q));
    assert_eq!(g, p.gravity(&q));
    assert_eq!(c, p.coriolis(&q, &dq));
    assert_eq!((ts, jb, jt), sawyer::kinematics(&qs));
}
