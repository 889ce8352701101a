//! Shared set-up of the capture tests: a short closed-loop transport run against in-process
//! Sawyer and Net F/T emulators on ephemeral ports.

use std::path::Path;
use std::time::Duration;

use bridge::experiment::{RunOptions, RunReport, run};
use drivers::netft::{NetFtEmulator, NetFtEmulatorConfig, SharedWrench};
use drivers::sawyer::{SawyerEmulator, SawyerEmulatorConfig};

/// Runs the transport loop for 1.5 s (50 Hz) with a push in the middle, recording into `path`
/// with the configuration named `config_name`; returns the report.
pub fn closed_loop_capture(path: &Path, config_name: &str) -> RunReport {
    let io = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let force = SharedWrench::new([0.0; 6]);
    let (robot, netft) = io.block_on(async {
        let robot = SawyerEmulator::start(SawyerEmulatorConfig::default())
            .await
            .unwrap();
        let netft = NetFtEmulator::start(NetFtEmulatorConfig::default(), Box::new(force.clone()))
            .await
            .unwrap();
        (robot, netft)
    });
    let text = format!(
        "[robot.sawyer]\naddress = \"{}\"\njoint_state_rate_hz = 100\n[sensors.netft]\ntransport = \"udp\"\naddress = \"127.0.0.1\"\nrdt_port = {}\ntcp_port = {}\nhttp_port = {}\nbias_on_start = false\n[controller.transport]\n[realtime]\nperiod_ms = 20.0\n[capture]\nchannels = [\"cycles\", \"signals\", \"timing\"]\n",
        robot.addr(),
        netft.rdt_addr().port(),
        netft.tcp_addr().port(),
        netft.http_addr().port(),
    );
    let loaded = bridge::config::LoadedConfig {
        path: config_name.into(),
        config: bridge::config::parse(config_name, &text).unwrap(),
        text,
    };
    let opts = RunOptions {
        seconds: Some(1.5),
        handle_signals: false,
        capture_path: Some(path.to_owned()),
        command_line: "test".into(),
        ..RunOptions::default()
    };
    let runner = std::thread::spawn(move || run(&loaded, opts));
    std::thread::sleep(Duration::from_millis(500));
    force.set([1.0, 0.3, 0.0, 0.0, 0.0, 0.02]);
    std::thread::sleep(Duration::from_millis(100));
    force.set([0.0; 6]);
    let report = runner.join().unwrap().unwrap();
    drop(robot);
    drop(netft);
    report
}
