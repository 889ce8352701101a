//! Paper B's outcomes over seeds, in process and in simulated time
//! (`hil_tests::closed_loop_transport`): one JSON line per run, then medians and worst.
//!
//! `cargo run --release -p hil_tests --example transport_sweep -- --experiment 1 --operator paper
//! --seeds 20 [--first-seed 1] [--u3 1.0] [--k1 0.05] [--alpha-max-deg 1.0] [--f-rc 30]
//! [--jitter-ms 0] [--u1 0.005] [--ideal-servo] [--no-inertial-wrench] [--seconds 120]`

use controllers::transport::TransportParams;
use hil_tests::closed_loop_transport::{ClosedLoopConfig, ClosedLoopReport, median_worst, run};
use hil_tests::plug::{OperatorProfile, TransportWorldConfig};
use hil_tests::world::sawyer::ServoImperfections;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let get = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let flag = |name: &str| args.iter().any(|a| a == name);
    let num = |name: &str, d: f64| get(name).map_or(d, |v| v.parse().expect(name));
    let experiment = num("--experiment", 1.0) as u8;
    let profile: OperatorProfile = get("--operator")
        .unwrap_or_else(|| "paper".into())
        .parse()
        .expect("--operator");
    let seeds = num("--seeds", 20.0) as u64;
    let first = num("--first-seed", 1.0) as u64;
    let mut params = match experiment {
        1 => TransportParams::experiment1(),
        2 => TransportParams::experiment2(),
        _ => panic!("--experiment 1|2"),
    };
    params.u3_plus = num("--u3", params.u3_plus);
    params.u1_plus = num("--u1", params.u1_plus);
    params.k1 = [num("--k1", params.k1[0]); 3];
    let amax = num("--alpha-max-deg", 1.0).to_radians();
    params.roll.max_deviation = amax;
    params.pitch.max_deviation = amax;
    let mut reports: Vec<ClosedLoopReport> = Vec::new();
    for seed in first..first + seeds {
        let mut w = TransportWorldConfig::for_experiment(&params, experiment, profile)
            .expect("start configuration");
        w.reseed(seed);
        w.sawyer.bandwidth_hz = num("--f-rc", 30.0);
        if flag("--no-inertial-wrench") {
            w.sawyer.inertial_load_wrench = false;
        }
        if flag("--ideal-servo") {
            w.sawyer.imperfections = ServoImperfections::default();
        }
        if let Some(s) = get("--seconds") {
            let s: f64 = s.parse().unwrap();
            let k = s / w.operator.duration;
            for p in &mut w.operator.waypoints {
                p.pause *= k;
            }
            w.operator.duration = s;
        }
        let mut cfg = ClosedLoopConfig::new(w, params);
        cfg.ts_jitter = num("--jitter-ms", 0.0) * 1e-3;
        cfg.jitter_seed = seed;
        let mut r = run(&cfg);
        let trace = std::mem::take(&mut r.w2bar_trace);
        println!(
            "{{\"seed\":{seed},\"max_dev_true_deg\":[{:.3},{:.3},{:.3}],\"after_let_go_deg\":[{:.3},{:.3},{:.3}],\"max_dev_ctrl_deg\":[{:.3},{:.3},{:.3}],\"l1\":{:.3},\"l2\":{:.3},\"l1_each\":[{:.3},{:.3},{:.3}],\"l2_each\":[{:.3},{:.3}],\"w2_start\":[{:.3},{:.3}],\"w2_end\":[{:.3},{:.3}],\"w2_max\":[{:.3},{:.3}],\"f_med\":{:.2},\"f_p95\":{:.2},\"lag\":{:.3},\"extent\":[{:.2},{:.2},{:.2}],\"margin\":{:.3},\"max_cmd\":{:.3},\"let_go\":{},\"rest_s\":{},\"held\":{},\"max_dc\":{:.3}}}",
            r.max_dev_true_deg[0],
            r.max_dev_true_deg[1],
            r.max_dev_true_deg[2],
            r.max_dev_true_after_deg[0],
            r.max_dev_true_after_deg[1],
            r.max_dev_true_after_deg[2],
            r.max_dev_ctrl_deg[0],
            r.max_dev_ctrl_deg[1],
            r.max_dev_ctrl_deg[2],
            r.level1_active,
            r.level2_active,
            r.level1_active_each[0],
            r.level1_active_each[1],
            r.level1_active_each[2],
            r.level2_active_each[0],
            r.level2_active_each[1],
            r.w2bar_start[0],
            r.w2bar_start[1],
            r.w2bar_end[0],
            r.w2bar_end[1],
            r.w2bar_max[0],
            r.w2bar_max[1],
            r.force_median,
            r.force_p95,
            r.worst_lag,
            r.extent[0],
            r.extent[1],
            r.extent[2],
            r.joint_margin,
            r.max_command,
            r.let_go,
            r.rest_after_s
                .map_or("null".to_string(), |x| format!("{x:.2}")),
            r.held_steps,
            r.max_disturbance
        );
        if flag("--w2-trace") {
            for t in trace.iter().step_by(10) {
                println!("w2 {:.1} {:.3} {:.3}", t[0], t[1], t[2]);
            }
        }
        reports.push(r);
    }
    let col = |f: &dyn Fn(&ClosedLoopReport) -> f64| {
        let v: Vec<f64> = reports.iter().map(f).collect();
        median_worst(&v)
    };
    let show =
        |name: &str, (m, w): (f64, f64)| println!("{name:<28} median {m:8.3}  worst {w:8.3}");
    println!(
        "experiment {experiment}, operator {profile:?}, {} seeds from {first}",
        reports.len()
    );
    show("max |α−α_ref| true (°)", col(&|r| r.max_dev_true_deg[0]));
    show("max |β−β_ref| true (°)", col(&|r| r.max_dev_true_deg[1]));
    show("max |γ−γ_ref| true (°)", col(&|r| r.max_dev_true_deg[2]));
    show(
        "max roll/pitch true (°)",
        col(&|r| r.max_dev_true_deg[0].max(r.max_dev_true_deg[1])),
    );
    show(
        "max roll/pitch after let-go",
        col(&|r| r.max_dev_true_after_deg[0].max(r.max_dev_true_after_deg[1])),
    );
    show(
        "rest after let-go (s; 99=never)",
        col(&|r| r.rest_after_s.unwrap_or(99.0)),
    );
    show("level 1 active", col(&|r| r.level1_active));
    show("level 2 active", col(&|r| r.level2_active));
    show(
        "W̄2l end − start",
        col(&|r| r.w2bar_end[0] - r.w2bar_start[0]),
    );
    show(
        "W̄2γ end − start",
        col(&|r| r.w2bar_end[1] - r.w2bar_start[1]),
    );
    show("force median (N)", col(&|r| r.force_median));
    show("worst lag (m)", col(&|r| r.worst_lag));
    show("joint margin (rad, min=worst)", col(&|r| -r.joint_margin));
    let in_band = reports
        .iter()
        .filter(|r| {
            r.max_dev_true_deg[0] <= 1.0
                && r.max_dev_true_deg[1] <= 1.0
                && (experiment == 1 || r.max_dev_true_deg[2] <= 1.0)
        })
        .count();
    println!(
        "runs inside the 1° band on every step: {in_band} / {}",
        reports.len()
    );
}
