//! Paper B's experiment 1 (§8.3) with the Net F/T on CAN: `bridge demo transport` with the
//! sensor read as polled short data over real SocketCAN (vcan0), the Sawyer over UDP. Built only
//! with `--features vcan-tests`; `scripts/test.sh` runs it inside the project's VM
//! (`scripts/vcan-vm/run.sh`: this machine's kernel has no SocketCAN). The VM emulates its CPUs
//! in software (TCG), several times slower than the host, so the nominal run gets the same
//! 250 ms input budgets as `scenario_transport.rs`; the stall test keeps the shipped 50 ms.
//!
//! The VM itself sometimes stops its guest for longer than a loop period (TCG on a shared
//! 2-core host: a run measured 40 missed periods and a 163 ms wake-up, against 0 and 16 ms in
//! the next). The robot then moves on its last command while the loop is held off, as a real
//! one would, and the outcomes suffer for reasons outside the bridge. A run whose outcomes fail
//! *and* whose RT loop missed periods is therefore run again, loudly, at most twice; a run
//! that fails on time is a failure.
//!
//! The orientation bound is ±1° plus 0.5° here, not plus 0.2° (`VM_BOUNDARY_LAYER_DEG`): the
//! angles sit at the boundary, where Level 1's one-side SMC chatters, and in the VM a cycle that
//! wakes a few ms late on a joint state that is one publication old (measured: 2.7 ms late,
//! 13.9 ms old, no missed period) kicks the chatter out of phase; the pitch then spiked 0.29°
//! past the band for one cycle (t = 105.9 s of a 120 s run, before the driver's late-reply fix;
//! 0.09° and 0° past it in the two runs after the fix). On this host, over UDP, the same
//! scenario stays within 0.2° (scenario_transport.rs).
//!
//! Besides the paper's outcomes, the capture is checked at the wire level: every CAN frame the
//! bridge sent or received is on `/raw/netft/<tx|rx>` as Linux's 16-byte `struct can_frame`,
//! and the wrench of every cycle is one of the short-data samples on the bus, scaled with the
//! calibration. `HRC_SCENARIO_OUT=DIR` keeps the captures and figures there (a `--share`d
//! directory of `scripts/vcan-vm/run.sh`); by default they go to the guest's /tmp.

use std::sync::Mutex;

#[path = "common/topics.rs"]
mod topics;
#[path = "common/transport_outcomes.rs"]
mod transport_outcomes;

use bridge::capture::pb;
use bridge::demo::{DemoFault, DemoOptions, DemoReport, emulator_calibration, transport};
use protocol::netft::can::{CanAssembler, CanFrame, CanMessage, CanRequest, CanSample};
use topics::{decoded, messages};
use transport_outcomes::{assert_passed, assert_stall_stopped};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
const IFACE: &str = "vcan0";
/// The base id `bridge demo transport --netft-can` configures.
const BASE: u32 = 0x020;
/// Allowed overshoot past the ±1° band in the VM (deg); see the module docs.
const VM_BOUNDARY_LAYER_DEG: f64 = 0.5;

fn run(name: &str, opts: DemoOptions) -> DemoReport {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let base = std::env::var_os("HRC_SCENARIO_OUT")
        .map_or_else(std::env::temp_dir, std::path::PathBuf::from);
    let out = base.join(format!("bridge-can-{name}-{}", std::process::id()));
    let once = || {
        let report = transport(&DemoOptions {
            out: out.clone(),
            handle_signals: false,
            netft_can: Some(IFACE.into()),
            boundary_layer_deg: Some(VM_BOUNDARY_LAYER_DEG),
            ..opts.clone()
        })
        .expect("the demo must run (inside the VM: vcan0 up)");
        println!("{}", report.run_summary);
        println!("{}", report.table());
        println!("{}", serde_json::to_string_pretty(&report.figures).unwrap());
        report
    };
    let mut report = once();
    for attempt in 2..=3 {
        if report.passed() || report.timing.missed_periods == 0 {
            break;
        }
        println!(
            "VM STALL: outcomes missed while the RT loop missed {} periods (max wake-up {:.1} ms); attempt {attempt} of 3",
            report.timing.missed_periods,
            report.timing.lateness.max_us / 1000.0
        );
        report = once();
    }
    report
}

/// A tapped `struct can_frame` back to a frame.
fn can_frame(raw: &pb::RawFrame) -> CanFrame {
    assert_eq!(raw.transport, "can");
    assert_eq!(raw.data.len(), 16, "struct can_frame");
    let id = u32::from_le_bytes(raw.data[0..4].try_into().unwrap());
    let len = usize::from(raw.data[4]);
    assert!(id <= 0x7FF && len <= 8, "standard id, dlc ≤ 8");
    CanFrame::new(id, &raw.data[8..8 + len]).unwrap()
}

#[test]
fn experiment_1_with_the_netft_on_can_holds_roll_and_pitch_for_120_s() {
    let r = run(
        "exp1",
        DemoOptions {
            experiment: 1,
            stale_budget_ms: Some(250.0),
            ..DemoOptions::default()
        },
    );
    assert_passed(&r);
    let f = &r.figures;
    assert!(f.held_s > 118.0, "held only {} s", f.held_s);
    assert!(f.span_m[0] > 0.8 && f.span_m[1] > 0.9 && f.span_m[2] > 0.2);

    // The wire: requests out, two-frame replies in, all on the sensor's ids.
    let all = messages(&std::fs::read(&r.capture).unwrap());
    let tx: Vec<CanFrame> = decoded::<pb::RawFrame>(&all, "/raw/netft/tx")
        .iter()
        .map(can_frame)
        .collect();
    let rx: Vec<CanFrame> = decoded::<pb::RawFrame>(&all, "/raw/netft/rx")
        .iter()
        .map(can_frame)
        .collect();
    let requests: Vec<CanRequest> = tx
        .iter()
        .map(|f| match CanMessage::decode(BASE, f) {
            Ok(CanMessage::Request(q)) => q,
            other => panic!("not a request: {other:?}"),
        })
        .collect();
    assert_eq!(
        requests.iter().filter(|q| **q == CanRequest::Bias).count(),
        1,
        "one bias at start"
    );
    let polls = requests
        .iter()
        .filter(|q| **q == CanRequest::ShortData)
        .count();
    assert_eq!(polls + 1, requests.len(), "short-data polls otherwise");
    let mut asm = CanAssembler::new();
    let mut samples = Vec::new();
    for f in &rx {
        assert!(f.id() == BASE + 5 || f.id() == BASE + 6, "id {:#x}", f.id());
        if let Some(CanSample::Short(s)) = asm.push(&CanMessage::decode(BASE, f).unwrap()) {
            samples.push(s);
        }
    }
    let lost = polls - samples.len();
    let seconds = r.timing.cycles as f64 * 0.020;
    println!(
        "CAN: {polls} short-data requests ({:.0} Hz over the run), {} replies, {lost} lost ({:.3} %)",
        polls as f64 / seconds,
        samples.len(),
        100.0 * lost as f64 / polls as f64
    );
    assert!(
        polls as f64 / seconds > 250.0,
        "polling at 500 Hz, got {:.0} Hz",
        polls as f64 / seconds
    );
    assert!(
        (lost as f64) < 0.01 * polls as f64,
        "{lost} of {polls} replies lost"
    );
    // No reply is read behind its request. The emulator numbers its answers, so an answer on
    // the bus trails the requests sent by 0, or by the requests that timed out while it was
    // late; once the driver discarded it, the trail is 0 again. A driver that kept late replies
    // queued stayed one further behind after every timeout (0 → 4 over a 120 s run before the
    // fix, each 2 ms of F/T delay its age check could not see): then the trail never returns.
    let tx_raw: Vec<pb::RawFrame> = decoded(&all, "/raw/netft/tx");
    let rx_raw: Vec<pb::RawFrame> = decoded(&all, "/raw/netft/rx");
    let mut events: Vec<(u64, bool, CanFrame)> = tx_raw
        .iter()
        .map(|f| (f.monotonic_ns, true, can_frame(f)))
        .chain(rx_raw.iter().map(|f| (f.monotonic_ns, false, can_frame(f))))
        .collect();
    events.sort_by_key(|e| e.0);
    let (mut sent, mut trailing_run, mut longest_trailing_run) = (0u32, 0usize, 0usize);
    let mut trails = std::collections::BTreeMap::<u32, usize>::new();
    for (_, is_tx, f) in &events {
        match (is_tx, CanMessage::decode(BASE, f)) {
            (true, Ok(CanMessage::Request(CanRequest::ShortData))) => sent += 1,
            (false, Ok(CanMessage::Short2(s2))) => {
                let trail = sent.wrapping_sub(u32::from(s2.sample)) & 0xFFFF;
                *trails.entry(trail).or_default() += 1;
                trailing_run = if trail > 0 { trailing_run + 1 } else { 0 };
                longest_trailing_run = longest_trailing_run.max(trailing_run);
            }
            _ => {}
        }
    }
    println!(
        "CAN: answers by requests trailed {trails:?}; longest run of trailing answers {longest_trailing_run}"
    );
    assert!(
        longest_trailing_run < 50,
        "answers kept trailing their requests for {longest_trailing_run} replies"
    );
    // Sample numbers count up by one between consecutive replies, but for lost ones.
    let steps = samples
        .windows(2)
        .filter(|w| w[1].sample != w[0].sample.wrapping_add(1))
        .count();
    assert!(steps <= lost, "{steps} sample-number jumps, {lost} lost");

    // Every cycle's wrench is a sample on the bus, scaled by the calibration.
    let (cal, sf) = emulator_calibration();
    let wrenches: Vec<[f64; 6]> = samples
        .iter()
        .map(|s| cal.counts16_wrench(&s.counts, &sf).to_array())
        .collect();
    let cycles: Vec<pb::TransportCycle> = decoded(&all, "/transport/cycle");
    let mut checked = 0;
    for c in cycles.iter().step_by(25) {
        assert!(
            wrenches.iter().any(|w| w[..] == c.wrench[..]),
            "cycle {} wrench {:?} is in no CAN sample",
            c.cycle,
            c.wrench
        );
        checked += 1;
    }
    assert!(checked > 200, "{checked} cycles checked");
    let peak = wrenches
        .iter()
        .map(|w| w[..3].iter().map(|x| x * x).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    assert!(peak > 1.0, "the operator's pull shows on the bus: {peak} N");
}

#[test]
fn the_ft_going_silent_on_can_safe_stops_the_sawyer_within_budget() {
    let r = run(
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
