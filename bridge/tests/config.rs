//! `bridge run` configuration: the shipped files load, and bad files give errors that name the
//! file, the field and the reason.

use std::path::PathBuf;

use bridge::config::{self, CaptureChannel, ConfigError, RobotConfig};

fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("configs")
        .join(name)
}

const GOOD: &str = r#"
[robot.sawyer]
address = "127.0.0.1:45000"

[sensors.netft]
transport = "udp"
address = "127.0.0.1"

[controller.transport]
"#;

fn err(text: &str) -> ConfigError {
    match config::parse("bad.toml", text) {
        Ok(c) => panic!("expected an error, got {c:?}"),
        Err(e) => e,
    }
}

#[test]
fn shipped_configs_load_with_paper_b_defaults() {
    for name in [
        "transport-sawyer-emulated.toml",
        "transport-sawyer.toml",
        "transport-sawyer-can.toml",
    ] {
        let loaded = config::load(&shipped(name)).unwrap_or_else(|e| panic!("{e}"));
        let c = &loaded.config;
        assert!(matches!(c.robot, RobotConfig::Sawyer(_)));
        assert_eq!(c.period_ns(), 20_000_000);
        assert_eq!(c.safety.netft_max_age_ms, 50.0);
        assert_eq!(c.transport().unwrap().ts, 0.02);
        assert_eq!(c.transport().unwrap().f_l0, 2.0);
        assert!(loaded.text.contains("[robot.sawyer]"));
    }
}

#[test]
fn minimal_config_gets_defaults_and_parameters_are_overridable() {
    let c = config::parse("good.toml", GOOD).unwrap();
    assert_eq!(c.realtime.period_ms, 20.0);
    assert_eq!(c.safety.robot_state_max_age_cycles, 3.0);
    assert_eq!(c.sawyer().unwrap().joint_state_rate_hz, 100);
    assert_eq!(c.capture.channels.len(), 3);
    let text = format!(
        "{GOOD}f_l0 = 3.5\nk3v = 4.0\nq0 = [0.1, -1.0, 0.0, 2.0, 0.0, 0.5, 3.0]\n\n[capture]\nchannels = [\"timing\"]\n"
    );
    let c = config::parse("good.toml", &text).unwrap();
    assert_eq!(c.transport().unwrap().f_l0, 3.5);
    assert_eq!(c.transport().unwrap().k3v, 4.0);
    assert_eq!(c.transport().unwrap().q0[0], 0.1);
    assert_eq!(
        c.transport().unwrap().u2_plus,
        0.05,
        "the rest keeps paper B's values"
    );
    assert_eq!(c.capture.channels, vec![CaptureChannel::Timing]);
}

#[test]
fn unknown_field_is_named() {
    let e = err(&format!("{GOOD}\n[realtime]\nperiod_msec = 20\n"));
    assert_eq!(e.file, "bad.toml");
    assert_eq!(e.field, "realtime.period_msec");
    assert!(e.reason.contains("unknown field"), "{e}");
}

#[test]
fn wrong_type_is_named_with_its_line() {
    let e = err(&format!("{GOOD}\n[safety]\nnetft_max_age_ms = \"fifty\"\n"));
    assert_eq!(e.field, "safety.netft_max_age_ms");
    assert!(e.reason.contains("line 12"), "{e}");
    assert!(e.reason.contains("invalid type"), "{e}");
}

#[test]
fn out_of_range_values_are_named_with_the_reason() {
    let e = err(&format!("{GOOD}\n[realtime]\nperiod_ms = 0\n"));
    assert_eq!(e.field, "realtime.period_ms");
    assert!(e.reason.contains("between 1 and 1000 ms"), "{e}");
    let e = err(&format!("{GOOD}\n[realtime]\nperiod_ms = 10\n"));
    assert_eq!(e.field, "controller.transport.ts");
    assert!(e.reason.contains("loop period"), "{e}");
    let e = err(&format!("{GOOD}\n[realtime]\npriority = 120\n"));
    assert_eq!(e.field, "realtime.priority");
    let e = err(&format!("{GOOD}\n[safety]\nramp_down_s = 0.5\n"));
    assert_eq!(e.field, "safety.ramp_down_s");
    assert!(e.reason.contains("0.2 s"), "{e}");
    let e = err(&GOOD.replace(
        "[robot.sawyer]",
        "[robot.sawyer]\njoint_state_rate_hz = 5000",
    ));
    assert_eq!(e.field, "robot.sawyer.joint_state_rate_hz");
    assert_eq!(
        e.to_string(),
        "bad.toml: robot.sawyer.joint_state_rate_hz: must be 1..=800 Hz, got 5000"
    );
}

#[test]
fn bad_address_missing_sensor_and_franka_are_explained() {
    let e = err(&GOOD.replace("127.0.0.1:45000", "robot.local"));
    assert_eq!(e.field, "robot.sawyer.address");
    assert!(e.reason.contains("socket address"), "{e}");
    let e = err(&GOOD.replace(
        "[sensors.netft]\ntransport = \"udp\"\naddress = \"127.0.0.1\"\n",
        "",
    ));
    assert_eq!(e.field, "sensors.netft");
    let e = err(&GOOD.replace(
        "[robot.sawyer]\naddress = \"127.0.0.1:45000\"",
        "[robot.franka]\naddress = \"172.16.0.2\"",
    ));
    assert_eq!(e.field, "robot.franka");
    assert!(e.reason.contains("not supported"), "{e}");
}

const CAN: &str = r#"
[robot.sawyer]
address = "127.0.0.1:45000"

[sensors.netft]
transport = "can"

[sensors.netft.can]
interface = "can0"
base_id = 0x020
counts_per_force = 1000000
counts_per_torque = 1000000
scale_factors = [4000, 4000, 4000, 4000, 4000, 4000]

[controller.transport]
"#;

#[test]
fn netft_over_can_loads_and_its_mistakes_are_named() {
    let c = config::parse("can.toml", CAN).unwrap();
    let n = c.sensors.netft.as_ref().unwrap();
    assert_eq!(n.transport, config::NetFtTransport::Can);
    assert_eq!(n.address, None);
    let can = n.can.as_ref().unwrap();
    assert_eq!((can.interface.as_str(), can.base_id), ("can0", 0x20));
    assert_eq!((can.poll_hz, can.reply_timeout_ms), (1000, 5.0));
    let (cal, sf) = can.calibration().unwrap();
    assert_eq!(cal.counts_per_force, 1e6);
    assert_eq!(sf, [4000; 6]);
    // Counts per unit from READCALINFO instead: the address is then required.
    let from_tcp = CAN
        .replace(
            "counts_per_force = 1000000
",
            "",
        )
        .replace(
            "counts_per_torque = 1000000
",
            "",
        )
        .replace(
            "scale_factors = [4000, 4000, 4000, 4000, 4000, 4000]
",
            "",
        );
    let e = err(&from_tcp);
    assert_eq!(e.field, "sensors.netft.can");
    assert!(e.reason.contains("READCALINFO"), "{e}");
    let with_address = from_tcp.replace(
        "transport = \"can\"\n",
        "transport = \"can\"\naddress = \"192.168.1.1\"\n",
    );
    let c = config::parse("can.toml", &with_address).unwrap();
    assert!(
        c.sensors
            .netft
            .unwrap()
            .can
            .unwrap()
            .calibration()
            .is_none()
    );

    let e = err(&CAN.replace("counts_per_torque = 1000000\n", ""));
    assert!(e.reason.contains("together"), "{e}");
    let e = err(&CAN.replace("base_id = 0x020", "base_id = 0x7FA"));
    assert_eq!(e.field, "sensors.netft.can.base_id");
    let e = err(&CAN.replace("interface = \"can0\"", "interface = \"\""));
    assert_eq!(e.field, "sensors.netft.can.interface");
    let e = err(&CAN.replace("base_id = 0x020", "base_id = 0x020\npoll_hz = 9000"));
    assert_eq!(e.field, "sensors.netft.can.poll_hz");
    let e = err(&CAN.replace("[4000, 4000, 4000", "[0, 4000, 4000"));
    assert_eq!(e.field, "sensors.netft.can.scale_factors");
    // The session's horizon comes from the F/T age budget: the shipped 50 ms less one poll
    // period (1 ms) and two 5 ms reply timeouts. A budget that leaves less than one timeout
    // is refused (1 + 3 × 5 = 16 ms is the least at these settings).
    assert_eq!(can.horizon_ms(c.safety.netft_max_age_ms), 39.0);
    let tight = |ms: &str| format!("{CAN}\n[safety]\nnetft_max_age_ms = {ms}\n");
    assert!(config::parse("can.toml", &tight("16.0")).is_ok());
    let e = err(&tight("15.9"));
    assert_eq!(e.field, "safety.netft_max_age_ms");
    assert!(e.reason.contains("horizon"), "{e}");
    let e = err(&CAN.replace(
        "[sensors.netft.can]\ninterface = \"can0\"\nbase_id = 0x020\ncounts_per_force = 1000000\ncounts_per_torque = 1000000\nscale_factors = [4000, 4000, 4000, 4000, 4000, 4000]\n",
        "",
    ));
    assert_eq!(e.field, "sensors.netft.can");
    // UDP needs its address, and has no CAN table.
    let e = err(&GOOD.replace("address = \"127.0.0.1\"\n", ""));
    assert_eq!(e.field, "sensors.netft.address");
    let e = err(&format!(
        "{GOOD}\n[sensors.netft.can]\ninterface = \"can0\"\nbase_id = 32\n"
    ));
    assert_eq!(e.field, "sensors.netft.can");
}

#[test]
fn missing_file_names_the_file() {
    let e = config::load(std::path::Path::new("/nonexistent/x.toml")).unwrap_err();
    assert_eq!(e.file, "/nonexistent/x.toml");
    assert!(e.reason.contains("cannot read"), "{e}");
}

#[test]
fn bridge_run_with_a_bad_config_exits_2_and_names_the_field() {
    let dir = std::env::temp_dir().join(format!("bridge-config-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("bad.toml");
    std::fs::write(&file, format!("{GOOD}\n[realtime]\nperiod_ms = -5\n")).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args(["run", "--config"])
        .arg(&file)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("bad.toml: realtime.period_ms: must be between 1 and 1000 ms"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bridge_run_names_a_can_interface_it_cannot_open() {
    // No SocketCAN on this kernel (EAFNOSUPPORT), or no such interface (ENODEV): either way
    // the run ends before the robot is touched, naming the interface.
    let text = CAN.replace("interface = \"can0\"", "interface = \"hrc-none0\"");
    let loaded = config::LoadedConfig {
        path: "can.toml".into(),
        config: config::parse("can.toml", &text).unwrap(),
        text,
    };
    let opts = bridge::experiment::RunOptions {
        handle_signals: false,
        ..bridge::experiment::RunOptions::default()
    };
    let err = bridge::experiment::run(&loaded, opts).unwrap_err();
    let chain = format!("{err:#}");
    assert!(
        chain.contains("opening hrc-none0 for the Net F/T"),
        "{chain}"
    );
}

#[test]
fn every_shipped_config_is_one_typed_experiment() {
    use bridge::config::Experiment;
    for (name, transport) in [
        ("transport-sawyer-emulated.toml", true),
        ("transport-sawyer-emulated-exp2.toml", true),
        ("transport-sawyer.toml", true),
        ("transport-sawyer-can.toml", true),
        ("transport-sawyer-ros1.toml", true),
        ("transport-sawyer-ros1-emulated.toml", true),
        ("handover-panda.toml", false),
        ("handover-panda-emulated.toml", false),
    ] {
        let loaded = config::load(&shipped(name)).unwrap_or_else(|e| panic!("{e}"));
        match loaded.experiment().unwrap_or_else(|e| panic!("{e}")) {
            Experiment::Transport(t) => {
                assert!(transport, "{name} is typed as the transport");
                assert_eq!(t.params.ts, 0.02, "{name}");
            }
            Experiment::Handover(h) => {
                assert!(!transport, "{name} is typed as the handover");
                assert!(!h.mtw.port.is_empty(), "{name}");
            }
        }
    }
}

#[test]
fn a_sawyer_with_the_handover_controller_cannot_be_run() {
    // Refused at parse time, naming the controller.
    let e = err(&GOOD.replace("[controller.transport]", "[controller.handover]"));
    assert_eq!(e.field, "controller.handover");
    assert!(e.reason.contains("not supported on [robot.sawyer]"), "{e}");
    // A configuration assembled in code without validation is refused by the typed experiment,
    // so `bridge run` never starts it.
    let mut loaded = config::load(&shipped("transport-sawyer-emulated.toml")).unwrap();
    loaded.config.controller =
        config::ControllerConfig::Handover(controllers::handover::HandoverParams::default());
    let e = loaded.experiment().unwrap_err();
    assert_eq!(e.field, "controller.handover");
    let opts = bridge::experiment::RunOptions {
        handle_signals: false,
        ..bridge::experiment::RunOptions::default()
    };
    let run = bridge::experiment::run(&loaded, opts);
    assert!(
        run.as_ref()
            .is_err_and(|e| e.to_string().contains("controller.handover")),
        "{:?}",
        run.map(|r| r.cycles)
    );
}
