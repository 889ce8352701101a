//! `bridge emulate mti|mtw` and `bridge read mti|awinda` as child processes: the reader's JSON
//! lines are finite unit quaternions with increasing timestamps, for every MTw.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Kills (SIGINT, then SIGKILL) the child when dropped, so a failing test leaves nothing behind.
struct ChildGuard(Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Ok(pid) = i32::try_from(self.0.id()) {
            // SAFETY: sending a signal to our own child process.
            unsafe { libc::kill(pid, libc::SIGINT) };
        }
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bridge-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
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

/// Runs `bridge` to completion, failing the test after 60 s.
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

fn json_lines(out: &Output) -> Vec<serde_json::Value> {
    assert!(
        out.status.success(),
        "exit {:?}, stderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

fn numbers<const N: usize>(v: &serde_json::Value) -> [f64; N] {
    let a = v.as_array().expect("an array");
    assert_eq!(a.len(), N);
    std::array::from_fn(|i| a[i].as_f64().expect("a number"))
}

fn assert_unit_quaternion(q: [f64; 4]) {
    assert!(q.iter().all(|c| c.is_finite()), "{q:?}");
    let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    assert!((norm - 1.0).abs() < 1e-3, "norm {norm} of {q:?}");
}

#[test]
fn read_mti_prints_timestamped_unit_quaternions() {
    let dir = tmp_dir("mti");
    let link = dir.join("mti");
    let _emu = spawn(&[
        "emulate",
        "mti",
        "--link",
        link.to_str().unwrap(),
        "--seed",
        "3",
    ]);
    wait_for(&link);
    let out = run_bounded(&[
        "read",
        "mti",
        "--port",
        link.to_str().unwrap(),
        "--count",
        "20",
    ]);
    let lines = json_lines(&out);
    assert_eq!(lines.len(), 20, "one line per sample");
    let mut last_t = None;
    for l in &lines {
        assert_unit_quaternion(numbers::<4>(&l["quaternion"]));
        let e = numbers::<3>(&l["euler_deg"]);
        assert!(e.iter().all(|a| a.is_finite() && a.abs() <= 180.0), "{e:?}");
        let t = l["t_ns"].as_u64().expect("t_ns");
        if let Some(p) = last_t {
            assert!(t > p, "timestamps increase: {p} then {t}");
        }
        last_t = Some(t);
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("\"samples\":20"), "stats line: {stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn read_awinda_prints_every_mtw() {
    let dir = tmp_dir("mtw");
    let link = dir.join("station");
    let _emu = spawn(&[
        "emulate",
        "mtw",
        "--mode",
        "station",
        "--mtws",
        "2",
        "--link",
        link.to_str().unwrap(),
    ]);
    wait_for(&link);
    let out = run_bounded(&[
        "read",
        "awinda",
        "--port",
        link.to_str().unwrap(),
        "--channel",
        "19",
        "--mtws",
        "2",
        "--count",
        "40",
        "--calibrate-after",
        "0.05",
    ]);
    let lines = json_lines(&out);
    assert!(lines.len() >= 40, "{} lines", lines.len());
    let mut last_t: BTreeMap<u64, u64> = BTreeMap::new();
    let mut calibrated = 0;
    for l in &lines {
        assert_unit_quaternion(numbers::<4>(&l["quaternion"]));
        let id = l["device_id"].as_u64().expect("device_id");
        let t = l["t_ns"].as_u64().expect("t_ns");
        if let Some(p) = last_t.insert(id, t) {
            assert!(t > p, "MTw {id:#x}: timestamps increase: {p} then {t}");
        }
        if !l["relative_euler_deg"].is_null() {
            let e = numbers::<3>(&l["relative_euler_deg"]);
            assert!(e.iter().all(|a| a.is_finite()), "{e:?}");
            calibrated += 1;
        }
    }
    assert_eq!(last_t.len(), 2, "both MTws report: {:?}", last_t.keys());
    assert!(
        calibrated > 0,
        "calibration after 0.05 s gave relative angles"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
