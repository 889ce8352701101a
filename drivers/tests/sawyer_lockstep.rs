//! The Sawyer UDP loop in virtual time: the robot side ([`SawyerCore`]) and the bridge's side
//! ([`SawyerSession`]) over two seeded [`VirtualLink`]s on one [`VirtualTime`], through the real
//! codec. The figures that `sawyer_loop.rs` checks over localhost sockets with margins for a
//! loaded host are exact here: each expectation is derived, in its comment, from the core's
//! publish grid (`next += 1e9 / rate` ns from its start), its 1 kHz physics tick, the command
//! timeout and the session's `stale_after`. No sockets, no sleeps, no wall clock.

use std::sync::Arc;

use drivers::clock::{Clock, VirtualTime};
use drivers::link::{LinkModel, VirtualLink};
use drivers::sawyer::{
    JointSample, LagArm, LagArmParams, NEUTRAL_POSE, Received, SawyerClientConfig, SawyerCore,
    SawyerCoreConfig, SawyerEvent, SawyerSession,
};
use protocol::sawyer::{
    self, Datagram, EnableRequest, JointCommand, Mode, SetCommandTimeout, SetPublishRate,
    Timestamp, datagram::Body,
};

const MS: u64 = 1_000_000;
/// Virtual time at which the robot is created (any value; the figures are relative to it).
const T0: u64 = 1_000 * MS;
/// One-way latency of every wire, without jitter (our choice): arrival = send + `LATENCY`.
const LATENCY: u64 = 100_000;
/// The robot's physics step, where it also checks the command timeout: the emulator's
/// `physics_rate_hz` default, 1 kHz (Intera's motor loop).
const TICK: u64 = MS;
/// Iterations at one instant after which the rig reports that time no longer advances.
const STUCK_AFTER: u32 = 10_000;

/// The client's default staleness threshold (`SawyerClientConfig::stale_after`, 50 ms).
fn stale_after_ns() -> u64 {
    let addr = "127.0.0.1:1".parse().unwrap_or_else(|_| unreachable!());
    SawyerClientConfig::new(addr).stale_after.as_nanos() as u64
}

fn clean() -> LinkModel {
    LinkModel {
        latency_ns: LATENCY,
        jitter_ns: 0,
        ..LinkModel::default()
    }
}

fn velocity(joint: usize, v: f64) -> Body {
    let mut q = [0.0; 7];
    q[joint] = v;
    Body::JointCommand(JointCommand::for_arm(Mode::Velocity, q))
}

/// One robot, one bridge, the wires between them, one clock.
struct Rig {
    time: Arc<VirtualTime>,
    clock: Clock,
    robot: SawyerCore,
    to_robot: VirtualLink,
    to_bridge: VirtualLink,
    /// Robot → bridge for datagrams published while `lossy_until` has not passed.
    lossy: Option<(VirtualLink, u64)>,
    /// A slower path (+2 ms) for the JointStates whose index is in `hold_back`.
    slow: VirtualLink,
    hold_back: Vec<u64>,
    session: SawyerSession,
    next_tick: u64,
    /// Whether the robot has heard from the bridge: the emulator publishes to the last sender,
    /// and before the first datagram its publications go nowhere.
    peer: bool,
    /// JointStates that left the robot: (time, sequence).
    published: Vec<(u64, u64)>,
    /// JointStates the session accepted.
    joints: Vec<JointSample>,
    events: Vec<(u64, SawyerEvent)>,
    out: Vec<Datagram>,
}

impl Rig {
    fn new(config: SawyerCoreConfig) -> Self {
        Self::with_physics(config, LagArmParams::default())
    }

    fn with_physics(config: SawyerCoreConfig, arm: LagArmParams) -> Self {
        let time = VirtualTime::new(T0, 0);
        let clock = Clock::virtual_clock(Arc::clone(&time));
        Self {
            robot: SawyerCore::new(&config, Box::new(LagArm::new(arm)), T0),
            to_robot: VirtualLink::new(clean(), 1),
            to_bridge: VirtualLink::new(clean(), 2),
            lossy: None,
            slow: VirtualLink::new(
                LinkModel {
                    latency_ns: LATENCY + 2 * MS,
                    ..clean()
                },
                3,
            ),
            hold_back: Vec::new(),
            session: SawyerSession::new(stale_after_ns()),
            next_tick: T0,
            peer: false,
            published: Vec::new(),
            joints: Vec::new(),
            events: Vec::new(),
            out: Vec::new(),
            time,
            clock,
        }
    }

    fn now(&self) -> u64 {
        self.clock.now_ns()
    }

    fn stamp(&self) -> Timestamp {
        Timestamp {
            monotonic_ns: self.now(),
            wall_clock_ns: 0,
        }
    }

    /// The bridge sends `body` now.
    fn send(&mut self, body: Body) {
        let d = self.session.datagram(self.stamp(), body);
        let bytes = sawyer::encode_datagram_to_vec(&d).expect("encodes");
        self.to_robot.send(self.now(), &bytes);
    }

    /// Raw bytes to the bridge now, on the clean wire.
    fn inject(&mut self, bytes: &[u8]) {
        self.to_bridge.send(self.now(), bytes);
    }

    /// Handles every event up to and including `t_end`, then sets the clock to `t_end`.
    fn run_until(&mut self, t_end: u64) {
        let mut same = 0u32;
        loop {
            let now = self.now();
            let mut next = self.next_tick.min(self.robot.poll_timeout());
            let links = [
                self.to_robot.poll_timeout(),
                self.to_bridge.poll_timeout(),
                self.slow.poll_timeout(),
                self.lossy.as_ref().and_then(|(l, _)| l.poll_timeout()),
                self.session.poll_timeout(),
            ];
            for t in links.into_iter().flatten() {
                next = next.min(t);
            }
            let next = next.max(now);
            if next > t_end {
                self.time.advance_to(t_end);
                return;
            }
            same = if next == now { same + 1 } else { 0 };
            assert!(same < STUCK_AFTER, "time does not advance at {}", next - T0);
            self.time.advance_to(next);
            self.step(next);
        }
    }

    /// Everything due at `now`, in the harness's order: wires into the robot; the robot's tick
    /// and publications; wires into the bridge; the session's timeout.
    fn step(&mut self, now: u64) {
        while let Some(b) = self.to_robot.poll_recv(now) {
            let d = sawyer::decode_datagram(&b).expect("the bridge sends valid datagrams");
            self.robot.handle(now, d);
            self.peer = true;
        }
        let tick = now >= self.next_tick;
        if tick {
            self.next_tick += TICK;
        }
        if tick || now >= self.robot.poll_timeout() {
            self.out.clear();
            let stamp = self.stamp();
            self.robot.poll(now, stamp, &mut self.out);
            for d in std::mem::take(&mut self.out) {
                if !self.peer {
                    continue;
                }
                let bytes = sawyer::encode_datagram_to_vec(&d).expect("encodes");
                let is_joint = matches!(d.body, Some(Body::JointState(_)));
                if is_joint {
                    self.published.push((now, d.sequence));
                }
                let index = self.published.len() as u64;
                match &mut self.lossy {
                    _ if is_joint && self.hold_back.contains(&index) => self.slow.send(now, &bytes),
                    Some((link, until)) if now < *until => link.send(now, &bytes),
                    _ => self.to_bridge.send(now, &bytes),
                }
            }
        }
        let mut arrived = Vec::new();
        while let Some(b) = self.to_bridge.poll_recv(now) {
            arrived.push(b);
        }
        if let Some((link, _)) = &mut self.lossy {
            while let Some(b) = link.poll_recv(now) {
                arrived.push(b);
            }
        }
        while let Some(b) = self.slow.poll_recv(now) {
            arrived.push(b);
        }
        for b in arrived {
            if let Received::JointState(j) = self.session.handle_datagram(now, &b) {
                self.joints.push(j);
            }
        }
        self.session.handle_timeout(now);
        while let Some(e) = self.session.poll_event() {
            self.events.push((now, e));
        }
    }

    /// JointStates that left the robot in `[from, to)`.
    fn published_in(&self, from: u64, to: u64) -> usize {
        self.published
            .iter()
            .filter(|(t, _)| (from..to).contains(t))
            .count()
    }

    /// JointStates the session accepted that the robot sent in `[from, to)`.
    fn received_in(&self, from: u64, to: u64) -> Vec<JointSample> {
        self.joints
            .iter()
            .filter(|s| (from..to).contains(&s.sent_mono_ns))
            .copied()
            .collect()
    }
}

#[test]
fn publish_rate_100_then_800_hz_exact_counts() {
    let mut rig = Rig::new(SawyerCoreConfig::default());
    // Connect (`SawyerClient::connect`): the command timeout; the robot learns its peer.
    rig.send(Body::SetCommandTimeout(SetCommandTimeout {
        timeout_s: 0.2,
    }));
    // 100 Hz: the grid is T0 + k·10 ms (the first publication is due at creation). A 500 ms
    // window [T0 + 50 ms, T0 + 550 ms) holds k = 5..=54: 50 JointStates, 100.0 Hz.
    let (w0, w1) = (T0 + 50 * MS, T0 + 550 * MS);
    rig.run_until(T0 + 555 * MS);
    assert_eq!(rig.published_in(w0, w1), 50);
    assert_eq!(rig.received_in(w0, w1).len(), 50);

    // SetPublishRate(800) sent at 555 ms arrives at 555.1 ms. The slot already scheduled on the
    // old grid (560 ms) is kept; from it the period is 1e9 / 800 = 1_250_000 ns.
    rig.send(Body::SetPublishRate(SetPublishRate { rate_hz: 800 }));
    rig.run_until(T0 + 1110 * MS);
    assert_eq!(rig.robot.publish_rate_hz(), 800);
    let after: Vec<u64> = rig
        .published
        .iter()
        .map(|(t, _)| t - T0)
        .filter(|t| *t > 555 * MS)
        .take(3)
        .collect();
    assert_eq!(after, vec![560 * MS, 561_250_000, 562_500_000]);
    // [T0 + 610 ms, T0 + 1110 ms) on the grid 560 ms + k·1.25 ms: k = 40..=439, 400
    // JointStates, 800.0 Hz; every interval is the period, at the robot and at the bridge.
    let (w0, w1) = (T0 + 610 * MS, T0 + 1110 * MS);
    assert_eq!(rig.published_in(w0, w1), 400);
    let window = rig.received_in(w0, w1);
    assert_eq!(window.len(), 400);
    assert!(window.windows(2).all(|w| {
        w[1].sent_mono_ns - w[0].sent_mono_ns == 1_250_000
            && w[1].mono_ns - w[0].mono_ns == 1_250_000
    }));
    assert!(window.iter().all(|s| s.mono_ns - s.sent_mono_ns == LATENCY));

    // Left the robot: 100 Hz slots 10..=560 ms (56; the one at T0 went nowhere, no peer yet),
    // then 800 Hz slots 561.25..=1110 ms (440). All arrived but the one sent at 1110 ms, still
    // on the wire.
    assert_eq!(rig.published.len(), 56 + 440);
    assert_eq!(rig.robot.stats().joint_states, 1 + 56 + 440);
    let stats = rig.session.stats();
    assert_eq!(stats.joint_states, 56 + 440 - 1);
    assert_eq!(
        (
            stats.lost,
            stats.duplicates_or_reordered,
            stats.robot_restarts
        ),
        (0, 0, 0)
    );
    assert_eq!(rig.session.latest().map(|s| s.position), Some(NEUTRAL_POSE));
}

#[test]
fn velocity_step_at_800_hz_is_the_lag_exactly() {
    // 10 Hz bandwidth, as the socket test: tau = 1 / (2π · 10) s.
    let bandwidth = 10.0;
    let mut rig = Rig::with_physics(
        SawyerCoreConfig::default(),
        LagArmParams {
            bandwidth_hz: bandwidth,
            ..LagArmParams::default()
        },
    );
    rig.send(Body::SetCommandTimeout(SetCommandTimeout {
        timeout_s: 1.0,
    }));
    rig.send(Body::SetPublishRate(SetPublishRate { rate_hz: 800 }));
    rig.send(Body::Enable(EnableRequest {}));
    rig.run_until(T0 + 100 * MS + 300_000);
    assert!(rig.robot.status().enabled);
    let v = 0.5;
    rig.send(velocity(0, v));
    let t_cmd = T0 + 100 * MS + 300_000 + LATENCY;
    rig.run_until(t_cmd + 300 * MS + LATENCY);
    assert_eq!(rig.robot.last_command_ns(), Some(t_cmd));
    // The command takes effect on arrival and the lag is exact for any step, so the sample
    // published at t reports v·(1 − e^{−(t − t_cmd)/tau}) up to rounding (1e-12: our bound).
    let samples: Vec<_> = rig
        .joints
        .iter()
        .filter(|s| s.sent_mono_ns > t_cmd)
        .collect();
    // 300 ms at 1.25 ms per JointState: exactly 240 samples in (t_cmd, t_cmd + 300 ms].
    assert_eq!(samples.len(), 240);
    for s in &samples {
        let t = (s.sent_mono_ns - t_cmd) as f64 * 1e-9;
        let model = v * (1.0 - (-std::f64::consts::TAU * bandwidth * t).exp());
        assert!(
            (s.velocity[0] - model).abs() < 1e-12,
            "t={t}: {} vs {model}",
            s.velocity[0]
        );
        assert!(s.velocity[1..].iter().all(|&x| x == 0.0));
    }
}

#[test]
fn command_timeout_holds_on_the_first_tick_after_it() {
    let mut rig = Rig::new(SawyerCoreConfig::default());
    assert_eq!(rig.robot.command_timeout_s(), 0.2);
    rig.send(Body::Enable(EnableRequest {}));
    // Velocity commands every 10 ms for 150 ms (k = 0..=14), the first sent at T0 + 100.3 ms.
    let first = T0 + 100 * MS + 300_000;
    for k in 0..15 {
        rig.run_until(first + k * 10 * MS);
        rig.send(velocity(1, 0.4));
    }
    // The last one left at 240.3 ms and was applied on arrival, at 240.4 ms.
    let last_command = first + 140 * MS + LATENCY;
    // Silence longer than 0.2 s is seen by the first physics step after last + 0.2 s
    // (440.4 ms): the 1 kHz tick at T0 + 441 ms. Nothing else steps the robot meanwhile:
    // its publications (100 Hz) and RobotStates lie on the same millisecond grid.
    let fired = T0 + 441 * MS;
    rig.run_until(fired - 1);
    assert_eq!(rig.robot.last_command_ns(), Some(last_command));
    assert!(!rig.robot.holding());
    assert_eq!(rig.robot.stats().timeouts, 0);
    rig.run_until(fired);
    assert!(rig.robot.holding());
    assert_eq!(rig.robot.stats().timeouts, 1);
    assert_eq!(rig.robot.last_timeout_ns(), Some(fired));
    assert_eq!(fired - last_command, 200 * MS + (MS - 400_000));
    // Until then it kept the last velocity: the 15 JointStates of (290.4 ms, 441 ms), i.e.
    // 300..=440 ms, report 0.4 rad/s (the 30 Hz lag's residual after 0.19 s is ~1e-16; 1e-12
    // is our bound).
    let during = rig.received_in(last_command + 50 * MS, fired);
    assert_eq!(during.len(), 15);
    assert!(during.iter().all(|s| (s.velocity[1] - 0.4).abs() < 1e-12));
    // Then it holds the angles it had (the socket test's physics bounds).
    let at_timeout = rig.robot.measure();
    rig.run_until(fired + 400 * MS);
    let later = rig.robot.measure();
    assert!(later.velocity[1].abs() < 1e-3, "{}", later.velocity[1]);
    assert!((later.position[1] - at_timeout.position[1]).abs() < 0.01);
    assert!(rig.robot.status().enabled, "a timeout does not disable");
    assert_eq!(rig.robot.stats().timeouts, 1);
    // The robot clamps the timeout to at most 1 s.
    rig.send(Body::SetCommandTimeout(SetCommandTimeout {
        timeout_s: 5.0,
    }));
    rig.run_until(fired + 401 * MS);
    assert_eq!(rig.robot.command_timeout_s(), 1.0);
}

#[test]
fn a_silence_of_exactly_the_timeout_does_not_hold() {
    // Intera: the robot holds when no command came for *longer* than the timeout. For every
    // timeout 0.01..=1.00 s: a step exactly one timeout after the command keeps velocity mode,
    // one nanosecond later it holds.
    for k in 1..=100u64 {
        let timeout_s = k as f64 / 100.0;
        let timeout_ns = k * 10 * MS;
        let config = SawyerCoreConfig {
            command_timeout_s: timeout_s,
            start_enabled: true,
            ..SawyerCoreConfig::default()
        };
        let mut robot =
            SawyerCore::new(&config, Box::new(LagArm::new(LagArmParams::default())), T0);
        let mut session = SawyerSession::new(stale_after_ns());
        let stamp = Timestamp {
            monotonic_ns: T0,
            wall_clock_ns: 0,
        };
        robot.handle(T0, session.datagram(stamp, velocity(0, 0.1)));
        let mut out = Vec::new();
        robot.poll(T0 + timeout_ns, stamp, &mut out);
        assert!(
            !robot.holding(),
            "timeout {timeout_s} s: held at exactly the timeout"
        );
        robot.poll(T0 + timeout_ns + 1, stamp, &mut out);
        assert!(robot.holding(), "timeout {timeout_s} s: no hold after it");
        assert_eq!(robot.last_timeout_ns(), Some(T0 + timeout_ns + 1));
    }
}

#[test]
fn a_stalled_robot_goes_stale_and_resumes_exactly() {
    let mut rig = Rig::new(SawyerCoreConfig {
        publish_rate_hz: 500,
        ..SawyerCoreConfig::default()
    });
    rig.send(Body::SetCommandTimeout(SetCommandTimeout {
        timeout_s: 0.2,
    }));
    // The robot PC stalls for 300 ms from T0 + 200.5 ms (off the 2 ms grid).
    let pause = T0 + 200 * MS + 500_000;
    rig.run_until(pause);
    rig.events.clear();
    rig.robot.pause_publishing(pause + 300 * MS);
    rig.run_until(T0 + 600 * MS);
    // The last JointState before the stall left at 200 ms and arrived at 200.1 ms: stale
    // exactly `stale_after` (50 ms) later. The first one after it is the first grid slot at
    // or after the stall's end (500.5 ms): 502 ms, arriving at 502.1 ms.
    let stale_at = T0 + 200 * MS + LATENCY + stale_after_ns();
    assert_eq!(
        rig.events,
        vec![
            (stale_at, SawyerEvent::JointStateStale { age_ms: 50 }),
            (T0 + 502 * MS + LATENCY, SawyerEvent::JointStateResumed),
        ]
    );
    let stats = rig.session.stats();
    assert_eq!(stats.stale, 1);
    // The 150 slots 202..=500 ms were not published at all, so no sequence number was
    // skipped: nothing counts as lost.
    assert_eq!(rig.published_in(pause, pause + 300 * MS), 0);
    assert_eq!(stats.lost, 0);
    assert_eq!(rig.published_in(T0 + 502 * MS, T0 + 600 * MS), 49);
}

#[test]
fn sequence_gate_counts_exactly_what_the_wire_did() {
    // Phase 1, 800 Hz: from 100 ms to 600 ms the robot's datagrams cross a seeded lossy wire
    // (10 % lost, 5 % duplicated, same latency, so nothing overtakes); then the clean one, so
    // every loss is followed by a delivered datagram that reveals its gap.
    let mut rig = Rig::new(SawyerCoreConfig {
        publish_rate_hz: 800,
        ..SawyerCoreConfig::default()
    });
    rig.send(Body::SetCommandTimeout(SetCommandTimeout {
        timeout_s: 0.2,
    }));
    rig.run_until(T0 + 100 * MS);
    let model = LinkModel {
        loss: 0.1,
        duplicate: 0.05,
        ..clean()
    };
    rig.lossy = Some((VirtualLink::new(model, 11), T0 + 600 * MS));
    rig.run_until(T0 + 700 * MS);
    let wire = rig
        .lossy
        .as_ref()
        .map(|(l, _)| l.stats())
        .unwrap_or_default();
    assert!(wire.lost > 0 && wire.duplicated > 0, "{wire:?}");
    let stats = rig.session.stats();
    // Each lost datagram is one missing sequence number; each duplicate arrives right behind
    // its original, is old, and the next datagram clears the gate's run of old ones.
    assert_eq!(stats.lost, wire.lost);
    assert_eq!(stats.duplicates_or_reordered, wire.duplicated);
    assert_eq!(stats.robot_restarts, 0);
    // What the session used: everything the robot sent to it, less the lost, less the one
    // JointState sent at 700 ms (still on the wire).
    let sent = rig.robot.stats().joint_states + rig.robot.stats().robot_states - 2;
    assert_eq!(
        stats.joint_states + stats.robot_states,
        sent - wire.lost - 1,
        "{stats:?}"
    );

    // Phase 2, RobotStates only at start-up (0.1 Hz): the 100th, 200th and 300th JointState
    // take a path 2 ms slower. The next JointState (1.25 ms later) overtakes each, the one
    // after (2.5 ms) does not: each opens a one-datagram gap, then arrives old; never three old
    // in a row, so no restart is inferred. Four malformed datagrams are counted and skipped.
    let mut rig = Rig::new(SawyerCoreConfig {
        publish_rate_hz: 800,
        robot_state_rate_hz: 0.1,
        ..SawyerCoreConfig::default()
    });
    rig.hold_back = vec![100, 200, 300];
    rig.send(Body::SetCommandTimeout(SetCommandTimeout {
        timeout_s: 0.2,
    }));
    rig.run_until(T0 + 50 * MS);
    for _ in 0..4 {
        rig.inject(&[0xFF; 8]);
    }
    rig.run_until(T0 + 500 * MS + LATENCY);
    let stats = rig.session.stats();
    assert_eq!(stats.malformed, 4);
    assert_eq!(stats.lost, 3);
    assert_eq!(stats.duplicates_or_reordered, 3);
    assert_eq!(stats.robot_restarts, 0);
    // 800 Hz slots 1.25..=500 ms: 400 JointStates sent, all arrived, 3 of them too late.
    assert_eq!(rig.published.len(), 400);
    assert_eq!(stats.joint_states, 400 - 3);
    assert_eq!(stats.robot_states, 1);
}

/// A robot at 800 Hz whose process dies after its JointState of 195 ms (on the 1.25 ms grid)
/// and is replaced at 230 ms by a new one numbering from 1 (100 Hz, the default).
fn restarted_robot(peer_known: bool) -> Rig {
    let mut rig = Rig::new(SawyerCoreConfig {
        publish_rate_hz: 800,
        ..SawyerCoreConfig::default()
    });
    rig.send(Body::SetCommandTimeout(SetCommandTimeout {
        timeout_s: 0.2,
    }));
    rig.run_until(T0 + 195 * MS + 500_000);
    rig.robot.pause_publishing(u64::MAX);
    rig.run_until(T0 + 230 * MS);
    let before = rig.session.stats();
    // 800 Hz slots 1.25..=195 ms: 156 JointStates. The old robot's last sequence number is
    // 160: the two datagrams of T0 that went nowhere, its RobotStates of 1 ms (answering the
    // connect) and 101 ms, and the 156 JointStates.
    assert_eq!(before.joint_states, 156);
    assert_eq!(before.robot_states, 2);
    assert_eq!(rig.joints.last().map(|s| s.sequence), Some(160));
    rig.robot = SawyerCore::new(
        &SawyerCoreConfig::default(),
        Box::new(LagArm::new(LagArmParams::default())),
        T0 + 230 * MS,
    );
    rig.peer = peer_known;
    rig
}

#[test]
fn a_restarted_robot_is_seen_at_its_first_datagram() {
    // The new robot's first datagram (a JointState, sequence 1) reaches the bridge at
    // 230.1 ms: sequence 1 is a restart at once, nothing is dropped as old, and no stale
    // event (35.1 ms since the last JointState < 50 ms).
    let mut rig = restarted_robot(true);
    rig.run_until(T0 + 380 * MS + LATENCY);
    let stats = rig.session.stats();
    assert_eq!(stats.robot_restarts, 1);
    assert_eq!(stats.duplicates_or_reordered, 0);
    assert_eq!(stats.lost, 0);
    assert_eq!(stats.stale, 0);
    // 100 Hz from 230 ms: 16 JointStates at 230..=380 ms and RobotStates at 230 and 330 ms,
    // so the last JointState is sequence 18.
    assert_eq!(stats.joint_states, 156 + 16);
    assert_eq!(rig.joints.last().map(|s| s.sequence), Some(18));
}

#[test]
fn a_restarted_robot_that_lost_its_first_datagrams_takes_three() {
    // As the emulator after a restart: nothing leaves until the bridge's next request (sent
    // at 230 ms, as `robot_restart_is_seen_and_states_continue` does). Sequences 1 and 2
    // (230 ms) go nowhere; the RobotState answering the request (next tick, 231 ms, seq 3) and
    // the JointState of 240 ms (seq 4) are older than 160 and dropped; the JointState of
    // 250 ms (seq 5) is the third old one in a row: the sender restarted.
    let mut rig = restarted_robot(false);
    rig.send(Body::SetPublishRate(SetPublishRate { rate_hz: 100 }));
    rig.events.clear();
    rig.run_until(T0 + 380 * MS + LATENCY);
    let stats = rig.session.stats();
    assert_eq!(stats.robot_restarts, 1);
    assert_eq!(stats.duplicates_or_reordered, 2);
    assert_eq!(stats.lost, 0);
    // JointStates 250..=380 ms: 14.
    assert_eq!(stats.joint_states, 156 + 14);
    let first_new = rig.joints.get(156).copied().expect("a new JointState");
    assert_eq!(
        (first_new.sequence, first_new.sent_mono_ns),
        (5, T0 + 250 * MS)
    );
    // The old robot's last JointState arrived at 195.1 ms: stale at 245.1 ms, resumed with
    // the first JointState accepted from the new robot, at 250.1 ms.
    assert_eq!(stats.stale, 1);
    assert_eq!(
        rig.events,
        vec![
            (
                T0 + 195 * MS + LATENCY + stale_after_ns(),
                SawyerEvent::JointStateStale { age_ms: 50 }
            ),
            (T0 + 250 * MS + LATENCY, SawyerEvent::JointStateResumed),
        ]
    );
}
