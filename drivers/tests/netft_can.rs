//! Net F/T over real SocketCAN (vcan0), run inside the project's VM (`scripts/vcan-vm/run.sh`):
//! our driver against our emulator, and python-can as an independent peer of the emulator.
//! Built only with `--features vcan-tests`; `scripts/test.sh` runs it in the VM.

use std::sync::Arc;
use std::time::Duration;

use drivers::netft_can::{NetftCanDriver, NetftCanEmulator};
use protocol::netft::can::CanSample;
use tokio::sync::Mutex;

const IFACE: &str = "vcan0";
const TRUE_COUNTS: [i32; 6] = [1200, -2400, 3600, -480, 960, -1440];

fn start_emulator(base: u32) -> Arc<drivers::netft_can::CanStats> {
    let emulator = NetftCanEmulator::open(IFACE, base).expect("open vcan0 (run inside the VM)");
    let stats = emulator.stats();
    let source = Arc::new(Mutex::new(|| TRUE_COUNTS));
    tokio::spawn(emulator.serve(source));
    stats
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn driver_reads_short_data_and_biases() {
    let base = 0x020;
    let emulator_stats = start_emulator(base);
    let driver = NetftCanDriver::open(IFACE, base, Duration::from_secs(2)).unwrap();
    let CanSample::Short(first) = driver.read_short().await.unwrap().sample else {
        panic!("short")
    };
    assert_eq!(first.counts.map(i32::from), TRUE_COUNTS);
    let mut last = first.sample;
    for _ in 0..200 {
        let CanSample::Short(s) = driver.read_short().await.unwrap().sample else {
            panic!("short")
        };
        assert_eq!(
            s.sample,
            last.wrapping_add(1),
            "sample numbers count up by one"
        );
        last = s.sample;
    }
    driver.bias().await.unwrap();
    let CanSample::Short(after) = driver.read_short().await.unwrap().sample else {
        panic!("short")
    };
    assert_eq!(after.counts, [0; 6]);
    let stats = driver.stats();
    assert_eq!(stats.timeouts.load(std::sync::atomic::Ordering::Relaxed), 0);
    assert_eq!(
        stats.malformed.load(std::sync::atomic::Ordering::Relaxed),
        0
    );
    assert_eq!(
        emulator_stats
            .sent
            .load(std::sync::atomic::Ordering::Relaxed),
        2 * 202
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_on_the_bus_is_counted_and_skipped() {
    let base = 0x040;
    start_emulator(base);
    let driver = NetftCanDriver::open(IFACE, base, Duration::from_secs(2)).unwrap();
    // A stranger on the bus sends a malformed frame in our id range (wrong DLC on base+5).
    let raw = socketcan::tokio::CanSocket::open(IFACE).unwrap();
    use socketcan::EmbeddedFrame;
    let bad = socketcan::CanFrame::new(
        socketcan::StandardId::new((base + 5) as u16).unwrap(),
        &[1, 2, 3],
    )
    .unwrap();
    raw.write_frame(bad).await.unwrap();
    let CanSample::Short(s) = driver.read_short().await.unwrap().sample else {
        panic!("short")
    };
    assert_eq!(s.counts.map(i32::from), TRUE_COUNTS);
    assert_eq!(
        driver
            .stats()
            .malformed
            .load(std::sync::atomic::Ordering::Relaxed),
        1
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn silent_sensor_times_out() {
    let driver = NetftCanDriver::open(IFACE, 0x100, Duration::from_millis(200)).unwrap();
    let err = driver.read_short().await.unwrap_err();
    assert!(err.to_string().contains("no reply"), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_can_peer_reads_our_emulator() {
    let Some(python) = std::env::var_os("HRC_CAN_PYTHON") else {
        panic!(
            "HRC_CAN_PYTHON (the venv's python with python-can) is not set; scripts/test.sh sets it"
        );
    };
    let base = 0x060;
    start_emulator(base);
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scripts/peers/can/netft_can_peer.py"
    );
    let expect = TRUE_COUNTS.map(|c| c.to_string()).join(",");
    let out = tokio::process::Command::new(python)
        .args([
            script,
            "--iface",
            IFACE,
            "--base",
            &format!("{base:#x}"),
            "--expect",
            &expect,
        ])
        .output()
        .await
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    assert!(out.status.success(), "python-can peer failed: {text}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scale_factors_and_the_wire_tap() {
    let base = 0x080;
    let emulator = NetftCanEmulator::open(IFACE, base)
        .unwrap()
        .with_scale_factors([10, 20, 30, 4, 8, 12]);
    tokio::spawn(emulator.serve(Arc::new(Mutex::new(|| TRUE_COUNTS))));
    let (tap, mut reader) = drivers::tap::wire_tap("netft", 1 << 16);
    let driver =
        NetftCanDriver::open_with_tap(IFACE, base, Duration::from_secs(2), Some(tap)).unwrap();
    let reply = driver.read_short().await.unwrap();
    let CanSample::Short(s) = reply.sample else {
        panic!("short")
    };
    assert_eq!(s.counts, [120, -120, 120, -120, 120, -120]);
    assert!(reply.mono_ns > 0);
    let frames: Vec<_> = std::iter::from_fn(|| reader.pop()).collect();
    let ids: Vec<(drivers::tap::TapDirection, u32)> = frames
        .iter()
        .map(|f| {
            assert_eq!(f.transport, drivers::tap::TapTransport::Can);
            assert_eq!(f.bytes.len(), 16);
            (
                f.direction,
                u32::from_le_bytes(f.bytes[0..4].try_into().unwrap()),
            )
        })
        .collect();
    use drivers::tap::TapDirection::{Rx, Tx};
    assert_eq!(ids, [(Tx, base), (Rx, base + 5), (Rx, base + 6)]);
    assert_eq!(&frames[0].bytes[4..9], &[1, 0, 0, 0, 0x02]);
}

/// A reply that comes after its timeout must not make every later sample one reply old (the
/// fault a 120 s run in the VM showed: four timeouts, samples four polls behind at the end;
/// then, with the queue discarded before each request, samples one or two requests behind).
/// It is its own request's sample, late, stamped at that request's send time.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_late_reply_does_not_leave_later_samples_behind() {
    use std::sync::atomic::{AtomicI32, Ordering};
    let base = 0x0A0;
    let calls = Arc::new(AtomicI32::new(0));
    let counter = Arc::clone(&calls);
    // A device that answers in order, Fx = the requests answered; the 5th answer 60 ms late.
    let device = socketcan::tokio::CanSocket::open(IFACE).unwrap();
    tokio::spawn(async move {
        use socketcan::EmbeddedFrame;
        while let Ok(request) = device.read_frame().await {
            let ours = matches!(request.id(), socketcan::Id::Standard(id) if u32::from(id.as_raw()) == base);
            if !ours || request.data() != [0x02] {
                continue;
            }
            let n = counter.fetch_add(1, Ordering::SeqCst) + 1;
            if n == 5 {
                tokio::time::sleep(Duration::from_millis(60)).await;
            }
            let short = protocol::netft::can::ShortData {
                counts: [n as i16, 0, 0, 0, 0, 0],
                status: 0,
                sample: n as u16,
            };
            for m in short.to_messages() {
                let f = m.encode(base).unwrap();
                let id = socketcan::StandardId::new(f.id() as u16).unwrap();
                let frame = socketcan::CanFrame::new(id, f.data()).unwrap();
                device.write_frame(frame).await.unwrap();
            }
        }
    });
    // A horizon well past the 60 ms answer and the VM's own delays (a bound of this test): the
    // late reply is within the session's assumption.
    let driver = NetftCanDriver::open(IFACE, base, Duration::from_millis(20))
        .unwrap()
        .with_horizon(Duration::from_millis(200));
    let mut timeouts = 0;
    let mut samples = Vec::new();
    for _ in 0..40 {
        match driver.read_short().await {
            Ok(r) => {
                let CanSample::Short(s) = r.sample else {
                    panic!("short")
                };
                assert!(r.requested_ns < r.mono_ns, "{r:?}");
                samples.push((r.request, i32::from(s.counts[0]), r.late));
            }
            Err(e) => {
                assert!(e.to_string().contains("no reply"), "{e}");
                timeouts += 1;
            }
        }
    }
    let stats = driver.stats();
    let late = stats.late.load(Ordering::Relaxed);
    println!(
        "(request, answer, late): {samples:?}; timeouts {timeouts}, late frames {late}, device saw {} requests",
        calls.load(Ordering::SeqCst)
    );
    // The device answers request k with Fx = k: every sample answers the request the driver
    // attributes it to (one request on the bus at a time, docs/netft.md "Late replies"; the
    // same timeline in virtual time, with exact counts, is tests/netft_can_lockstep.rs).
    let wrong: Vec<_> = samples
        .iter()
        .filter(|(request, got, _)| i64::from(*got) != *request as i64)
        .collect();
    assert!(
        wrong.is_empty(),
        "samples attributed wrong: {wrong:?} in {samples:?}"
    );
    // 5 (60 ms) times out for certain and its reply comes as 5's late sample (a slow VM may
    // time out more; each of those replies comes late too, two frames each, but the last
    // one's may come after the loop). The next request waits for it: the device never holds
    // more than one, and most polls give a sample.
    assert!(
        samples.contains(&(5, 5, true)),
        "5's reply as its late sample: {samples:?}"
    );
    assert!(timeouts >= 1, "{timeouts} timeouts: {samples:?}");
    assert!(
        (2..=2 * timeouts as u64).contains(&late),
        "{late} late frames for {timeouts} timeouts: {samples:?}"
    );
    assert!(
        samples.len() >= 30,
        "{timeouts} timeouts in 40: {samples:?}"
    );
    assert_eq!(
        stats.timeouts.load(Ordering::Relaxed),
        timeouts as u64,
        "the driver's count"
    );
    assert_eq!(stats.expired.load(Ordering::Relaxed), 0, "nothing given up");
}
