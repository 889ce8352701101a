//! `bridge capture-serial` between the MTi emulator and `bridge read mti`: the reader still
//! gets its samples through the capture's pty, and the MCAP holds both directions, with the RX
//! bytes reassembling into valid Xbus MTData2 frames and the TX bytes into the driver's
//! configuration requests.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use bridge::capture::pb;
use prost::Message;
use protocol::xbus::{Framer, MessageId, MtData2};

/// Kills (SIGINT, then SIGKILL) the child when dropped, so a failing test leaves nothing behind.
struct ChildGuard(Child);

impl ChildGuard {
    fn interrupt(&self) {
        if let Ok(pid) = i32::try_from(self.0.id()) {
            // SAFETY: sending a signal to our own child process.
            unsafe { libc::kill(pid, libc::SIGINT) };
        }
    }

    /// SIGINT and wait (at most `within`) for a clean exit; returns whether it exited 0.
    fn stop(&mut self, within: Duration) -> bool {
        self.interrupt();
        let deadline = Instant::now() + within;
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.0.try_wait() {
                return status.success();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if !self.stop(Duration::from_secs(3)) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn spawn(args: &[&str]) -> ChildGuard {
    ChildGuard(
        Command::new(env!("CARGO_BIN_EXE_bridge"))
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn bridge"),
    )
}

fn wait_for(path: &Path) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !path.exists() {
        assert!(
            Instant::now() < deadline,
            "{} never appeared",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn run_bounded(args: &[&str]) -> Output {
    let child = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn bridge read");
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(Duration::from_secs(60)) {
        Ok(out) => out.expect("bridge output"),
        Err(_) => {
            if let Ok(p) = i32::try_from(pid) {
                // SAFETY: killing our own hung child.
                unsafe { libc::kill(p, libc::SIGKILL) };
            }
            panic!("bridge {args:?} did not finish in 60 s");
        }
    }
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bridge-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

#[test]
fn capture_serial_records_both_directions_of_an_mti_session() {
    let dir = tmp_dir("capture-serial");
    let emu_link = dir.join("mti");
    let cap_link = dir.join("capture");
    let mcap_path = dir.join("serial.mcap");
    let _emu = spawn(&["emulate", "mti", "--link", emu_link.to_str().unwrap()]);
    wait_for(&emu_link);
    let mut cap = spawn(&[
        "capture-serial",
        "--port",
        emu_link.to_str().unwrap(),
        "--out",
        mcap_path.to_str().unwrap(),
        "--link",
        cap_link.to_str().unwrap(),
    ]);
    wait_for(&cap_link);
    let out = run_bounded(&[
        "read",
        "mti",
        "--port",
        cap_link.to_str().unwrap(),
        "--count",
        "20",
    ]);
    assert!(
        out.status.success(),
        "read through the capture: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), 20);
    assert!(
        cap.stop(Duration::from_secs(10)),
        "capture-serial exits 0 on Ctrl-C"
    );

    let bytes = std::fs::read(&mcap_path).expect("the capture file");
    let (mut rx, mut tx) = (Vec::new(), Vec::new());
    let (mut rx_chunks, mut tx_chunks) = (0, 0);
    let mut last_ns = 0;
    for m in mcap::MessageStream::new(&bytes).expect("mcap header") {
        let m = m.expect("a complete, finalised capture");
        let topic = m.channel.topic.as_str();
        if topic != "/raw/serial/rx" && topic != "/raw/serial/tx" {
            continue;
        }
        let f = pb::RawFrame::decode(&*m.data).expect("a RawFrame");
        assert_eq!(f.device, "serial");
        assert_eq!(f.transport, "serial");
        assert_eq!(f.peer, emu_link.to_str().unwrap());
        assert!(!f.data.is_empty());
        assert!(f.monotonic_ns >= last_ns, "monotonic time never goes back");
        last_ns = f.monotonic_ns;
        match f.direction() {
            pb::Direction::Rx => {
                assert_eq!(topic, "/raw/serial/rx");
                rx_chunks += 1;
                rx.extend_from_slice(&f.data);
            }
            pb::Direction::Tx => {
                assert_eq!(topic, "/raw/serial/tx");
                tx_chunks += 1;
                tx.extend_from_slice(&f.data);
            }
            pb::Direction::Unspecified => panic!("direction unset"),
        }
    }
    assert!(
        rx_chunks > 0 && tx_chunks > 0,
        "rx {rx_chunks}, tx {tx_chunks}"
    );

    // Device → client: the MTData2 stream the reader printed (at least its 20 samples).
    let mut framer = Framer::new();
    let mut mtdata2 = 0;
    framer.push_all(&rx, |f| {
        if f.message_id == MessageId::MtData2 {
            let m = MtData2::decode(&f.payload).expect("valid MTData2 payload");
            assert!(!m.items.is_empty());
            mtdata2 += 1;
        }
    });
    assert!(mtdata2 >= 20, "{mtdata2} MTData2 frames recorded");
    assert_eq!(framer.stats().bad_checksums, 0);

    // Client → device: the driver's requests, starting with GoToConfig.
    let mut framer = Framer::new();
    let mut ids = Vec::new();
    framer.push_all(&tx, |f| ids.push(f.message_id));
    assert!(ids.contains(&MessageId::GoToConfig), "{ids:?}");
    assert!(ids.contains(&MessageId::GoToMeasurement), "{ids:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
