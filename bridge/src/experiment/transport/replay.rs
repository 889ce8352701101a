//! `bridge replay` of a transport capture: re-runs paper B's transport controller offline on the inputs a
//! `bridge run` capture recorded and checks every output bit for bit against the recording.
//!
//! [`TransportController::step`] is deterministic (same parameters and inputs in the same order
//! → bit-identical outputs), so any difference means the capture was altered, the controller
//! code changed since the run, or cycles are missing from the capture.
//!
//! Compared per cycle in which the controller ran: `q̇_c` (`dq_command`), `q̈_c` (`ddq_command`)
//! and, when `/transport/signals` was captured, every diagnostic signal. The command actually
//! sent (`sent_command`) is compared only in cycles the supervisor left `running` (where it must
//! be `q̇_c` itself); during a safety-stop ramp it is the supervisor's, not the controller's. The one exception to bit equality: a signal that is ±0
//! matches either zero, because protobuf (proto3) does not encode a zero map value, so the
//! capture's `Signals` lose the sign of zero (the repeated fields of `TransportCycle` keep it).

use std::collections::{BTreeMap, HashMap};

use anyhow::{Context, Result, bail};
use controllers::transport::{TransportController, TransportParams};
use prost::Message;

use super::record::{controller_input, recorded_commands, sent_command, signal_values};
use crate::bitcompare::{Comparer, ReplayReport, read_capture};
use crate::capture::pb;

/// The controller parameters of the run, from the configuration recorded in RunInfo.
pub fn params_of(info: &pb::RunInfo) -> Result<TransportParams> {
    let config = crate::config::parse(&info.config_path, &info.config_toml)
        .context("parsing the configuration recorded in the capture's RunInfo")?;
    config
        .transport()
        .copied()
        .context("the recorded configuration has no [controller.transport]")
}

/// Replays the transport capture held in `bytes`. Errors (exit code 2) when the file is not a
/// readable capture of a transport run; mismatches are in the report.
pub fn replay_transport_bytes(bytes: &[u8]) -> Result<ReplayReport> {
    let mut info = None;
    let mut cycles = Vec::new();
    let mut signals: HashMap<u64, BTreeMap<String, f64>> = HashMap::new();
    // A file cut short still holds its completed chunks: those are replayed (`cut_short`).
    let cut_short = read_capture(bytes, |topic, data| {
        match topic {
            "/run_info" => {
                info = Some(pb::RunInfo::decode(data).context("decoding RunInfo")?);
            }
            "/transport/cycle" => {
                cycles.push(pb::TransportCycle::decode(data).context("decoding a TransportCycle")?)
            }
            "/transport/signals" => {
                let s = pb::Signals::decode(data).context("decoding Signals")?;
                signals.insert(s.monotonic_ns, s.values);
            }
            _ => {}
        }
        Ok(())
    })?;
    let Some(info) = info else {
        bail!("the capture has no /run_info record");
    };
    if cycles.is_empty() {
        bail!("the capture has no /transport/cycle records (was the \"cycles\" channel enabled?)");
    }
    let mut controller = TransportController::new(params_of(&info)?);
    let mut report = ReplayReport {
        cut_short,
        ..ReplayReport::default()
    };
    let mut prev_cycle = None;
    for c in &cycles {
        report.cycles += 1;
        if let Some(p) = prev_cycle
            && c.cycle > p + 1
        {
            report.missing_cycles += c.cycle - p - 1;
        }
        prev_cycle = Some(c.cycle);
        if !c.controller_ran {
            continue;
        }
        let input = controller_input(c)?;
        let (recorded_dq, recorded_ddq) = recorded_commands(c)?;
        let out = controller.step(&input);
        report.compared += 1;
        let replayed_dq: [f64; 7] = out.dq_command.into();
        let replayed_ddq: [f64; 7] = out.ddq_command.into();
        let mut cmp = Comparer {
            report: &mut report,
            cycle: c.cycle,
            differs: false,
        };
        cmp.slice("dq_command", &recorded_dq, &replayed_dq);
        cmp.slice("ddq_command", &recorded_ddq, &replayed_ddq);
        // While the supervisor lets the controller through, what was sent is its output.
        if c.supervisor == "running" {
            let sent = sent_command(c)?;
            cmp.slice("sent_command", &sent, &replayed_dq);
        }
        if let Some(recorded) = signals.get(&c.monotonic_ns) {
            cmp.report.signal_cycles += 1;
            let replayed = signal_values(&out.diagnostics);
            let mut keys: Vec<&String> = recorded.keys().collect();
            keys.sort();
            for k in keys {
                let r = recorded[k];
                let p = replayed.get(k).copied().unwrap_or(f64::NAN);
                cmp.value_with(|| format!("signals.{k}"), r, p, true);
            }
        }
        if cmp.differs {
            report.mismatched_cycles += 1;
        }
    }
    Ok(report)
}
