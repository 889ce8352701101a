//! Criterion benchmarks of the FCI 1 kHz path: RobotState and RobotCommand, v5 and v10.

use criterion::{Criterion, criterion_group, criterion_main};
use protocol::fci::{
    COMMAND_MAX_SIZE, RobotCommand, RobotMode, RobotState, STATE_MAX_SIZE, Version,
};
use std::hint::black_box;

fn sample_state() -> RobotState {
    let mut s = RobotState {
        message_id: 123_456,
        robot_mode: RobotMode::Move,
        control_command_success_rate: 0.99,
        o_ddp_o: [0.0, 0.0, -9.81],
        ..Default::default()
    };
    for (i, x) in s.q.iter_mut().enumerate() {
        *x = 0.1 * i as f64;
    }
    s.o_t_ee = [
        1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.3, 0.0, 0.5, 1.0,
    ];
    s
}

fn bench(c: &mut Criterion) {
    let state = sample_state();
    let cmd = RobotCommand::torques(123_456, [0.5, -0.5, 0.25, 1.0, 0.0, 0.1, -0.1]);
    for (v, name) in [(Version::V5, "v5"), (Version::V10, "v10")] {
        let bytes = state.to_vec(v).unwrap();
        c.bench_function(&format!("RobotState {name} decode"), |b| {
            b.iter(|| RobotState::decode(v, black_box(&bytes)).unwrap())
        });
        let mut reuse = RobotState::default();
        c.bench_function(&format!("RobotState {name} decode_into"), |b| {
            b.iter(|| reuse.decode_into(v, black_box(&bytes)).unwrap())
        });
        let mut buf = [0u8; STATE_MAX_SIZE];
        c.bench_function(&format!("RobotState {name} encode"), |b| {
            b.iter(|| black_box(&state).encode(v, &mut buf).unwrap())
        });
        let cbytes = cmd.to_vec(v).unwrap();
        c.bench_function(&format!("RobotCommand {name} decode"), |b| {
            b.iter(|| RobotCommand::decode(v, black_box(&cbytes)).unwrap())
        });
        let mut cbuf = [0u8; COMMAND_MAX_SIZE];
        c.bench_function(&format!("RobotCommand {name} encode"), |b| {
            b.iter(|| black_box(&cmd).encode_into(v, &mut cbuf).unwrap())
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
