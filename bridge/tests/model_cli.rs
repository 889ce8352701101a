//! `bridge model` run as a program: its JSON against the reference model values (the golden files
//! copied into the controllers crate's test data).

use std::process::Command;

use serde_json::Value;

const PANDA: &str = include_str!("../../controllers/tests/data/panda_golden.json");
const SAWYER: &str = include_str!("../../controllers/tests/data/sawyer_golden.json");

fn bridge(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args(args)
        .output()
        .expect("bridge runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn json_of(args: &[&str]) -> Value {
    let (ok, stdout, stderr) = bridge(args);
    assert!(ok, "bridge {args:?} failed: {stderr}");
    serde_json::from_str(&stdout).expect("stdout is JSON")
}

fn q_arg(q: &Value) -> String {
    q.as_array()
        .expect("q")
        .iter()
        .map(|x| format!("{:?}", x.as_f64().expect("number")))
        .collect::<Vec<_>>()
        .join(",")
}

/// Max |a - b| over two equally shaped numeric JSON arrays (nested or flat).
fn max_diff(a: &Value, b: &Value) -> f64 {
    match (a, b) {
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "shape mismatch");
            x.iter()
                .zip(y)
                .map(|(p, q)| max_diff(p, q))
                .fold(0.0, f64::max)
        }
        _ => (a.as_f64().expect("number") - b.as_f64().expect("number")).abs(),
    }
}

#[test]
fn panda_json_matches_golden_with_and_without_hand() {
    let golden: Value = serde_json::from_str(PANDA).expect("golden");
    for name in ["q_zero", "q_ready", "q_c"] {
        let c = &golden["configs"][name];
        let q = q_arg(&c["q"]);
        for (extra, suffix) in [(None, "arm_hand"), (Some("--no-hand"), "arm_only")] {
            let mut args = vec!["model", "panda", "--q", &q, "--json"];
            args.extend(extra);
            let out = json_of(&args);
            assert_eq!(out["robot"], "panda");
            assert!(max_diff(&out["q"], &c["q"]) == 0.0);
            let f = &out["frames"];
            assert!(max_diff(&f["flange"]["T"], &c["T_panda_link8"]) < 1e-9);
            assert!(max_diff(&f["flange"]["J"], &c["J_panda_link8"]) < 1e-9);
            assert!(max_diff(&f["tcp"]["T"], &c["T_panda_hand_tcp"]) < 1e-9);
            assert!(max_diff(&f["tcp"]["J"], &c["J_panda_hand_tcp"]) < 1e-9);
            let dm = max_diff(&out["M"], &c[format!("M_{suffix}")]);
            assert!(dm < 1e-6, "{name} {suffix}: M off by {dm:e}");
            let dg = max_diff(&out["g"], &c[format!("g_{suffix}")]);
            assert!(dg < 1e-6, "{name} {suffix}: g off by {dg:e}");
        }
    }
}

#[test]
fn sawyer_json_matches_golden() {
    let golden: Value = serde_json::from_str(SAWYER).expect("golden");
    for name in ["q_zero", "q_neutral", "q_seed", "q_c"] {
        let c = &golden["configs"][name];
        let q = q_arg(&c["q"]);
        let out = json_of(&["model", "sawyer", "--q", &q, "--json"]);
        assert_eq!(out["robot"], "sawyer");
        let h = &out["frames"]["right_hand"];
        assert!(
            max_diff(&h["T"], &c["T_base_right_hand"]) < 1e-9,
            "{name} T"
        );
        assert!(max_diff(&h["J_base"], &c["J_base"]) < 1e-9, "{name} J_base");
        assert!(max_diff(&h["J_tool"], &c["J_tool"]) < 1e-9, "{name} J_tool");
    }
}

#[test]
fn degrees_option_and_negative_first_value() {
    // Paper B's home in degrees; j6 = 190.22° stays unwrapped and inside the limits.
    let out = json_of(&[
        "model",
        "sawyer",
        "--deg",
        "--q",
        "-0.17,-67.15,-0.12,124.73,0.12,32.32,190.22",
        "--json",
    ]);
    let q6 = out["q"][6].as_f64().expect("q6");
    assert!((q6 - 190.22_f64.to_radians()).abs() < 1e-12);
    assert!((out["q"][0].as_f64().expect("q0") + 0.17_f64.to_radians()).abs() < 1e-12);
    assert_eq!(out["within_limits"], true);
}

#[test]
fn table_output_is_readable() {
    let (ok, stdout, stderr) = bridge(&[
        "model",
        "panda",
        "--q",
        "0,-0.785398,0,-2.356194,0,1.570796,0.785398",
    ]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("T_base_tcp"));
    assert!(stdout.contains("M(q)"));
    // q_ready TCP height 0.486882 m (golden) appears in the pose table.
    assert!(stdout.contains("0.486882"), "{stdout}");
    assert!(!stdout.contains("outside"));
    let (ok, stdout, _) = bridge(&["model", "panda", "--q", "0,0,0,0,0,0,0"]);
    assert!(ok);
    assert!(stdout.contains("outside the Panda's joint limits"));
}

#[test]
fn bad_joint_lists_are_rejected() {
    for q in [
        "1,2,3",
        "1,2,3,4,5,6,7,8",
        "1,2,x,4,5,6,7",
        "1,2,3,4,5,6,NaN",
        "",
    ] {
        let (ok, _, stderr) = bridge(&["model", "panda", "--q", q, "--json"]);
        assert!(!ok, "--q {q:?} accepted");
        assert!(
            stderr.contains("joint") || stderr.contains("value"),
            "{stderr}"
        );
    }
    let (ok, _, stderr) = bridge(&["model", "sawyer", "--q", "0,0,0,0,0,0,0", "--no-hand"]);
    assert!(!ok);
    assert!(stderr.contains("Panda only"), "{stderr}");
}
