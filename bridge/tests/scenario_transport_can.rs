//! Paper B's experiment 1 (§8.3) with the Net F/T on CAN, as wire coverage: `bridge demo
//! transport` with the sensor read as polled short data over real SocketCAN (vcan0), the Sawyer
//! over UDP. Built only with `--features vcan-tests`; `scripts/test.sh` runs it inside the
//! project's VM (`scripts/vcan-vm/run.sh`: this machine's kernel has no SocketCAN). The
//! paper-level outcomes (the angle bands, at rest after the let-go) are asserted in virtual
//! time, where neither the host nor the VM can interfere (`scenario_transport_virtual.rs`); here
//! the loop must close over the CAN bus — the tool follows the hand and the run ends on its
//! planned stop — and the capture is checked at the wire level: every CAN frame the bridge sent
//! or received is on `/raw/netft/<tx|rx>` as Linux's 16-byte `struct can_frame`, and the wrench
//! of every cycle is one of the short-data samples on the bus, scaled with the calibration.
//!
//! The VM emulates its CPUs in software (TCG), several times slower than the host, so the
//! nominal run gets the same 250 ms input budgets as `scenario_transport.rs`; the stall test
//! keeps the shipped 50 ms. The VM sometimes stops its guest for longer than a loop period (a
//! run measured 40 missed periods and a 163 ms wake-up, against 0 and 16 ms in the next): a run
//! that misses a wire outcome *and* whose RT loop missed periods is run again, loudly ("VM
//! STALL", listed by CI), at most twice; a run that fails on time is a failure.
//! `HRC_SCENARIO_OUT=DIR` keeps the captures and figures there (a `--share`d directory of
//! `scripts/vcan-vm/run.sh`); by default they go to the guest's /tmp.

use std::sync::Mutex;

#[path = "common/rerun.rs"]
mod rerun;
#[path = "common/topics.rs"]
mod topics;

use bridge::capture::pb;
use bridge::experiment::transport::demo::{
    DemoFault, DemoOptions, DemoReport, emulator_calibration, transport,
};
use protocol::netft::can::{CanAssembler, CanFrame, CanMessage, CanRequest, CanSample};
use topics::{decoded, messages};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
const IFACE: &str = "vcan0";
/// The base id `bridge demo transport --netft-can` configures.
const BASE: u32 = 0x020;

/// The outcomes this wire test stands for: the loop closed over the bus (nominal run), the stop
/// on the stalled sensor (stall run). The paper's rows (angle bands, level activity, at rest
/// after the let-go) are asserted in virtual time.
const NOMINAL_OUTCOMES: [&str; 2] = ["tool follows the hand", "run ends without a fault"];
const STALL_OUTCOMES: [&str; 2] = ["F/T stall → safe stop", "robot at rest after stall"];

fn outcome<'a>(r: &'a DemoReport, name: &str) -> &'a bridge::experiment::scenario::Outcome {
    r.outcomes
        .iter()
        .find(|o| o.name == name)
        .unwrap_or_else(|| panic!("no outcome {name:?} in {:#?}", r.outcomes))
}

fn wire_outcomes_met(r: &DemoReport, names: &[&str]) -> bool {
    names.iter().all(|n| outcome(r, n).pass)
}

fn assert_wire_outcomes(r: &DemoReport, names: &[&str]) {
    for n in names {
        let o = outcome(r, n);
        assert!(o.pass, "{o:#?}");
    }
}

fn run(name: &str, opts: DemoOptions, wire: &[&str]) -> DemoReport {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let base = std::env::var_os("HRC_SCENARIO_OUT")
        .map_or_else(std::env::temp_dir, std::path::PathBuf::from);
    let out = base.join(format!("bridge-can-{name}-{}", std::process::id()));
    let once = || {
        let report = transport(&DemoOptions {
            out: out.clone(),
            handle_signals: false,
            netft_can: Some(IFACE.into()),
            ..opts.clone()
        })
        .expect("the demo must run (inside the VM: vcan0 up)");
        println!("{}", report.run_summary);
        println!("{}", report.table());
        println!("{}", serde_json::to_string_pretty(&report.figures).unwrap());
        print_can_evidence(&report);
        report
    };
    let mut report = once();
    for attempt in 2..=3 {
        if wire_outcomes_met(&report, wire) || report.timing.missed_periods == 0 {
            break;
        }
        rerun::host_stall(
            &format!("scenario_transport_can {name}"),
            &format!(
                "VM STALL: outcomes missed while the RT loop missed {} periods (max wake-up {:.1} ms); attempt {attempt} of 3",
                report.timing.missed_periods,
                report.timing.lateness.max_us / 1000.0
            ),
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

/// Every tapped CAN frame, (monotonic ns, sent by the bridge, frame), in time order.
fn can_events(
    all: &std::collections::BTreeMap<String, Vec<Vec<u8>>>,
) -> Vec<(u64, bool, CanFrame)> {
    let tx: Vec<pb::RawFrame> = decoded(all, "/raw/netft/tx");
    let rx: Vec<pb::RawFrame> = decoded(all, "/raw/netft/rx");
    let mut events: Vec<(u64, bool, CanFrame)> = tx
        .iter()
        .map(|f| (f.monotonic_ns, true, can_frame(f)))
        .chain(rx.iter().map(|f| (f.monotonic_ns, false, can_frame(f))))
        .collect();
    events.sort_by_key(|e| e.0);
    events
}

/// The bus from `from_ns` to `to_ns`, one line per frame, times relative to `to_ns`.
fn can_timeline(events: &[(u64, bool, CanFrame)], from_ns: u64, to_ns: u64) -> String {
    let mut out = String::new();
    for (t, is_tx, f) in events.iter().filter(|e| e.0 >= from_ns && e.0 <= to_ns) {
        let what = match CanMessage::decode(BASE, f) {
            Ok(CanMessage::Request(q)) => format!("tx {q:?}"),
            Ok(CanMessage::Short1(_)) => "rx short 1/2".to_owned(),
            Ok(CanMessage::Short2(s)) => format!("rx short 2/2, sample {}", s.sample),
            other => format!("{} {other:?}", if *is_tx { "tx" } else { "rx" }),
        };
        let dt = (*t as f64 - to_ns as f64) / 1e6;
        out.push_str(&format!("  {dt:+9.3} ms  {what}\n"));
    }
    out
}

/// The CAN session's counters and the bus around the largest gap between samples and before
/// the first safety stop: what the F/T age at a stop was made of.
fn print_can_evidence(r: &DemoReport) {
    let Some(c) = &r.netft_can else { return };
    println!(
        "CAN session: {}",
        serde_json::to_string(c).unwrap_or_default()
    );
    let Ok(bytes) = std::fs::read(&r.capture) else {
        return;
    };
    let all = messages(&bytes);
    let events = can_events(&all);
    // The emulator numbers its answers (sample n answers the n-th data request it got, and vcan
    // loses nothing): the device's answer times, request to second reply frame.
    let mut requests = Vec::new();
    let mut answers = Vec::new();
    for (t, _, f) in &events {
        match CanMessage::decode(BASE, f) {
            Ok(CanMessage::Request(CanRequest::ShortData)) => requests.push(*t),
            Ok(CanMessage::Short2(s2)) => {
                // The 16-bit number unwrapped against the requests sent so far.
                let sent = requests.len() as u64;
                let n = sent - (sent.wrapping_sub(u64::from(s2.sample)) & 0xFFFF);
                if let Some(sent_at) = n.checked_sub(1).and_then(|i| requests.get(i as usize)) {
                    answers.push(t - sent_at);
                }
            }
            _ => {}
        }
    }
    answers.sort_unstable();
    if let Some(&max) = answers.last() {
        let q = |p: f64| answers[((answers.len() - 1) as f64 * p) as usize] as f64 / 1e6;
        let over = |ms: u64| answers.iter().filter(|a| **a > ms * 1_000_000).count();
        println!(
            "CAN: device answer times over {} replies: p50 {:.2} ms, p99 {:.2} ms, max {:.1} ms; over 5 ms {}, over 20 ms {}, over 50 ms {}",
            answers.len(),
            q(0.5),
            q(0.99),
            max as f64 / 1e6,
            over(5),
            over(20),
            over(50)
        );
    }
    let g = &c.max_gap;
    if g.ns > 0 {
        println!(
            "CAN: the largest gap between samples ({:.1} ms), the bus from 5 ms before it:\n{}",
            g.ns as f64 / 1e6,
            can_timeline(&events, g.end_ns.saturating_sub(g.ns + 5_000_000), g.end_ns)
        );
    }
    let safety: Vec<pb::SafetyEvent> = all
        .get("/safety")
        .map(|_| decoded(&all, "/safety"))
        .unwrap_or_default();
    // The F/T age each cycle saw against the age it would have seen had every reply that came
    // been published on arrival (the bus's own age: what the device and the host allowed).
    // Up to the first safety event, or to the injected stall when it caused that stop.
    let stall_ns = r
        .figures
        .stall_detected_ms
        .map_or(0, |ms| (ms * 1e6) as u64);
    let until = safety
        .first()
        .map_or(u64::MAX, |e| e.monotonic_ns.saturating_sub(stall_ns));
    let replies: Vec<u64> = events
        .iter()
        .filter(|(_, tx, f)| !tx && f.id() == BASE + 6)
        .map(|e| e.0)
        .collect();
    let cycles: Vec<pb::TransportCycle> = decoded(&all, "/transport/cycle");
    let (mut worst_age, mut worst_bus) = ((0u64, 0u64), (0u64, 0u64));
    for c in cycles.iter().filter(|c| c.monotonic_ns <= until) {
        let i = replies.partition_point(|t| *t <= c.monotonic_ns);
        let Some(i) = i.checked_sub(1) else { continue };
        let bus = c.monotonic_ns - replies[i];
        if bus > worst_bus.0 {
            worst_bus = (bus, c.netft_age_ns);
        }
        if c.netft_age_ns > worst_age.0 {
            worst_age = (c.netft_age_ns, bus);
        }
    }
    println!(
        "CAN: {} (RT loop from {:.3} s): F/T age max {:.1} ms (the bus's own age then {:.1} ms); the bus's own age max {:.1} ms (F/T age then {:.1} ms)",
        if stall_ns > 0 {
            "before the stall"
        } else {
            "up to the first safety event"
        },
        cycles.first().map_or(0.0, |c| c.monotonic_ns as f64 / 1e9),
        worst_age.0 as f64 / 1e6,
        worst_age.1 as f64 / 1e6,
        worst_bus.0 as f64 / 1e6,
        worst_bus.1 as f64 / 1e6
    );
    if let Some(first) = safety.first() {
        let ages: Vec<String> = cycles
            .iter()
            .filter(|c| {
                c.monotonic_ns + 200_000_000 >= first.monotonic_ns
                    && c.monotonic_ns <= first.monotonic_ns
            })
            .map(|c| format!("{:.1}", c.netft_age_ns as f64 / 1e6))
            .collect();
        println!(
            "CAN: first safety event {} ({}); F/T age (ms) of the cycles in the 200 ms before it: {}; the bus in the 150 ms before it:\n{}",
            first.reason,
            first.detail,
            ages.join(" "),
            can_timeline(
                &events,
                first.monotonic_ns.saturating_sub(150_000_000),
                first.monotonic_ns
            )
        );
    }
}

#[test]
fn experiment_1_closes_the_loop_with_the_netft_on_can_on_a_40_s_path() {
    let r = run(
        "exp1",
        DemoOptions {
            experiment: 1,
            seconds: Some(40.0),
            stale_budget_ms: Some(250.0),
            ..DemoOptions::default()
        },
        &NOMINAL_OUTCOMES,
    );
    assert_wire_outcomes(&r, &NOMINAL_OUTCOMES);
    let f = &r.figures;
    assert!(f.held_s > 38.0, "held only {} s", f.held_s);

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
    // 40 s at 50 Hz, every 25th cycle.
    assert!(checked >= 75, "{checked} cycles checked");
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
        &STALL_OUTCOMES,
    );
    // The stop over the CAN bus (the angle rows are asserted in virtual time).
    assert_wire_outcomes(&r, &STALL_OUTCOMES);
    assert!(
        r.stop_reason.contains("stale_input") && r.stop_reason.contains("ForceTorque"),
        "stop: {}",
        r.stop_reason
    );
    assert!(r.figures.stall_detected_ms.is_some() && r.figures.stall_at_rest_ms.is_some());
}
