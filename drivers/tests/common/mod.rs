//! Helpers shared by the interop tests against real third-party Franka peers
//! (`franka_interop.rs`, `franka_sim_interop.rs`) and `examples/franka_bench.rs`: the peers' venvs, the skip convention, running
//! a test body inside a private network namespace, and running a peer script with a timeout.
//!
//! libfranka, franka-rs and franka-sim always use ports 1337/1338, so each test re-runs itself
//! inside a private network namespace (`unshare --net`, `lo` up) when it can; otherwise it uses
//! a loopback address of its own (127.77.x.y). A missing venv FAILS the test, unless
//! `HRC_SKIP_INTEROP=1`, in which case it prints "skipped: ..." and returns.

#![allow(dead_code)] // each test binary uses its own subset

pub mod rerun;

use std::io::Read;
use std::net::{IpAddr, Ipv4Addr};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const NETNS_ENV: &str = "HRC_FRANKA_NETNS";

/// The workspace root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_default()
}

/// A peer venv: `<repo>/<dir>/bin/python`, created by `bash <setup>`.
#[derive(Debug, Clone, Copy)]
pub struct Venv {
    /// The venv directory under the repo root.
    pub dir: &'static str,
    /// The script that creates it.
    pub setup: &'static str,
}

/// `.venv-franka`: pylibfranka, panda-python, franka-rs.
pub const FRANKA_PEERS: Venv = Venv {
    dir: ".venv-franka",
    setup: "scripts/peers/franka/setup.sh",
};

/// `.venv-franka-sim`: franka-sim (numpy 1.26.4 pin) and the FR3 MJCF.
pub const FRANKA_SIM: Venv = Venv {
    dir: ".venv-franka-sim",
    setup: "scripts/peers/franka-sim/setup.sh",
};

/// The venv's python if `module` imports there, or the reason it cannot be used.
pub fn venv_python(venv: Venv, module: &str) -> Result<PathBuf, String> {
    let py = repo_root().join(venv.dir).join("bin/python");
    if !py.exists() {
        return Err(format!(
            "{} is missing; run `bash {}`",
            py.display(),
            venv.setup
        ));
    }
    let ok = Command::new(&py)
        .args(["-c", &format!("import {module}")])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !ok {
        return Err(format!(
            "python module {module} is not installed in {}; run `bash {}`",
            py.display(),
            venv.setup
        ));
    }
    Ok(py)
}

/// Returns the python to use, or `None` after printing "skipped" (only with HRC_SKIP_INTEROP=1).
pub fn require_peer_in(venv: Venv, module: &str) -> Option<PathBuf> {
    match venv_python(venv, module) {
        Ok(p) => Some(p),
        Err(why) => {
            if std::env::var("HRC_SKIP_INTEROP").as_deref() == Ok("1") {
                rerun::skipped(&format!("{why} (HRC_SKIP_INTEROP=1)"));
                None
            } else {
                panic!("interop peer unavailable: {why}. Set HRC_SKIP_INTEROP=1 to skip.");
            }
        }
    }
}

/// [`require_peer_in`] for the `.venv-franka` peers.
pub fn require_peer(module: &str) -> Option<PathBuf> {
    require_peer_in(FRANKA_PEERS, module)
}

/// True if this process may create a network namespace (`unshare --net`).
pub fn unshare_works() -> bool {
    Command::new("unshare")
        .args(["--net", "true"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// `program` to run in a new private network namespace with `lo` up; add its arguments.
pub fn in_netns(program: &Path) -> Command {
    let mut c = Command::new("unshare");
    c.args([
        "--net",
        "--",
        "sh",
        "-c",
        "ip link set lo up && exec \"$@\"",
        "sh",
    ])
    .arg(program);
    c
}

/// Runs `test` in a private network namespace by re-executing this test binary there.
/// Returns `Some(ip)` when the caller should run the body itself (inside the namespace, or
/// with a private loopback address when namespaces are unavailable), `None` when the
/// re-executed child already ran it (and passed).
pub fn in_private_network(test: &str) -> Option<IpAddr> {
    if std::env::var(NETNS_ENV).as_deref() == Ok("1") {
        return Some(IpAddr::V4(Ipv4Addr::LOCALHOST));
    }
    if !unshare_works() {
        let pid = std::process::id();
        let ip = Ipv4Addr::new(127, 77, (pid >> 8) as u8, (pid as u8).max(2));
        println!("note: unshare --net unavailable; using {ip} on the host loopback");
        return Some(IpAddr::V4(ip));
    }
    let exe = std::env::current_exe().expect("test binary path");
    let out = in_netns(&exe)
        .args(["--exact", test, "--nocapture", "--test-threads=1"])
        .env(NETNS_ENV, "1")
        .output()
        .expect("run test in namespace");
    print!("{}", String::from_utf8_lossy(&out.stdout));
    eprint!("{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        out.status.success(),
        "{test} failed inside the network namespace"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("1 passed"),
        "{test}: the namespaced run did not execute the test"
    );
    None
}

/// Runs `dir/script` with a hard 60 s timeout; returns (exit ok, last JSON line of stdout, stderr).
pub fn run_script(
    py: &Path,
    dir: &str,
    script: &str,
    args: &[&str],
) -> (bool, serde_json::Value, String) {
    let path = repo_root().join(dir).join(script);
    let mut child = Command::new(py)
        .arg(&path)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn python");
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{script} hung for 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stdout = String::new();
    let mut stderr = String::new();
    if let Some(mut o) = child.stdout.take() {
        let _ = o.read_to_string(&mut stdout);
    }
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut stderr);
    }
    println!("{script} {args:?}: {}", stdout.trim());
    let json = stdout
        .lines()
        .rev()
        .find_map(|l| serde_json::from_str(l).ok())
        .unwrap_or(serde_json::Value::Null);
    (status.success(), json, stderr)
}

/// [`run_script`] for the scripts in `scripts/peers/franka`.
pub fn run_peer(py: &Path, script: &str, args: &[&str]) -> (bool, serde_json::Value, String) {
    run_script(py, "scripts/peers/franka", script, args)
}

/// A peer server process, killed by its own PID with SIGKILL when dropped (franka-sim ignores
/// SIGTERM).
#[derive(Debug)]
pub struct PeerServer {
    /// The child process.
    pub child: Child,
}

impl PeerServer {
    /// The server's PID.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }
}

impl Drop for PeerServer {
    fn drop(&mut self) {
        // Child::kill sends SIGKILL to this child's PID only.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
