//! Driver ↔ emulator over a pseudo-terminal: configuration, decoded values, gap detection,
//! garbage resynchronisation and reconnection after the device disappears.

use std::path::PathBuf;
use std::time::Duration;

use drivers::xsens::driver::{Direction, MtiDriver, MtiDriverConfig, MtiEvent, MtiSample};
use drivers::xsens::emulator::{MtiEmulator, MtiEmulatorConfig};
use drivers::xsens::motion::ConstantRotation;
use drivers::xsens::quat;

fn source() -> Box<ConstantRotation> {
    Box::new(ConstantRotation {
        start: quat::from_zyx(0.2, -0.1, 0.4),
        rate: [0.3, -0.2, 0.5],
    })
}

fn link_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("xsens-test-{}-{name}", std::process::id()))
}

async fn next_sample(d: &mut MtiDriver) -> MtiSample {
    loop {
        match tokio::time::timeout(Duration::from_secs(5), d.next()).await {
            Ok(Some(MtiEvent::Sample(s))) => return s,
            Ok(Some(_)) => {}
            other => panic!("no sample: {other:?}"),
        }
    }
}

fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() <= tol, "{what}: {a:?} vs {b:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn decoded_values_gaps_and_garbage() {
    let emu = MtiEmulator::spawn(MtiEmulatorConfig::default(), source(), None).unwrap();
    let mut cfg = MtiDriverConfig::new(emu.slave_path().to_string_lossy());
    cfg.rate_hz = 200;
    let (tap, mut tapped) = drivers::tap::wire_tap("mti", drivers::tap::DEFAULT_TAP_BYTES);
    let mut drv = MtiDriver::spawn_with_tap(cfg, Some(tap));
    match tokio::time::timeout(Duration::from_secs(5), drv.next()).await {
        Ok(Some(MtiEvent::Connected(info))) => {
            assert_eq!(info.device_id, 0x0370_1234);
            assert_eq!(info.product_code.as_deref(), Some("MTi-300-2A8G4"));
            assert_eq!(
                info.firmware.map(|f| (f.major, f.minor, f.revision)),
                Some((4, 6, 2))
            );
        }
        other => panic!("expected Connected, got {other:?}"),
    }
    // The tap saw the configuration exchange in order, with wire bytes.
    let mut tx_ids = Vec::new();
    while let Some(t) = tapped.pop() {
        if t.direction == Direction::Tx {
            tx_ids.push(t.bytes[2]);
        }
    }
    // (A WakeUp caught at start is answered with 0x3F and GoToConfig repeated.)
    tx_ids.retain(|id| *id != 0x3F);
    tx_ids.dedup();
    assert_eq!(tx_ids, vec![0x30, 0x00, 0x1C, 0x12, 0xC0, 0x10]);
    // Decoded values equal what the emulator sent, within float32 quantisation.
    for _ in 0..100 {
        let s = next_sample(&mut drv).await;
        let c = s.packet_counter.unwrap();
        let sent = emu.sent(c).expect("emulator logged the sample");
        assert_eq!(s.sample_time_fine, Some(sent.sample_time_fine));
        assert_close(&s.quaternion.unwrap(), &sent.quaternion, 1e-6, "quaternion");
        assert_close(&s.euler_deg.unwrap(), &sent.euler_deg, 2e-4, "euler");
        assert_close(&s.acceleration.unwrap(), &sent.acceleration, 1e-5, "acc");
        assert_close(&s.rate_of_turn.unwrap(), &sent.rate_of_turn, 1e-6, "gyro");
        assert_close(
            &s.magnetic_field.unwrap(),
            &sent.magnetic_field,
            1e-6,
            "mag",
        );
        assert_eq!(s.status_word, Some(0));
    }
    // Sample time fine advances by 10000/200 = 50 units per sample at 200 Hz.
    let a = next_sample(&mut drv).await;
    let b = next_sample(&mut drv).await;
    assert_eq!(
        b.sample_time_fine.unwrap() - a.sample_time_fine.unwrap(),
        50
    );
    assert_eq!(drv.stats().gaps, 0);

    // Gap detection.
    emu.drop_next(5);
    let mut found = None;
    for _ in 0..200 {
        let s = next_sample(&mut drv).await;
        if s.missed_before > 0 {
            found = Some(s);
            break;
        }
    }
    let s = found.expect("a gap was reported");
    assert_eq!(s.missed_before, 5);
    assert_eq!(drv.stats().gaps, 1);
    assert_eq!(drv.stats().missed_packets, 5);

    // Garbage injection: resynchronised, counted byte for byte, no sample lost.
    let before = drv.stats();
    let garbage: Vec<u8> = (0u8..37).map(|i| i.wrapping_mul(7) | 0x01).collect();
    assert!(!garbage.contains(&0xFA));
    emu.inject_garbage(&garbage);
    for _ in 0..40 {
        let s = next_sample(&mut drv).await;
        assert_eq!(s.missed_before, 0, "garbage must not cost a sample");
    }
    let after = drv.stats();
    assert_eq!(after.garbage_bytes - before.garbage_bytes, 37);
    assert_eq!(emu.stats().garbage_bytes, 37);
    assert_eq!(after.gaps, 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reconnects_after_the_device_disappears() {
    let link = link_path("reconnect");
    let emu = MtiEmulator::spawn(MtiEmulatorConfig::default(), source(), Some(&link)).unwrap();
    assert_eq!(std::fs::read_link(&link).unwrap(), emu.slave_path());
    let mut drv = MtiDriver::spawn(MtiDriverConfig::new(link.to_string_lossy()));
    let _ = next_sample(&mut drv).await;
    drop(emu); // the device disappears
    loop {
        match tokio::time::timeout(Duration::from_secs(5), drv.next()).await {
            Ok(Some(MtiEvent::Disconnected { .. })) => break,
            Ok(Some(_)) => {}
            other => panic!("expected Disconnected, got {other:?}"),
        }
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let emu2 = MtiEmulator::spawn(
        MtiEmulatorConfig {
            device_id: 0x0370_9999,
            ..Default::default()
        },
        source(),
        Some(&link),
    )
    .unwrap();
    let info = loop {
        match tokio::time::timeout(Duration::from_secs(10), drv.next()).await {
            Ok(Some(MtiEvent::Connected(info))) => break info,
            Ok(Some(_)) => {}
            other => panic!("expected a reconnection, got {other:?}"),
        }
    };
    assert_eq!(info.device_id, 0x0370_9999);
    let s = next_sample(&mut drv).await;
    let sent = emu2.sent(s.packet_counter.unwrap()).unwrap();
    assert_close(
        &s.quaternion.unwrap(),
        &sent.quaternion,
        1e-6,
        "after reconnect",
    );
    assert!(drv.stats().reconnects >= 1);
    assert_eq!(drv.stats().connections, 2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refused_legacy_configuration_and_device_in_measurement_at_start() {
    // The device powers up unanswered and streams; the driver still configures it.
    let emu = MtiEmulator::spawn(
        MtiEmulatorConfig {
            answer_legacy_configuration: false,
            wakeup_window: Duration::from_millis(50),
            ..Default::default()
        },
        source(),
        None,
    )
    .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut cfg = MtiDriverConfig::new(emu.slave_path().to_string_lossy());
    cfg.outputs.euler = false;
    let mut drv = MtiDriver::spawn(cfg);
    let s = next_sample(&mut drv).await;
    assert!(s.euler_deg.is_none());
    assert!(s.quaternion.is_some());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn device_reset_while_measuring_is_survived() {
    let emu = MtiEmulator::spawn(MtiEmulatorConfig::default(), source(), None).unwrap();
    let mut drv = MtiDriver::spawn(MtiDriverConfig::new(emu.slave_path().to_string_lossy()));
    let _ = next_sample(&mut drv).await;
    emu.power_cycle();
    let reason = loop {
        match tokio::time::timeout(Duration::from_secs(5), drv.next()).await {
            Ok(Some(MtiEvent::Disconnected { reason })) => break reason,
            Ok(Some(_)) => {}
            other => panic!("expected Disconnected, got {other:?}"),
        }
    };
    assert!(reason.contains("reset"), "{reason}");
    loop {
        match tokio::time::timeout(Duration::from_secs(5), drv.next()).await {
            Ok(Some(MtiEvent::Connected(_))) => break,
            Ok(Some(_)) => {}
            other => panic!("expected Connected, got {other:?}"),
        }
    }
    let s = next_sample(&mut drv).await;
    assert_eq!(
        emu.sent(s.packet_counter.unwrap())
            .unwrap()
            .quaternion
            .map(|v| (v * 1e5).round()),
        s.quaternion.unwrap().map(|v| (v * 1e5).round())
    );
    assert_eq!(drv.stats().connections, 2);
}

/// The habits of mtdevice.py (spec, part C): it drains input before each write, repeats
/// requests, and walks a fixed list of ids during `-i`, treating Error 4 as "unsupported".
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn real_client_habits_drain_retry_and_unsupported_ids() {
    use protocol::xbus::{Frame, Framer, MessageId};
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio_serial::SerialPortBuilderExt;

    let emu = MtiEmulator::spawn(
        MtiEmulatorConfig {
            wakeup_window: Duration::from_millis(50),
            ..Default::default()
        },
        source(),
        None,
    )
    .unwrap();
    // Let it power up unanswered and stream, as when mtdevice.py opens the port late.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut port = tokio_serial::new(emu.slave_path().to_string_lossy(), 115_200)
        .open_native_async()
        .unwrap();
    let mut framer = Framer::new();
    let mut buf = [0u8; 4096];
    // Drain for 0.2 s: streaming data arrives.
    let mut drained = 0;
    let until = tokio::time::Instant::now() + Duration::from_millis(200);
    while let Ok(Ok(n)) = tokio::time::timeout_at(until, port.read(&mut buf)).await {
        framer.push_all(&buf[..n], |f| {
            // The power-up WakeUp is still queued on the line, then data.
            assert!(matches!(
                f.message_id,
                MessageId::MtData2 | MessageId::WakeUp
            ));
            drained += 1;
        });
    }
    assert!(drained > 5, "the device streams before configuration");
    // mtdevice.py's `-i` wire order, each request answered by id+1 or Error 4, once.
    let order = [
        0x30u8, 0x30, 0x0C, 0x00, 0x1C, 0x1E, 0x12, 0x18, 0xDA, 0x48, 0x84, 0xDC, 0x2C, 0x0C, 0xC0,
        0x8E, 0x04, 0xEC, 0xEC, 0xD0, 0x86, 0xD2, 0x6E, 0x76, 0x62, 0x64, 0x60,
    ];
    let mut unsupported = Vec::new();
    for id in order {
        let req = Frame::master(MessageId::from_raw(id), Vec::new());
        port.write_all(&req.to_bytes().unwrap()).await.unwrap();
        let reply = loop {
            let n = tokio::time::timeout(Duration::from_millis(200), port.read(&mut buf))
                .await
                .expect("a reply within mtdevice.py's 0.2 s")
                .unwrap();
            let mut got = None;
            framer.push_all(&buf[..n], |f| {
                if f.message_id != MessageId::MtData2 && got.is_none() {
                    got = Some(f);
                }
            });
            if let Some(f) = got {
                break f;
            }
        };
        if reply.message_id == MessageId::Error {
            assert_eq!(reply.payload, vec![4], "id {id:#04x}");
            unsupported.push(id);
        } else {
            assert_eq!(reply.message_id.raw(), id + 1, "id {id:#04x}");
        }
        if id == 0x0C {
            assert_eq!(reply.payload.len(), 118);
        }
    }
    assert_eq!(
        unsupported,
        // SyncSettings (0x2C), AlignmentRotation (0xEC) and the legacy output mode and
        // settings (0xD0, 0xD2) are modelled now.
        vec![0xDC, 0x8E, 0x86, 0x6E, 0x76, 0x62, 0x64, 0x60]
    );
}

/// `acc@2000,gyr@2000,quat@400` on the emulated MTi-300: configured, read back, and streamed
/// on the 2000 Hz clock (SampleTimeFine steps of 5 per packet, the quaternion on every fifth).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn high_rate_outputs_configured_read_back_and_streamed() {
    use drivers::xsens::driver::parse_outputs;
    use protocol::xbus::DataItem;
    let emu = MtiEmulator::spawn(MtiEmulatorConfig::default(), source(), None).unwrap();
    let mut cfg = MtiDriverConfig::new(emu.slave_path().to_string_lossy());
    let wanted = parse_outputs("acc@2000,gyr@2000,quat@400").unwrap();
    assert_eq!(wanted.0.len(), 5, "counter and sample time fine added");
    cfg.output = Some(wanted.clone());
    let mut drv = MtiDriver::spawn(cfg);
    match tokio::time::timeout(Duration::from_secs(5), drv.next()).await {
        Ok(Some(MtiEvent::Connected(info))) => {
            assert_eq!(info.output_configuration, Some(wanted));
        }
        other => panic!("expected Connected, got {other:?}"),
    }
    let n = 4000;
    let started = std::time::Instant::now();
    let mut prev: Option<(u16, u32)> = None;
    let (mut quats, mut gaps) = (0, 0u32);
    for _ in 0..n {
        let s = next_sample(&mut drv).await;
        let (c, t) = (s.packet_counter.unwrap(), s.sample_time_fine.unwrap());
        assert!(s.acceleration.is_some() && s.rate_of_turn.is_some());
        let has_q = s
            .items
            .iter()
            .any(|i| matches!(i, DataItem::Quaternion { .. }));
        assert_eq!(
            has_q,
            t % 25 == 0,
            "quaternion exactly on the 400 Hz ticks (stf {t})"
        );
        quats += usize::from(has_q);
        if let Some((pc, pt)) = prev {
            let d = c.wrapping_sub(pc);
            assert_eq!(
                t.wrapping_sub(pt),
                5 * u32::from(d),
                "stf follows the counter"
            );
            gaps += u32::from(d) - 1;
        }
        prev = Some((c, t));
    }
    let secs = started.elapsed().as_secs_f64();
    println!(
        "{n} samples in {secs:.2} s ({:.0} Hz received), {quats} quaternions, {gaps} packets lost",
        f64::from(n) / secs
    );
    assert!(quats >= n as usize / 5 - 1);
}

/// A port that does not exist: one clear message naming it, then the driver gives up at its
/// start timeout and ends.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn missing_port_gives_up_at_the_start_timeout() {
    use drivers::xsens::driver::START_TIMEOUT_REASON;
    let port = "/dev/ttyUSB-xsens-test-missing";
    let mut cfg = MtiDriverConfig::new(port);
    cfg.timing.start_timeout = Some(Duration::from_millis(600));
    let started = std::time::Instant::now();
    let mut drv = MtiDriver::spawn(cfg);
    let mut reasons = Vec::new();
    loop {
        match tokio::time::timeout(Duration::from_secs(10), drv.next()).await {
            Ok(Some(MtiEvent::Disconnected { reason })) => reasons.push(reason),
            Ok(Some(other)) => panic!("unexpected {other:?}"),
            Ok(None) => break,
            Err(_) => panic!("the driver never gave up: {reasons:?}"),
        }
    }
    let elapsed = started.elapsed();
    let last = reasons.last().expect("reasons");
    assert!(last.starts_with(START_TIMEOUT_REASON), "{last}");
    assert!(
        last.contains(port) && last.contains("does not exist"),
        "{last}"
    );
    assert!(elapsed >= Duration::from_millis(600), "{elapsed:?}");
    assert!(elapsed < Duration::from_secs(5), "{elapsed:?}");
}
