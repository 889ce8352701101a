//! Paper B's transport experiments (§8.3) closed loop over the real wires on localhost, through
//! `bridge demo transport` (the emulated world, the Sawyer and Net F/T emulators and
//! `bridge run` in this process): experiment 1 over the full 120 s operator path, experiment 2
//! over a 60 s path (the same script at twice the hand's speed: the run is real time, and this
//! keeps the file's cost near 4 min on 2 cores), and the F/T stream stopping mid-run. Each test
//! prints the summary table with the paper's figures next to the measured ones.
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

use out_dir::OutDir;

#[path = "common/transport_outcomes.rs"]
mod transport_outcomes;

use bridge::demo::{DemoFault, DemoOptions, DemoReport, transport};
use transport_outcomes::{assert_passed, assert_stall_stopped};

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
        println!("HOST STALL: {stall}; attempt {attempt} of 3");
        report = once();
    }
    (report, dir)
}

#[test]
fn experiment_1_roll_pitch_held_while_the_operator_guides_the_tool_for_120_s() {
    let (r, _out) = run(
        "exp1",
        DemoOptions {
            experiment: 1,
            ..DemoOptions::default()
        },
    );
    assert_passed(&r);
    let f = &r.figures;
    // The whole 120 s path was walked and the tool covered paper B Fig. 13's area.
    assert!(f.held_s > 118.0, "held only {} s", f.held_s);
    assert!(f.span_m[0] > 0.8 && f.span_m[1] > 0.9 && f.span_m[2] > 0.2);
    assert!(f.max_yaw_dev_deg.is_none(), "yaw is free in experiment 1");
}

#[test]
fn experiment_2_roll_210_pitch_0_yaw_0_held_on_a_60_s_path() {
    let (r, _out) = run(
        "exp2",
        DemoOptions {
            experiment: 2,
            seconds: Some(60.0),
            ..DemoOptions::default()
        },
    );
    assert_passed(&r);
    assert!(r.figures.max_yaw_dev_deg.is_some(), "yaw is constrained");
    assert!(r.figures.held_s > 58.0);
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
    assert_stall_stopped(&r);
}
