//! `bridge sim dc-motor`: runs the binary and checks its JSON line and output files.

use std::process::Command;

fn bridge() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bridge"))
}

#[test]
fn dc_motor_asg_prints_metrics_and_writes_csv_and_png() {
    let dir = std::env::temp_dir().join(format!("bridge-sim-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("asg.csv");
    let png = dir.join("asg.png");
    let out = bridge()
        .args([
            "sim",
            "dc-motor",
            "--case",
            "asg",
            "--seconds",
            "3",
            "--csv",
        ])
        .arg(&csv)
        .arg("--png")
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 1, "exactly one JSON line: {stdout}");
    let v: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
    assert_eq!(v["case"], "asg");
    for key in [
        "max_abs_e",
        "frac_violation",
        "frac_active",
        "rms_u",
        "max_abs_u",
        "mean_u_plus",
        "max_u_plus",
    ] {
        assert!(v[key].as_f64().is_some(), "missing {key}: {v}");
    }
    // Paper B §6.2: ASG keeps the error at the e_max = 2 deg/s band and lowers the gain.
    assert!(v["max_abs_e"].as_f64().unwrap() < 2.01);
    assert!(v["mean_u_plus"].as_f64().unwrap() < 200.0);
    let frac = v["frac_active"].as_f64().unwrap();
    assert!(frac > 0.0 && frac < 1.0);
    // 3 s at 1 ms: 3001 samples.
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut rows = text.lines();
    assert!(rows.next().unwrap().starts_with("t_s,omega_ref_deg_s"));
    assert_eq!(rows.count(), 3001);
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        bytes.len() > 10_000,
        "non-trivial PNG: {} bytes",
        bytes.len()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn dc_motor_rejects_an_unknown_case_and_bad_seconds() {
    let out = bridge()
        .args(["sim", "dc-motor", "--case", "nope"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("fsg-high"));
    let out = bridge()
        .args(["sim", "dc-motor", "--case", "asg", "--seconds", "-1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
}
