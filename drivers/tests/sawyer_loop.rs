//! Sawyer client against the emulator on 127.0.0.1 with an ephemeral port.

use std::time::Duration;

use drivers::netft::{FaultConfig, mono_ns};
use drivers::sawyer::{
    Button, LagArm, LagArmParams, NEUTRAL_POSE, SawyerClient, SawyerClientConfig, SawyerEmulator,
    SawyerEmulatorConfig, SawyerEvent, Source,
};
use protocol::sawyer::{POSITION_UPPER_RAD, VELOCITY_LIMIT_RAD_S};
use tokio::net::UdpSocket;
use tokio::time::{Instant, sleep};

const WAIT: Duration = Duration::from_secs(2);

async fn pair(config: SawyerEmulatorConfig) -> (SawyerEmulator, SawyerClient) {
    let emu = SawyerEmulator::start(config).await.unwrap();
    let client = SawyerClient::connect(SawyerClientConfig {
        local: "127.0.0.1:0".parse().unwrap(),
        ..SawyerClientConfig::new(emu.addr())
    })
    .await
    .unwrap();
    (emu, client)
}

async fn enabled_pair(config: SawyerEmulatorConfig) -> (SawyerEmulator, SawyerClient) {
    let (emu, mut client) = pair(config).await;
    client.enable().await.unwrap();
    client
        .wait_status(|s| s.enabled, WAIT)
        .await
        .expect("enabled");
    (emu, client)
}

/// Sends `velocity` every 10 ms (100 Hz) for `duration`, returning (send time of the first
/// command in mono ns, samples received meanwhile).
async fn drive(
    client: &SawyerClient,
    velocity: [f64; 7],
    duration: Duration,
) -> (u64, Vec<drivers::sawyer::JointSample>) {
    let mut rx = client.joint_states();
    rx.borrow_and_update();
    let start = Instant::now();
    let t0 = mono_ns();
    let mut next = start;
    let mut samples = Vec::new();
    while start.elapsed() < duration {
        if Instant::now() >= next {
            client.send_velocity(velocity).await.unwrap();
            next += Duration::from_millis(10);
        }
        if tokio::time::timeout_at(next, rx.changed()).await.is_ok()
            && let Some(s) = *rx.borrow_and_update()
        {
            samples.push(s);
        }
    }
    (t0, samples)
}

#[tokio::test]
async fn velocity_tracking_follows_the_first_order_lag() {
    // 10 Hz bandwidth (tau 15.9 ms) so that 1 ms timer steps are small against tau.
    let bandwidth = 10.0;
    let emu = SawyerEmulator::start_with(
        SawyerEmulatorConfig::default(),
        Box::new(LagArm::new(LagArmParams {
            bandwidth_hz: bandwidth,
            ..LagArmParams::default()
        })),
    )
    .await
    .unwrap();
    let mut client = SawyerClient::connect(SawyerClientConfig {
        local: "127.0.0.1:0".parse().unwrap(),
        publish_rate_hz: Some(800),
        ..SawyerClientConfig::new(emu.addr())
    })
    .await
    .unwrap();
    client.enable().await.unwrap();
    client.wait_status(|s| s.enabled, WAIT).await.unwrap();
    sleep(Duration::from_millis(50)).await;
    assert_eq!(emu.publish_rate_hz(), 800);

    // One command, with the longest timeout: the robot applies it on arrival and keeps it.
    client.set_command_timeout(1.0).await.unwrap();
    sleep(Duration::from_millis(20)).await;
    let v = 0.5;
    let mut cmd = [0.0; 7];
    cmd[0] = v;
    let mut rx = client.joint_states();
    rx.borrow_and_update();
    client.send_velocity(cmd).await.unwrap();
    let mut samples = Vec::new();
    let until = Instant::now() + Duration::from_millis(300);
    while let Ok(Ok(())) = tokio::time::timeout_at(until, rx.changed()).await {
        if let Some(s) = *rx.borrow_and_update() {
            samples.push(s);
        }
    }
    let t0 = emu.last_command_mono_ns().expect("command applied");
    let tau = 1.0 / (std::f64::consts::TAU * bandwidth);
    let model = |t: f64| {
        if t <= 0.0 {
            0.0
        } else {
            v * (1.0 - (-t / tau).exp())
        }
    };
    let mut checked = 0;
    for s in samples.iter().filter(|s| s.sent_mono_ns > t0) {
        // The robot stamps a sample just after the physics step it reports, and the command
        // time just after the step it was applied at: allow 2 ms of stamping delay.
        let t = (s.sent_mono_ns - t0) as f64 * 1e-9;
        let (lo, hi) = (model(t - 0.002), model(t + 0.0002));
        assert!(
            s.velocity[0] >= lo - 1e-9 && s.velocity[0] <= hi + 1e-9,
            "t={t:.4}: dq={} outside [{lo}, {hi}]",
            s.velocity[0]
        );
        assert!(s.velocity[1..].iter().all(|&x| x == 0.0));
        checked += 1;
    }
    assert!(checked > 10, "{checked} samples at 800 Hz in 0.3 s");
    // Near steady state: velocity at the command and the angle advanced by about v·(T − tau).
    let last = samples.last().unwrap();
    assert!((last.velocity[0] - v).abs() < 1e-3);
    let t_last = (last.sent_mono_ns - t0) as f64 * 1e-9;
    let expected = v * (t_last - tau);
    assert!(
        (last.position[0] - NEUTRAL_POSE[0] - expected).abs() < 0.002,
        "moved {} expected {expected}",
        last.position[0] - NEUTRAL_POSE[0]
    );
}

#[tokio::test]
async fn velocity_and_position_limits() {
    let (emu, client) = enabled_pair(SawyerEmulatorConfig {
        command_timeout_s: 1.0,
        ..SawyerEmulatorConfig::default()
    })
    .await;
    // j0 asked for 5 rad/s gets its 1.74 rad/s limit; j5 runs into its upper limit.
    let mut cmd = [0.0; 7];
    cmd[0] = 5.0;
    cmd[5] = -3.0;
    let (_, samples) = drive(&client, cmd, Duration::from_millis(250)).await;
    let max_j0 = samples.iter().map(|s| s.velocity[0]).fold(0.0, f64::max);
    assert!((max_j0 - VELOCITY_LIMIT_RAD_S[0]).abs() < 1e-6, "{max_j0}");
    let mut cmd = [0.0; 7];
    cmd[5] = 3.4;
    drive(&client, cmd, Duration::from_millis(1300)).await;
    let m = emu.measure();
    assert_eq!(m.position[5], POSITION_UPPER_RAD[5]);
    assert_eq!(m.velocity[5], 0.0);
}

#[tokio::test]
async fn command_timeout_holds_position() {
    let (emu, client) = enabled_pair(SawyerEmulatorConfig::default()).await;
    assert_eq!(emu.command_timeout_s(), 0.2);
    let mut cmd = [0.0; 7];
    cmd[1] = 0.4;
    drive(&client, cmd, Duration::from_millis(150)).await;
    assert!(!emu.holding());
    let last_command = emu.last_command_mono_ns().unwrap();
    // Commands stop. Collect what the robot reports until it falls back to holding.
    let mut rx = client.joint_states();
    let mut samples = Vec::new();
    let until = Instant::now() + Duration::from_millis(800);
    while Instant::now() < until && emu.stats().timeouts == 0 {
        if let Ok(Ok(())) = tokio::time::timeout(Duration::from_millis(20), rx.changed()).await
            && let Some(s) = *rx.borrow_and_update()
        {
            samples.push(s);
        }
    }
    assert_eq!(emu.stats().timeouts, 1);
    assert!(emu.holding());
    let fired = emu.last_timeout_mono_ns().unwrap();
    let after_s = (fired - last_command) as f64 * 1e-9;
    // Not before the 0.2 s timeout (and not much later, allowing for a loaded host).
    assert!((0.2..0.35).contains(&after_s), "timeout after {after_s} s");
    // Until then the robot kept the last velocity.
    let during: Vec<_> = samples
        .iter()
        .filter(|s| s.sent_mono_ns > last_command + 50_000_000 && s.sent_mono_ns < fired)
        .collect();
    assert!(!during.is_empty());
    assert!(during.iter().all(|s| (s.velocity[1] - 0.4).abs() < 1e-3));
    // Then it holds the angles it had: the lag decelerates it, the hold pulls it back.
    let at_timeout = emu.measure();
    sleep(Duration::from_millis(400)).await;
    let later = emu.measure();
    assert!(later.velocity[1].abs() < 1e-3, "{}", later.velocity[1]);
    assert!(
        (later.position[1] - at_timeout.position[1]).abs() < 0.01,
        "holds: {} vs {}",
        later.position[1],
        at_timeout.position[1]
    );
    assert!(emu.status().enabled, "a timeout does not disable");

    // The client's timeout is clamped to at most 1 s.
    client.set_command_timeout(5.0).await.unwrap();
    sleep(Duration::from_millis(30)).await;
    assert_eq!(emu.command_timeout_s(), 1.0);
}

#[tokio::test]
async fn estop_reset_and_software_stop_events() {
    let (emu, mut client) = pair(SawyerEmulatorConfig::default()).await;
    let first = client.next_event(WAIT).await.unwrap();
    assert!(matches!(first, SawyerEvent::Connected(s) if !s.enabled && !s.stopped));
    client.enable().await.unwrap();
    assert_eq!(client.next_event(WAIT).await, Some(SawyerEvent::Enabled));

    let mut cmd = [0.0; 7];
    cmd[0] = 0.5;
    drive(&client, cmd, Duration::from_millis(100)).await;
    emu.press_estop();
    let mut events = Vec::new();
    while let Some(e) = client.next_event(Duration::from_millis(300)).await {
        events.push(e);
        if e == SawyerEvent::Disabled {
            break;
        }
    }
    assert_eq!(
        events,
        vec![
            SawyerEvent::Stopped {
                button: Button::Pressed,
                source: Source::User
            },
            SawyerEvent::EstopButton(Button::Pressed),
            SawyerEvent::Disabled
        ]
    );
    // Brakes: joints stop at once, commands are ignored.
    drive(&client, cmd, Duration::from_millis(50)).await;
    assert_eq!(emu.measure().velocity, [0.0; 7]);
    assert!(emu.stats().commands_ignored > 0);

    // Enable and reset are refused while the button is pressed.
    client.enable().await.unwrap();
    client.reset().await.unwrap();
    sleep(Duration::from_millis(50)).await;
    assert!(emu.status().stopped && !emu.status().enabled);
    assert_eq!(emu.stats().refused, 2);
    emu.release_estop();
    assert_eq!(
        client.next_event(WAIT).await,
        Some(SawyerEvent::EstopButton(Button::Released))
    );
    client.reset().await.unwrap();
    let cleared: Vec<SawyerEvent> = [
        client.next_event(WAIT).await.unwrap(),
        client.next_event(WAIT).await.unwrap(),
    ]
    .to_vec();
    assert_eq!(
        cleared,
        vec![
            SawyerEvent::EstopButton(Button::Unpressed),
            SawyerEvent::StopCleared
        ]
    );
    assert!(
        !client.robot_status().unwrap().enabled,
        "reset leaves it disabled"
    );
    client.enable().await.unwrap();
    assert_eq!(client.next_event(WAIT).await, Some(SawyerEvent::Enabled));

    // A joint fault: stopped with error from the FAULT source.
    emu.joint_fault();
    let mut events = Vec::new();
    while let Some(e) = client.next_event(Duration::from_millis(200)).await {
        events.push(e);
    }
    assert!(events.contains(&SawyerEvent::Stopped {
        button: Button::Unknown,
        source: Source::Fault
    }));
    assert!(events.contains(&SawyerEvent::ErrorRaised {
        source: Source::Fault
    }));
    client.reset().await.unwrap();
    client.wait_status(|s| !s.stopped, WAIT).await.unwrap();
    let events = client.drain_events();
    assert!(events.contains(&SawyerEvent::ErrorCleared), "{events:?}");

    // Software stop from the client.
    client.enable().await.unwrap();
    client.wait_status(|s| s.enabled, WAIT).await.unwrap();
    client.drain_events();
    client.stop().await.unwrap();
    let s = client.wait_status(|s| s.stopped, WAIT).await.unwrap();
    assert_eq!(s.estop_button, Button::Unknown);
}

#[tokio::test]
async fn garbage_gaps_foreign_and_staleness() {
    let config = SawyerEmulatorConfig {
        publish_rate_hz: 500,
        faults: FaultConfig {
            garbage_probability: 0.1,
            drop_probability: 0.05,
            seed: 9,
            ..FaultConfig::default()
        },
        ..SawyerEmulatorConfig::default()
    };
    let (emu, mut client) = pair(config).await;
    // Garbage to the robot is counted there too.
    let stranger = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    stranger
        .send_to(b"\x01\x02garbage", emu.addr())
        .await
        .unwrap();
    // Datagrams from a stranger to the client are ignored.
    let addr = client.local_addr().unwrap();
    for _ in 0..4 {
        stranger.send_to(b"not from the robot", addr).await.unwrap();
    }
    for _ in 0..500 {
        if emu.stats().joint_states >= 250 {
            break;
        }
        sleep(Duration::from_millis(10)).await;
    }
    emu.set_faults(FaultConfig::default());
    sleep(Duration::from_millis(50)).await;
    let stats = client.stats();
    let e = emu.stats();
    assert!(e.garbage_sent > 10, "{e:?}");
    assert_eq!(stats.malformed, e.garbage_sent);
    assert_eq!(stats.lost, e.dropped, "{stats:?} {e:?}");
    assert_eq!(stats.foreign, 4);
    assert_eq!(e.bad_datagrams, 1);
    assert!(stats.joint_states >= 200, "{stats:?}");

    // The robot PC stalls for 300 ms: a stale event, then resumed. (A starved test host may
    // add stale/resumed pairs of its own; the stall's pair must be there.)
    client.drain_events();
    let stale_before = client.stats().stale;
    emu.pause_publishing(Duration::from_millis(300));
    let mut saw_stale = false;
    let deadline = Instant::now() + Duration::from_millis(280);
    while let Ok(Some(e)) = tokio::time::timeout_at(deadline, client.next_event(WAIT)).await {
        if let SawyerEvent::JointStateStale { age_ms } = e {
            assert!(age_ms >= 50, "{age_ms}");
            saw_stale = true;
        }
    }
    assert!(saw_stale, "no stale event during the stall");
    assert!(client.is_stale());
    let mut resumed = false;
    while let Some(e) = client.next_event(Duration::from_millis(400)).await {
        if e == SawyerEvent::JointStateResumed {
            resumed = true;
            break;
        }
    }
    assert!(resumed);
    assert!(!client.is_stale());
    assert!(client.stats().stale > stale_before);
}

#[tokio::test]
async fn publish_rate_default_and_settable() {
    let (emu, client) = pair(SawyerEmulatorConfig::default()).await;
    // JointStates the robot sent over a 0.5 s window, and the window's length.
    async fn window(emu: &SawyerEmulator) -> (u64, f64) {
        let (e0, t0) = (emu.stats().joint_states, Instant::now());
        sleep(Duration::from_millis(500)).await;
        let dt = t0.elapsed().as_secs_f64();
        sleep(Duration::from_millis(20)).await;
        (emu.stats().joint_states - e0, dt)
    }
    sleep(Duration::from_millis(50)).await;
    let (sent_100, dt) = window(&emu).await;
    let rate_100 = sent_100 as f64 / dt;
    assert!(
        (50.0..=120.0).contains(&rate_100),
        "{rate_100} Hz at the default 100 Hz"
    );
    client.set_publish_rate(800).await.unwrap();
    sleep(Duration::from_millis(50)).await;
    assert_eq!(emu.publish_rate_hz(), 800);
    let (sent_800, dt) = window(&emu).await;
    let rate_800 = sent_800 as f64 / dt;
    // The emulator's 1 ms ticks catch up when late; a loaded host may still fall short.
    assert!(
        rate_800 > 2.5 * rate_100 && rate_800 < 880.0,
        "{rate_800} Hz at 800 Hz (100 Hz gave {rate_100})"
    );
    let s = client.latest().unwrap();
    assert_eq!(s.position, NEUTRAL_POSE);
    assert!(s.mono_ns >= s.sent_mono_ns);
    let stats = client.stats();
    assert_eq!(stats.lost, 0);
    // All but the ones in flight arrived.
    assert!(emu.stats().joint_states - stats.joint_states <= 2);
}

#[tokio::test]
async fn position_mode_respects_the_speed_ratio() {
    let (emu, client) = enabled_pair(SawyerEmulatorConfig {
        command_timeout_s: 1.0,
        ..SawyerEmulatorConfig::default()
    })
    .await;
    client.set_speed_ratio(0.3).await.unwrap();
    let mut target = NEUTRAL_POSE;
    target[0] += 0.3;
    let mut rx = client.joint_states();
    let mut peak: f64 = 0.0;
    let until = Instant::now() + Duration::from_millis(1200);
    let mut next = Instant::now();
    while Instant::now() < until {
        if Instant::now() >= next {
            client.send_position(target).await.unwrap();
            next += Duration::from_millis(100);
        }
        if let Ok(Ok(())) = tokio::time::timeout_at(next, rx.changed()).await
            && let Some(s) = *rx.borrow_and_update()
        {
            peak = peak.max(s.velocity[0].abs());
        }
    }
    // Speed bounded by 0.3 × 1.74 rad/s; 0.3 rad reached in about 0.6 s plus the final approach.
    assert!(peak <= 0.3 * VELOCITY_LIMIT_RAD_S[0] + 1e-9, "{peak}");
    assert!(peak > 0.25 * VELOCITY_LIMIT_RAD_S[0], "{peak}");
    let m = emu.measure();
    assert!(
        (m.position[0] - target[0]).abs() < 2e-3,
        "{}",
        m.position[0]
    );
    assert!(m.position[1..] == target[1..], "other joints held");
    assert_eq!(
        emu.stats().timeouts,
        0,
        "position mode is not subject to the timeout"
    );
}

#[tokio::test]
async fn robot_restart_is_seen_and_states_continue() {
    let (emu, client) = pair(SawyerEmulatorConfig {
        publish_rate_hz: 800,
        ..SawyerEmulatorConfig::default()
    })
    .await;
    let addr = emu.addr();
    sleep(Duration::from_millis(200)).await;
    let before = client.stats().joint_states;
    let old_sequence = client.latest().unwrap().sequence;
    assert!(before > 3);
    drop(emu);
    sleep(Duration::from_millis(30)).await; // let the aborted tasks release the socket
    // The same robot address comes back with its sequence numbers starting over.
    let emu = SawyerEmulator::start(SawyerEmulatorConfig {
        bind: addr,
        ..SawyerEmulatorConfig::default()
    })
    .await
    .unwrap();
    client.set_publish_rate(100).await.unwrap(); // any request tells it where to publish
    sleep(Duration::from_millis(150)).await;
    let stats = client.stats();
    assert_eq!(stats.robot_restarts, 1, "{stats:?}");
    assert!(stats.joint_states > before + 5, "{stats:?}");
    let latest = client.latest().unwrap().sequence;
    assert!(
        latest < old_sequence,
        "new numbering: {latest} vs {old_sequence}"
    );
    assert!(latest <= emu.stats().joint_states + emu.stats().robot_states);
}
