//! `bridge run` of the handover with no Awinda station at `sensors.mtw.port`: the port and
//! what to check are said once (the driver's log line, then the final error), the retries stay
//! quiet, and after `sensors.mtw.start_timeout_s` the run gives up with exit code 2 (did not
//! start), not after a fixed wait.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use bridge::experiment::handover::demo::HANDOVER_CONFIG;

const PORT: &str = "/dev/ttyUSB-bridge-test-no-station";

/// The emulated handover configuration with the station at `PORT` and `start_timeout_s`.
fn config(dir: &std::path::Path, start_timeout: &str) -> std::path::PathBuf {
    let mut text = String::new();
    for line in HANDOVER_CONFIG.lines() {
        if line.starts_with("port = ") && text.ends_with("[sensors.mtw]\n") {
            text.push_str(&format!("port = \"{PORT}\"\n"));
            text.push_str(&format!("start_timeout_s = {start_timeout}\n"));
        } else {
            text.push_str(line);
            text.push('\n');
        }
    }
    assert!(
        text.contains(PORT),
        "the configuration has [sensors.mtw] port"
    );
    let path = dir.join(format!("no-station-{start_timeout}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn run(config: &std::path::Path) -> (Option<i32>, String, Duration) {
    let started = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args(["run", "--config", config.to_str().unwrap()])
        .stdin(Stdio::null())
        .output()
        .expect("running bridge");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        started.elapsed(),
    )
}

#[test]
fn a_missing_station_is_said_once_and_the_run_exits_2_after_the_start_timeout() {
    let dir = std::env::temp_dir().join(format!("bridge-no-station-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (code, err, elapsed) = run(&config(&dir, "1.5"));
    println!("{err}");
    assert_eq!(code, Some(2), "{err}");
    // 1.5 s of retries (backoff 0.1 → 0.8 s), not the 20 s default.
    assert!(
        elapsed >= Duration::from_millis(1500) && elapsed < Duration::from_secs(8),
        "{elapsed:?}"
    );
    let explained = format!("serial port {PORT} does not exist. Check");
    let naming: Vec<&str> = err.lines().filter(|l| l.contains(PORT)).collect();
    // The driver's line and the final error, nothing per retry.
    assert_eq!(naming.len(), 2, "{err}");
    assert!(naming.iter().all(|l| l.contains(&explained)), "{err}");
    assert!(
        naming[0].contains("retrying for up to 1.5s"),
        "{}",
        naming[0]
    );
    assert!(
        naming[0].contains("bridge emulate mtw --link PATH"),
        "{}",
        naming[0]
    );
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.starts_with(&format!(
            "error: MTw station on {PORT}: gave up after the start timeout of 1.5s"
        )),
        "{last}"
    );

    // A negative timeout is a configuration error, named.
    let (code, err, _) = run(&config(&dir, "-1"));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("sensors.mtw.start_timeout_s"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
