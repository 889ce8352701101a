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
    for name in ["transport-sawyer-emulated.toml", "transport-sawyer.toml"] {
        let loaded = config::load(&shipped(name)).unwrap_or_else(|e| panic!("{e}"));
        let c = &loaded.config;
        assert!(matches!(c.robot, RobotConfig::Sawyer(_)));
        assert_eq!(c.period_ns(), 20_000_000);
        assert_eq!(c.safety.netft_max_age_ms, 50.0);
        assert_eq!(c.transport().ts, 0.02);
        assert_eq!(c.transport().f_l0, 2.0);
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
    assert_eq!(c.transport().f_l0, 3.5);
    assert_eq!(c.transport().k3v, 4.0);
    assert_eq!(c.transport().q0[0], 0.1);
    assert_eq!(
        c.transport().u2_plus,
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
