//! The bit comparer shared by both experiments' replays (`bridge replay`): what differs
//! between a recording and its re-run, and the report.

use serde::Serialize;

/// The first output that differs between the recording and the replay.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Mismatch {
    /// Cycle index (from 1) of the recording.
    pub cycle: u64,
    /// Which output, e.g. `dq_command[3]` or `signals.phi1[0]`.
    pub field: String,
    /// The recorded value.
    pub recorded: f64,
    /// The replayed value.
    pub replayed: f64,
}

/// What a replay compared and found.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ReplayReport {
    /// `/transport/cycle` records read.
    pub cycles: u64,
    /// Cycles in which the controller ran (and was re-run and compared).
    pub compared: u64,
    /// Scalar values compared bit for bit (commands and signals).
    pub values_compared: u64,
    /// Cycles that had a `/transport/signals` record to compare.
    pub signal_cycles: u64,
    /// Cycles with at least one differing value.
    pub mismatched_cycles: u64,
    /// The first differing value.
    pub first_mismatch: Option<Mismatch>,
    /// Cycle indices missing from the recording (capture drops): the replay diverges after one.
    pub missing_cycles: u64,
    /// The file ended early (a run killed before it finished the file): why reading stopped.
    /// The completed chunks before that point were replayed.
    pub cut_short: Option<String>,
}

impl ReplayReport {
    /// Whether every compared value matched (and something was compared).
    pub fn all_match(&self) -> bool {
        self.first_mismatch.is_none() && self.compared > 0
    }

    /// Process exit code: 0 when everything matched, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        if self.all_match() { 0 } else { 1 }
    }

    /// The human-readable result.
    pub fn summary_text(&self) -> String {
        let mut s = format!(
            "replay: {} cycles read, {} controller cycles re-run ({} with signals), {} values compared bit for bit",
            self.cycles, self.compared, self.signal_cycles, self.values_compared
        );
        if let Some(why) = &self.cut_short {
            s.push_str(&format!(
                "\n  CUT SHORT: the file ends early ({why}); replayed the {} cycles of its completed chunks",
                self.cycles
            ));
        }
        if self.missing_cycles > 0 {
            s.push_str(&format!(
                "\n  WARNING: {} cycle(s) missing from the capture (drops): the replay cannot follow past the gap",
                self.missing_cycles
            ));
        }
        match &self.first_mismatch {
            None if self.compared == 0 => s.push_str("\n  NOTHING COMPARED: the controller never ran"),
            None => s.push_str("\n  all match"),
            Some(m) => s.push_str(&format!(
                "\n  MISMATCH in {} cycle(s); first at cycle {}, {}: recorded {:e} ({:#018x}), replayed {:e} ({:#018x})",
                self.mismatched_cycles,
                m.cycle,
                m.field,
                m.recorded,
                m.recorded.to_bits(),
                m.replayed,
                m.replayed.to_bits()
            )),
        }
        s
    }
}

/// Compares bit for bit, recording the first difference of this cycle.
pub(crate) struct Comparer<'a> {
    pub(crate) report: &'a mut ReplayReport,
    pub(crate) cycle: u64,
    pub(crate) differs: bool,
}

impl Comparer<'_> {
    pub(crate) fn value(&mut self, field: impl FnOnce() -> String, recorded: f64, replayed: f64) {
        self.value_with(field, recorded, replayed, false);
    }

    /// `signed_zero_lost`: the recording cannot tell −0 from +0 (a proto3 map value of zero
    /// is not encoded, so it decodes as +0).
    pub(crate) fn value_with(
        &mut self,
        field: impl FnOnce() -> String,
        recorded: f64,
        replayed: f64,
        signed_zero_lost: bool,
    ) {
        self.report.values_compared += 1;
        let zeros = signed_zero_lost && recorded == 0.0 && replayed == 0.0;
        if recorded.to_bits() != replayed.to_bits() && !zeros {
            self.differs = true;
            if self.report.first_mismatch.is_none() {
                self.report.first_mismatch = Some(Mismatch {
                    cycle: self.cycle,
                    field: field(),
                    recorded,
                    replayed,
                });
            }
        }
    }

    pub(crate) fn slice(&mut self, name: &str, recorded: &[f64], replayed: &[f64]) {
        if recorded.len() != replayed.len() {
            self.value(
                || format!("{name}.len"),
                recorded.len() as f64,
                replayed.len() as f64,
            );
            return;
        }
        for (i, (r, p)) in recorded.iter().zip(replayed).enumerate() {
            self.value(|| format!("{name}[{i}]"), *r, *p);
        }
    }
}

/// Reads every message of an MCAP capture in order and hands `(topic, data)` to `each`. A file
/// cut short (SIGKILL, power loss) still holds every chunk written before the cut: those are
/// read, and the reason reading stopped is returned (`Some`), for [`ReplayReport::cut_short`].
/// Errors only when the bytes are not an MCAP file or `each` fails.
pub fn read_capture(
    bytes: &[u8],
    mut each: impl FnMut(&str, &[u8]) -> anyhow::Result<()>,
) -> anyhow::Result<Option<String>> {
    use anyhow::Context as _;
    let stream = mcap::MessageStream::new(bytes).context("not an MCAP file")?;
    for m in stream {
        match m {
            Ok(m) => each(m.channel.topic.as_str(), &m.data)?,
            Err(e) => return Ok(Some(e.to_string())),
        }
    }
    Ok(None)
}
