//! Paper B's transport experiment 1 closed loop over the real wires on localhost, through
//! `bridge demo transport` (the emulated world, the Sawyer and Net F/T emulators and
//! `bridge run` in this process), and the F/T stream stopping mid-run: wire coverage. The
//! paper-level outcomes (the angle bands, at rest after the let-go, experiment 2, the faults)
//! are asserted in virtual time, where this host cannot interfere
//! (`scenario_transport_virtual.rs`); here the run must close the loop over the sockets — the
//! tool follows the hand and the run ends on its planned stop — and its table is printed. The
//! experiment-1 run is repeated with the same seed on the virtual clock and the two outcomes
//! are compared within stated tolerances.
//!
//! The runs are real time and share the machine's two cores, so they run one at a time. On this
//! shared VM the host sometimes stalls threads for more than the F/T staleness budget (50 ms),
//! and the supervisor then rightly stops the run: the nominal scenarios run with 250 ms input
//! budgets. A nominal run is run again, loudly ("HOST STALL"), at most twice, when it was stopped
//! on a stale input anyway, or missed an outcome after its RT loop missed periods or its inputs
//! paused beyond the shipped 50 ms; a run that missed an outcome on time fails. The stall test
//! keeps the shipped 50 ms: the stop itself is what it checks (it runs again only when it was
//! stopped on a stale input before its stall began).

use std::sync::Mutex;

#[path = "common/out_dir.rs"]
mod out_dir;

#[path = "common/rerun.rs"]
mod rerun;

use out_dir::OutDir;

use bridge::experiment::transport::demo::{DemoFault, DemoOptions, DemoReport, transport};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Input-age budget of the nominal runs (ms). A cold CI run on this shared 2-core VM measured
/// host stalls of 66–133 ms of the emulators' and drivers' threads in three runs in a row,
/// beyond the shipped 50 ms (F/T) / 60 ms (robot state); the stall test checks those.
const NOMINAL_STALE_BUDGET_MS: f64 = 250.0;

/// Runs the scenario; the output directory goes with the report (removed if the test passes).
fn run(name: &str, opts: DemoOptions) -> (DemoReport, OutDir) {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let dir = OutDir::new(&format!("bridge-scenario-{name}"));
    let out = dir.path().to_path_buf();
    // Nominal runs: input budgets of 250 ms (see the module docs); the stall test keeps 50 ms.
    let stale_budget_ms = opts.fault.is_none().then_some(NOMINAL_STALE_BUDGET_MS);
    let once = || {
        let report = transport(&DemoOptions {
            out: out.clone(),
            handle_signals: false,
            stale_budget_ms,
            ..opts.clone()
        })
        .expect("the demo must run");
        println!("{}", report.table());
        println!("{}", serde_json::to_string_pretty(&report.figures).unwrap());
        report
    };
    let mut report = once();
    for attempt in 2..=3 {
        let Some(stall) = report.host_pause() else {
            break;
        };
        // The stall run is checked on its stop; it runs again only if it stopped on a stale
        // input before the injected stall began (seen in a cold CI run: the first cycle's
        // joint state 63.8 ms old, against the shipped 60 ms).
        if opts.fault.is_some() && report.figures.stall_detected_ms.is_some() {
            break;
        }
        rerun::host_stall(
            &format!("scenario_transport {name}"),
            &format!("{stall}; attempt {attempt} of 3"),
        );
        report = once();
    }
    (report, dir)
}

/// What a real-wire run must show: the loop closed over the sockets.
fn assert_closed_loop(r: &DemoReport) {
    for name in ["tool follows the hand", "run ends without a fault"] {
        let o = r
            .outcomes
            .iter()
            .find(|o| o.name == name)
            .unwrap_or_else(|| panic!("no outcome {name:?}"));
        assert!(o.pass, "{o:#?}");
    }
}

/// Tolerances of the same scenario and seed in both clocks (ours). The world, the operator's
/// path and the controller are the same; what differs is the wires (localhost sockets and the
/// host's scheduler against the seeded virtual links) and hence the delays the loop sees.
///
/// Printed, not compared: the largest roll deviation and Level 1's activity. Two wall runs of
/// the same seed (2026-12-21) gave 0.37° / 38 % and 0.70° / 11 %, against 0.60–0.75° / 0–12 %
/// over virtual wire seeds 1–6: the wall clock's run-to-run spread alone exceeds any tolerance
/// we could justify, so the paper-level angle rows are asserted in virtual time only.
mod both_clocks {
    /// Hand and tool distances travelled, relative.
    pub const DISTANCE_REL: f64 = 0.05;
    /// Largest pitch deviation (deg): the controller sees inputs a few ms apart.
    pub const ANGLE_DEG: f64 = 0.3;
    /// Mean and largest tool-to-hand offset (m).
    pub const OFFSET_M: f64 = 0.005;
    /// Time the hand held the tool (s): the operator script is the same.
    pub const HELD_S: f64 = 0.5;
}

#[test]
fn experiment_1_closes_the_loop_over_the_real_wires_and_matches_virtual_time() {
    let (r, _out) = run(
        "exp1",
        DemoOptions {
            experiment: 1,
            seconds: Some(40.0),
            ..DemoOptions::default()
        },
    );
    assert_closed_loop(&r);
    let f = &r.figures;
    assert!(f.held_s > 38.0, "held only {} s", f.held_s);
    assert!(f.max_yaw_dev_deg.is_none(), "yaw is free in experiment 1");

    // The same scenario and seed on the virtual clock: the outcomes agree within the stated
    // tolerances, and every outcome the wall run met is met there too.
    let dir = OutDir::new("bridge-scenario-exp1-virtual");
    let v = transport(&DemoOptions {
        experiment: 1,
        seconds: Some(40.0),
        out: dir.path().to_path_buf(),
        handle_signals: false,
        virtual_time: Some(
            bridge::experiment::transport::lockstep::VirtualTransportOptions {
                seed: DemoOptions::default().seed,
                ..Default::default()
            },
        ),
        ..DemoOptions::default()
    })
    .expect("the virtual run must run");
    println!("{}", v.table());
    let g = &v.figures;
    let rel = |a: f64, b: f64| (a - b).abs() / a.abs().max(b.abs()).max(1e-9);
    let checks = [
        (
            "hand distance",
            rel(f.hand_distance_m, g.hand_distance_m),
            both_clocks::DISTANCE_REL,
        ),
        (
            "tool distance",
            rel(f.tool_distance_m, g.tool_distance_m),
            both_clocks::DISTANCE_REL,
        ),
        (
            "max pitch deviation",
            (f.max_pitch_dev_deg - g.max_pitch_dev_deg).abs(),
            both_clocks::ANGLE_DEG,
        ),
        (
            "mean offset",
            (f.mean_offset_m - g.mean_offset_m).abs(),
            both_clocks::OFFSET_M,
        ),
        (
            "max offset",
            (f.max_offset_m - g.max_offset_m).abs(),
            both_clocks::OFFSET_M,
        ),
        ("held", (f.held_s - g.held_s).abs(), both_clocks::HELD_S),
    ];
    for (name, diff, tol) in checks {
        println!("both clocks: {name}: difference {diff:.4} (tolerance {tol})");
    }
    for (name, wall, virt) in [
        (
            "max roll deviation (deg)",
            f.max_roll_dev_deg,
            g.max_roll_dev_deg,
        ),
        ("level 1 active", f.level1_active, g.level1_active),
    ] {
        println!(
            "both clocks: {name}: wall {wall:.3}, virtual {virt:.3} (not compared: wall spread)"
        );
    }
    for (name, diff, tol) in checks {
        assert!(diff <= tol, "{name}: wall {f:?} vs virtual {g:?}");
    }
    for o in r.outcomes.iter().filter(|o| o.pass) {
        let in_virtual = v.outcomes.iter().find(|x| x.name == o.name);
        assert!(
            in_virtual.is_some_and(|x| x.pass),
            "met on the wall clock, not in virtual time: {o:?} vs {in_virtual:?}"
        );
    }
}

#[test]
fn the_ft_stream_stopping_mid_run_safe_stops_the_sawyer_within_budget() {
    let (r, _out) = run(
        "stall",
        DemoOptions {
            experiment: 1,
            seconds: Some(60.0),
            fault: Some(DemoFault::NetftStall(5.0)),
            ..DemoOptions::default()
        },
    );
    // The stop over the real wires (the angle rows are asserted in virtual time).
    for o in r.outcomes.iter().filter(|o| !o.name.contains("band")) {
        assert!(o.pass, "{o:#?}");
    }
    assert!(
        r.stop_reason.contains("stale_input") && r.stop_reason.contains("ForceTorque"),
        "stop: {}",
        r.stop_reason
    );
}
