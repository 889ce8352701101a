//! Real third-party Net F/T clients against our emulator: PyPI `NetFT` 2.0.1 (its CLI) and
//! `pynetft` 2.1.3, installed by `scripts/peers/netft/setup.sh` into `.venv-netft/`.
//!
//! The clients use the sensor's standard ports (NetFT hard-codes 49152), so each test runs the
//! emulator and the peer inside a private network namespace (`unshare(CLONE_NEWNET)` on a
//! dedicated thread, then `ip link set lo up`; needs root): the ports are free and nothing
//! leaves loopback. Without the venv (or the namespace) the tests fail with the reason, unless
//! `HRC_SKIP_INTEROP=1`, in which case they print `skipped: ...`.

#[path = "common/rerun.rs"]
mod rerun;

use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;
use std::time::Duration;

use drivers::netft::{ConstantWrench, NetFtEmulator, NetFtEmulatorConfig, SensorModel};
use protocol::netft::rdt::{RdtCommand, RdtRecord, SampleCount};

/// The constant part of the wrench (N, N·m); seeded noise on top makes every record distinct.
const WRENCH: [f64; 6] = [1.5, -2.0, 9.81, 0.1, -0.2, 0.3];
/// Noise standard deviation: 0.01 N and 0.001 N·m (1e4 and 1e3 counts).
const NOISE: [f64; 6] = [0.01, 0.01, 0.01, 0.001, 0.001, 0.001];

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The venv's python, or why it is not usable.
fn venv_python() -> Result<PathBuf, String> {
    let venv = repo_root().join(".venv-netft");
    let python = venv.join("bin/python");
    let cli = venv.join("bin/NetFT");
    if !python.exists() || !cli.exists() {
        return Err(format!(
            "Net F/T peer venv missing at {} (run `bash scripts/peers/netft/setup.sh`)",
            venv.display()
        ));
    }
    Ok(python)
}

/// Fails with `why`, or prints `skipped: why` when HRC_SKIP_INTEROP=1.
fn unavailable(why: &str) {
    if std::env::var("HRC_SKIP_INTEROP").as_deref() == Ok("1") {
        rerun::skipped(&format!("{why} (HRC_SKIP_INTEROP=1)"));
    } else {
        panic!("{why}; set HRC_SKIP_INTEROP=1 to skip the interop tests explicitly");
    }
}

/// Runs `body` on a thread in a fresh network namespace with loopback up.
fn in_private_netns<F, Fut>(body: F) -> Result<(), String>
where
    F: FnOnce() -> Fut + Send + 'static,
    Fut: std::future::Future<Output = ()>,
{
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), String>>();
    let handle = std::thread::spawn(move || {
        // SAFETY: unshare only changes this thread's network namespace; no memory is touched.
        let rc = unsafe { libc::unshare(libc::CLONE_NEWNET) };
        if rc != 0 {
            let _ = ready_tx.send(Err(format!(
                "unshare(CLONE_NEWNET) failed: {} (needs root)",
                std::io::Error::last_os_error()
            )));
            return;
        }
        match std::process::Command::new("ip")
            .args(["link", "set", "lo", "up"])
            .status()
        {
            Ok(s) if s.success() => {}
            other => {
                let _ = ready_tx.send(Err(format!("`ip link set lo up` failed: {other:?}")));
                return;
            }
        }
        let _ = ready_tx.send(Ok(()));
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("runtime");
        rt.block_on(body());
    });
    let ready = ready_rx
        .recv()
        .map_err(|_| "namespace thread died".to_owned())?;
    let joined = handle.join();
    ready?;
    if let Err(panic) = joined {
        std::panic::resume_unwind(panic);
    }
    Ok(())
}

async fn start_emulator() -> NetFtEmulator {
    let config = NetFtEmulatorConfig {
        sensor: SensorModel {
            filter_cutoff_hz: 0.0,
            noise_std: NOISE,
            seed: 42,
            ..SensorModel::default()
        },
        ..NetFtEmulatorConfig::standard_ports(IpAddr::V4(Ipv4Addr::LOCALHOST))
    };
    NetFtEmulator::start(config, Box::new(ConstantWrench(WRENCH)))
        .await
        .expect("emulator on the standard ports")
}

async fn run(python: &PathBuf, args: &[&str]) -> String {
    let out = tokio::time::timeout(
        Duration::from_secs(20),
        tokio::process::Command::new(python)
            .args(args)
            .kill_on_drop(true)
            .output(),
    )
    .await
    .unwrap_or_else(|_| panic!("{args:?} timed out"))
    .expect("peer runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{args:?} failed: {:?}\nstdout: {stdout}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// Lines like `[1, -2, 3.0]` as numbers.
fn parse_lists(stdout: &str) -> Vec<Vec<f64>> {
    stdout
        .lines()
        .filter(|l| l.starts_with('['))
        .map(|l| {
            l.trim_matches(|c| c == '[' || c == ']')
                .split(',')
                .map(|v| v.trim().parse::<f64>().expect("number"))
                .collect()
        })
        .collect()
}

fn counts(r: &RdtRecord) -> Vec<f64> {
    r.counts.iter().map(|&c| f64::from(c)).collect()
}

fn last_request_counts(emu: &NetFtEmulator) -> Vec<(RdtCommand, u32)> {
    emu.requests()
        .iter()
        .map(|r| (r.request.command, r.request.sample_count.to_wire()))
        .collect()
}

#[test]
fn netft_cli_reads_what_the_emulator_sends() {
    let python = match venv_python() {
        Ok(p) => p,
        Err(why) => return unavailable(&why),
    };
    let cli = repo_root().join(".venv-netft/bin/NetFT");
    let cli = cli.to_string_lossy().into_owned();
    let result = in_private_netns(move || async move {
        let emu = start_emulator().await;
        let ip = "127.0.0.1";

        // Single read: one request for 1 record, the six raw counts printed.
        let out = run(&python, &[&cli, ip]).await;
        let lines = parse_lists(&out);
        let sent = emu.sent_records();
        assert_eq!(lines.len(), 1, "{out}");
        assert_eq!(lines[0], counts(sent.last().unwrap()));
        assert_eq!(
            last_request_counts(&emu),
            vec![(RdtCommand::StartRealtime, 1)]
        );

        // -s 5: a counted request; the five records of that stream, in order.
        let out = run(&python, &[&cli, ip, "-s", "5"]).await;
        let lines = parse_lists(&out);
        let sent = emu.sent_records();
        let tail: Vec<Vec<f64>> = sent[sent.len() - 5..].iter().map(counts).collect();
        assert_eq!(lines, tail);
        assert_eq!(
            sent[sent.len() - 5..]
                .iter()
                .map(|r| r.rdt_sequence)
                .collect::<Vec<_>>(),
            vec![1, 2, 3, 4, 5]
        );
        assert_eq!(
            last_request_counts(&emu).last(),
            Some(&(RdtCommand::StartRealtime, 5))
        );

        // -f -s 3: force counts only.
        let out = run(&python, &[&cli, ip, "-f", "-s", "3"]).await;
        let lines = parse_lists(&out);
        let sent = emu.sent_records();
        let tail: Vec<Vec<f64>> = sent[sent.len() - 3..]
            .iter()
            .map(|r| counts(r)[..3].to_vec())
            .collect();
        assert_eq!(lines, tail);

        // -m 10 -s 2: tare with the mean of 10 records, then two records minus that mean.
        let out = run(&python, &[&cli, ip, "-m", "10", "-s", "2"]).await;
        let lines = parse_lists(&out);
        let sent = emu.sent_records();
        let window = &sent[sent.len() - 12..];
        let mut mean = [0.0f64; 6];
        for r in &window[..10] {
            for (m, c) in mean.iter_mut().zip(&r.counts) {
                *m += f64::from(*c) / 10.0;
            }
        }
        assert_eq!(lines.len(), 2, "{out}");
        for (line, r) in lines.iter().zip(&window[10..]) {
            for axis in 0..6 {
                let want = f64::from(r.counts[axis]) - mean[axis];
                assert!(
                    (line[axis] - want).abs() < 1e-3,
                    "axis {axis}: {} vs {want}",
                    line[axis]
                );
                // Tared values are noise-sized: within 6 sigma of the mean.
                assert!(want.abs() < 6.0 * NOISE[axis] * 1e6 * 1.5);
            }
        }
        let reqs = last_request_counts(&emu);
        assert_eq!(
            reqs[reqs.len() - 2..],
            [
                (RdtCommand::StartRealtime, 10),
                (RdtCommand::StartRealtime, 2)
            ]
        );
        // NetFT never sends stop, bias or latch commands.
        assert!(reqs.iter().all(|(c, _)| *c == RdtCommand::StartRealtime));
    });
    if let Err(why) = result {
        unavailable(&why);
    }
}

#[test]
fn pynetft_discovers_streams_biases_and_stops() {
    let python = match venv_python() {
        Ok(p) => p,
        Err(why) => return unavailable(&why),
    };
    let script = repo_root().join("scripts/peers/netft/pynetft_peer.py");
    let script = script.to_string_lossy().into_owned();
    let result = in_private_netns(move || async move {
        let emu = start_emulator().await;
        let out = run(&python, &[&script, "127.0.0.1", "80", "49152", "20"]).await;
        let lines: Vec<serde_json::Value> = out
            .lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}")))
            .collect();
        assert_eq!(lines.last().unwrap()["done"], true, "{out}");
        let sent = emu.sent_records();
        let samples: Vec<&serde_json::Value> =
            lines.iter().filter(|l| l.get("phase").is_some()).collect();
        assert_eq!(samples.len(), 40);
        for s in &samples {
            let raw: Vec<i32> = s["raw"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_i64().unwrap() as i32)
                .collect();
            let ft_sequence = s["ft_sequence"].as_u64().unwrap() as u32;
            let rdt_sequence = s["rdt_sequence"].as_u64().unwrap() as u32;
            // Every sample is a record the emulator sent, unchanged.
            assert!(
                sent.iter().any(|r| r.counts[..] == raw[..]
                    && r.ft_sequence == ft_sequence
                    && r.rdt_sequence == rdt_sequence),
                "sample not sent by the emulator: {s}"
            );
            // Scaled with the calibration discovered over HTTP (1e6 counts per N and N·m).
            let force = s["force"].as_array().unwrap();
            let torque = s["torque"].as_array().unwrap();
            for axis in 0..3 {
                let f = force[axis].as_f64().unwrap();
                let t = torque[axis].as_f64().unwrap();
                assert!((f - f64::from(raw[axis]) / 1e6).abs() < 1e-9);
                assert!((t - f64::from(raw[axis + 3]) / 1e6).abs() < 1e-9);
            }
            if s["phase"] == "before" {
                for axis in 0..3 {
                    let f = force[axis].as_f64().unwrap();
                    assert!((f - WRENCH[axis]).abs() < 6.0 * NOISE[axis], "{s}");
                }
            } else {
                // After the device bias every axis reads about zero.
                for axis in 0..3 {
                    let f = force[axis].as_f64().unwrap();
                    assert!(f.abs() < 9.0 * NOISE[axis], "{s}");
                }
            }
            assert_eq!(s["status"], 0);
        }
        let health = &lines.iter().find(|l| l.get("health").is_some()).unwrap()["health"];
        assert_eq!(health["lost_count"], 0, "{health}");
        assert_eq!(health["malformed_count"], 0, "{health}");

        tokio::time::sleep(Duration::from_millis(100)).await;
        let reqs = last_request_counts(&emu);
        assert_eq!(
            reqs.first(),
            Some(&(RdtCommand::StartRealtime, 0)),
            "{reqs:?}"
        );
        let bias = reqs
            .iter()
            .position(|(c, _)| *c == RdtCommand::SetSoftwareBias)
            .expect("bias sent");
        assert_eq!(reqs.get(bias + 1), Some(&(RdtCommand::StartRealtime, 0)));
        assert_eq!(
            reqs.last(),
            Some(&(RdtCommand::Stop, 0)),
            "stop on close: {reqs:?}"
        );
        assert!(emu.stats().http_requests >= 1, "HTTP discovery");
        let stop_at = emu.requests().last().unwrap().at_s;
        let sent_after = emu.stats().records_sent;
        tokio::time::sleep(Duration::from_millis(50)).await;
        assert_eq!(
            emu.stats().records_sent,
            sent_after,
            "stream stopped at {stop_at}"
        );
        assert_eq!(SampleCount::from_wire(0), SampleCount::Infinite);
    });
    if let Err(why) = result {
        unavailable(&why);
    }
}
