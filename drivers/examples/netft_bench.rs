//! Net F/T at 7000 Hz on loopback: records lost and process CPU of our driver, side by side
//! with PyPI `pynetft` 2.1.3 receiving the same stream from the same emulator (consecutive
//! runs, alternating). A figure, not a test (docs/benchmarks.md "Net F/T 7 kHz").
//!
//! ```text
//! cargo run --release -p drivers --example netft_bench [-- --seconds 10 --rate 7000 --rounds 2]
//! ```
//!
//! This process runs the emulator. Each client runs in a process of its own so its CPU time
//! is its own: our driver in a child of this example (`--driver ...`, a current-thread tokio
//! runtime consuming every published sample), pynetft via
//! `scripts/peers/netft/pynetft_bench.py` in `<repo>/.venv-netft` (or `HRC_NETFT_PYTHON`;
//! set up by `scripts/peers/netft/setup.sh`). Both measure over the same window: from the
//! first sample, `--seconds` long, CPU from `getrusage(RUSAGE_SELF)` (all threads).

mod bench_util;

use bench_util::{arg, cpu_times};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use drivers::netft::{
    CalibrationFrom, ConstantWrench, NetFtDriver, NetFtDriverConfig, NetFtEmulator,
    NetFtEmulatorConfig, SensorModel,
};

/// Child mode: our driver against the emulator at `ip` for `seconds`; prints one JSON line.
fn run_driver(ip: IpAddr, rdt: u16, tcp: u16, http: u16, seconds: f64) -> Result<(), String> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    rt.block_on(async move {
        let config = NetFtDriverConfig {
            rdt_port: rdt,
            tcp_port: tcp,
            http_port: http,
            calibration: CalibrationFrom::Http,
            restart_timeout: Duration::from_millis(200),
            ..NetFtDriverConfig::new(ip)
        };
        let mut driver = NetFtDriver::connect(config)
            .await
            .map_err(|e| format!("connect: {e}"))?;
        tokio::time::timeout(Duration::from_secs(3), driver.next_sample())
            .await
            .map_err(|_| "no first sample".to_owned())?
            .map_err(|e| e.to_string())?;
        let s0 = driver.stats();
        let (u0, y0) = cpu_times();
        let t0 = Instant::now();
        let end = tokio::time::Instant::now() + Duration::from_secs_f64(seconds);
        let (mut seen, mut first, mut last) = (0u64, None, 0u32);
        while let Ok(r) = tokio::time::timeout_at(end, driver.next_sample()).await {
            let s = r.map_err(|e| e.to_string())?;
            seen += 1;
            first.get_or_insert(s.rdt_sequence);
            last = s.rdt_sequence;
        }
        let wall = t0.elapsed().as_secs_f64();
        let (u1, y1) = cpu_times();
        let s1 = driver.stats();
        driver.close().await.map_err(|e| e.to_string())?;
        println!(
            "{{\"client\": \"drivers::netft\", \"wall_s\": {wall}, \"cpu_user_s\": {}, \
             \"cpu_sys_s\": {}, \"received\": {}, \"lost\": {}, \"out_of_order\": {}, \
             \"seen_by_consumer\": {seen}, \"first_rdt_sequence\": {}, \
             \"last_rdt_sequence\": {last}, \"restarts\": {}, \"malformed\": {}}}",
            u1 - u0,
            y1 - y0,
            s1.records - s0.records,
            s1.lost - s0.lost,
            s1.duplicates_or_reordered - s0.duplicates_or_reordered,
            first.unwrap_or(0),
            s1.restarts - s0.restarts,
            s1.malformed - s0.malformed,
        );
        Ok(())
    })
}

/// One client run as a child process; returns its JSON line and the emulator's records sent.
fn run_child(
    what: &str,
    mut cmd: Command,
    emu: &NetFtEmulator,
    rt: &tokio::runtime::Runtime,
) -> Result<(String, u64, f64), String> {
    let sent0 = emu.stats().records_sent;
    let (u0, y0) = cpu_times();
    let out = rt
        .block_on(async { tokio::task::spawn_blocking(move || cmd.output()).await })
        .map_err(|e| e.to_string())?
        .map_err(|e| format!("{what}: {e}"))?;
    let (u1, y1) = cpu_times();
    let sent = emu.stats().records_sent - sent0;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        return Err(format!(
            "{what} failed ({}): {stdout}{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let line = stdout
        .lines()
        .rfind(|l| l.starts_with('{'))
        .ok_or_else(|| format!("{what}: no JSON in {stdout:?}"))?
        .to_owned();
    Ok((line, sent, (u1 - u0) + (y1 - y0)))
}

fn field(json: &str, key: &str) -> f64 {
    serde_json::from_str::<serde_json::Value>(json)
        .ok()
        .and_then(|v| v.get(key).and_then(serde_json::Value::as_f64))
        .unwrap_or(f64::NAN)
}

fn pynetft_python() -> Result<PathBuf, String> {
    let py = std::env::var_os("HRC_NETFT_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv-netft/bin/python"));
    if py.exists() {
        Ok(py)
    } else {
        Err(format!(
            "{} missing (run `bash scripts/peers/netft/setup.sh`)",
            py.display()
        ))
    }
}

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let seconds: f64 = arg(&args, "--seconds", 10.0);
    if let Some(i) = args.iter().position(|a| a == "--driver") {
        let p = |k: usize| -> Result<String, String> {
            args.get(i + k)
                .cloned()
                .ok_or_else(|| "--driver IP RDT TCP HTTP".to_owned())
        };
        let ip: IpAddr = p(1)?.parse().map_err(|e| format!("ip: {e}"))?;
        let port = |k| -> Result<u16, String> { p(k)?.parse().map_err(|e| format!("port: {e}")) };
        return run_driver(ip, port(2)?, port(3)?, port(4)?, seconds);
    }
    let rate: u32 = arg(&args, "--rate", 7000);
    let rounds: u32 = arg(&args, "--rounds", 1);

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    let config = NetFtEmulatorConfig {
        rdt_rate_hz: rate,
        sensor: SensorModel {
            noise_std: [0.01, 0.01, 0.01, 0.001, 0.001, 0.001],
            seed: 7,
            ..SensorModel::default()
        },
        ..NetFtEmulatorConfig::default()
    };
    let emu = rt
        .block_on(NetFtEmulator::start(
            config,
            Box::new(ConstantWrench([1.5, -2.0, 9.81, 0.1, -0.2, 0.3])),
        ))
        .map_err(|e| e.to_string())?;
    let (rdt, tcp, http): (SocketAddr, SocketAddr, SocketAddr) =
        (emu.rdt_addr(), emu.tcp_addr(), emu.http_addr());
    let ip = IpAddr::V4(Ipv4Addr::LOCALHOST);
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let python = pynetft_python();
    println!(
        "Net F/T emulator at {rate} Hz on {ip} (RDT {}, TCP {}, HTTP {}); {seconds} s per run, {rounds} round(s)",
        rdt.port(),
        tcp.port(),
        http.port()
    );
    let mut rows = Vec::new();
    for round in 1..=rounds {
        let mut ours = Command::new(&exe);
        ours.args([
            "--seconds",
            &seconds.to_string(),
            "--driver",
            &ip.to_string(),
        ])
        .args([rdt.port(), tcp.port(), http.port()].map(|p| p.to_string()));
        rows.push((round, run_child("our driver", ours, &emu, &rt)?));
        match &python {
            Ok(py) => {
                let mut peer = Command::new(py);
                peer.arg(repo_root().join("scripts/peers/netft/pynetft_bench.py"))
                    .arg(ip.to_string())
                    .args([http.port(), rdt.port()].map(|p| p.to_string()))
                    .arg(seconds.to_string());
                rows.push((round, run_child("pynetft", peer, &emu, &rt)?));
            }
            Err(why) => println!("pynetft side SKIPPED: {why}"),
        }
    }
    println!(
        "\n| round | client | window (s) | received | lost | seen by consumer | CPU user+sys (s) | CPU % of one core | emulator sent (whole run) | emulator CPU (s) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (round, (json, sent, emu_cpu)) in &rows {
        let name = serde_json::from_str::<serde_json::Value>(json)
            .ok()
            .and_then(|v| v.get("client").and_then(|c| c.as_str().map(str::to_owned)))
            .unwrap_or_default();
        let wall = field(json, "wall_s");
        let cpu = field(json, "cpu_user_s") + field(json, "cpu_sys_s");
        let seen = field(json, "seen_by_consumer").max(field(json, "seen_by_python"));
        println!(
            "| {round} | {name} | {wall:.2} | {} | {} | {seen} | {cpu:.3} | {:.1} | {sent} | {emu_cpu:.2} |",
            field(json, "received"),
            field(json, "lost"),
            100.0 * cpu / wall,
        );
    }
    println!("\nraw:");
    for (_, (json, _, _)) in &rows {
        println!("{json}");
    }
    Ok(())
}
