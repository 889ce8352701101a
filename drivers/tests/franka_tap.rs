//! The Franka client with a wire tap: the per-cycle path still allocates nothing, and the tap
//! holds every TCP message and UDP datagram, each decoding with the protocol codecs to what the
//! client saw and sent (v5 and v10).

use assert_no_alloc::{AllocDisabler, assert_no_alloc, reset_violation_count, violation_count};
use drivers::franka::{Client, ClientConfig, Emulator, EmulatorConfig, VersionChoice};
use drivers::tap::{DEFAULT_TAP_BYTES, TapDirection, TapTransport, wire_tap};
use protocol::fci::{ConnectRequest, RobotCommand, RobotState, Version};

/// Counts (de)allocations made by the current thread inside `assert_no_alloc` regions.
#[global_allocator]
static GLOBAL: AllocDisabler = AllocDisabler;

fn tapped_cycles(choice: VersionChoice, version: Version) {
    let emu = Emulator::start(EmulatorConfig {
        port: 0,
        ..EmulatorConfig::default()
    })
    .unwrap();
    let (tap, mut reader) = wire_tap("franka", DEFAULT_TAP_BYTES);
    let mut client = Client::connect_with_tap(
        &emu.addr.to_string(),
        ClientConfig {
            version: choice,
            ..ClientConfig::default()
        },
        Some(tap),
    )
    .unwrap();
    let mut ctl = client.start_torque_control().unwrap();
    let tau = [0.01, 0.0, 0.0, 0.0, 0.0, 0.0, -0.01];
    for _ in 0..50 {
        ctl.recv_state().unwrap();
        ctl.send_torques(&tau).unwrap();
    }
    let mut ids = Vec::with_capacity(300);
    // The counter works on this thread.
    reset_violation_count();
    assert_no_alloc(|| drop(std::hint::black_box(vec![1u8; 16])));
    assert!(violation_count() > 0, "the allocation counter is live");
    reset_violation_count();
    assert_no_alloc(|| {
        for _ in 0..300 {
            let id = ctl.recv_state().unwrap().message_id;
            ctl.send_torques(&tau).unwrap();
            ids.push(id);
        }
    });
    let allocations = violation_count();
    ctl.finish().unwrap();
    drop(client);
    assert_eq!(allocations, 0, "{version:?}: tapped cycles allocated");

    let mut frames = Vec::new();
    while let Some(f) = reader.pop() {
        frames.push(f);
    }
    assert_eq!(reader.dropped(), 0);
    assert!(reader.is_finished(), "the client's tap is gone with it");
    let of = |d: TapDirection, t: TapTransport| {
        frames
            .iter()
            .filter(move |f| f.direction == d && f.transport == t)
    };
    // TCP: the Connect request opens the session, to the robot's port.
    let first_tcp = of(TapDirection::Tx, TapTransport::Tcp).next().unwrap();
    let (_, connect) = ConnectRequest::decode_message(&first_tcp.bytes).unwrap();
    assert_eq!(connect.version, version.as_u16());
    assert_eq!(first_tcp.peer, Some(emu.addr));
    assert!(of(TapDirection::Rx, TapTransport::Tcp).count() >= 2);
    // UDP: every state the loop saw is a recorded datagram; every answer names a state.
    let states: Vec<RobotState> = of(TapDirection::Rx, TapTransport::Udp)
        .map(|f| RobotState::decode(version, &f.bytes).unwrap())
        .collect();
    let answered: Vec<u64> = of(TapDirection::Tx, TapTransport::Udp)
        .map(|f| RobotCommand::decode(version, &f.bytes).unwrap().message_id)
        .collect();
    for id in &ids {
        assert!(states.iter().any(|s| s.message_id == *id), "state {id}");
        assert!(answered.contains(id), "answer to {id}");
    }
    let mono: Vec<u64> = frames.iter().map(|f| f.mono_ns).collect();
    assert!(mono.windows(2).all(|w| w[0] <= w[1]));
}

#[test]
fn tapped_per_cycle_path_allocates_nothing_and_records_every_frame() {
    tapped_cycles(VersionChoice::V5, Version::V5);
    tapped_cycles(VersionChoice::V10, Version::V10);
}
