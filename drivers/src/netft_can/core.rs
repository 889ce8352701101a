//! The Net F/T's CAN interface, sans-IO: requests in (short data, long data, bias, clear
//! latch), reply frames out, in order. Fed `(frame, now)` with the force source, polled for
//! the frames due and for its next due time. The tokio [`super::NetftCanEmulator`] and the
//! lock-step tests drive the same core.
//!
//! Timing: the device answers in arrival order. By default it handles requests one at a time
//! (like a device task reading its queue): data request `n` (1 for the first short- or
//! long-data request) takes [`AnswerDelay`] `n` once the device gets to it, so its reply frames
//! are due at `max(arrival, previous reply due) + delay(n)` (0 by default), or never when the
//! delay says so (a lost request). With [`NetftCanCore::set_serial`] `false` the delay counts
//! from the arrival instead: due at `max(arrival + delay(n), previous reply due)`, so no reply
//! is later than the largest delay. The counts are read and bias and clear-latch applied when
//! a request arrives.

use std::collections::VecDeque;

use protocol::netft::can::{CanFrame, CanMessage, CanRequest, LongReply, ShortData};
use serde::{Deserialize, Serialize};

use super::CanWrenchSource;

/// Most reply frames waiting to be sent; further replies are dropped (`overflow`).
pub const MAX_QUEUED_FRAMES: usize = 256;

/// The answer delay of data request `n` (ns), `None`: the request is never answered.
pub type AnswerDelay = Box<dyn FnMut(u64) -> Option<u64> + Send>;

/// Counters of the device core.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CanCoreStats {
    /// Frames on the base identifier received.
    pub received: u64,
    /// Of them, not a valid request.
    pub malformed: u64,
    /// Data requests received.
    pub data_requests: u64,
    /// Data requests left unanswered (the delay said so).
    pub unanswered: u64,
    /// Reply frames handed out to send.
    pub sent: u64,
    /// Reply frames dropped because the queue was full.
    pub overflow: u64,
}

/// The device side of one Net F/T on CAN.
pub struct NetftCanCore {
    base: u32,
    scale_factors: [u16; 6],
    bias: [i32; 6],
    sample: u32,
    delay: Option<AnswerDelay>,
    /// Reply frames and when they are due, in order.
    queue: VecDeque<(u64, CanFrame)>,
    last_due_ns: u64,
    serial: bool,
    stats: CanCoreStats,
}

impl std::fmt::Debug for NetftCanCore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NetftCanCore")
            .field("base", &self.base)
            .field("scale_factors", &self.scale_factors)
            .field("queued", &self.queue.len())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl NetftCanCore {
    /// A device at base identifier `base` answering at once, short data unscaled.
    pub fn new(base: u32) -> Self {
        Self {
            base,
            scale_factors: [1; 6],
            bias: [0; 6],
            sample: 0,
            delay: None,
            queue: VecDeque::with_capacity(MAX_QUEUED_FRAMES),
            last_due_ns: 0,
            serial: true,
            stats: CanCoreStats::default(),
        }
    }

    /// Short data becomes counts / scale factor (see [`super::NetftCanEmulator::
    /// with_scale_factors`]).
    pub fn set_scale_factors(&mut self, scale_factors: [u16; 6]) {
        self.scale_factors = scale_factors;
    }

    /// Data request `n` is answered `delay(n)` after the device gets to it, or never.
    pub fn set_answer_delay(&mut self, delay: AnswerDelay) {
        self.delay = Some(delay);
    }

    /// Whether a delay counts from when the device gets to the request (`true`, the default:
    /// one request at a time) or from its arrival (`false`); answers stay in order either way.
    pub fn set_serial(&mut self, serial: bool) {
        self.serial = serial;
    }

    /// The base identifier.
    pub fn base(&self) -> u32 {
        self.base
    }

    /// The counters.
    pub fn stats(&self) -> CanCoreStats {
        self.stats
    }

    /// One frame seen on the bus at `now_ns`; only requests on the base identifier count.
    pub fn handle_frame(
        &mut self,
        now_ns: u64,
        frame: &CanFrame,
        source: &mut dyn CanWrenchSource,
    ) {
        if frame.id() != self.base {
            return;
        }
        self.stats.received += 1;
        let request = match CanMessage::decode(self.base, frame) {
            Ok(CanMessage::Request(r)) => r,
            Ok(_) | Err(_) => {
                self.stats.malformed += 1;
                return;
            }
        };
        match request {
            CanRequest::Bias => self.bias = source.counts(),
            CanRequest::ClearLatch => {}
            CanRequest::ShortData | CanRequest::LongData => {
                self.stats.data_requests += 1;
                let n = self.stats.data_requests;
                let raw = source.counts();
                let counts: [i32; 6] = std::array::from_fn(|i| raw[i].wrapping_sub(self.bias[i]));
                let delay = match self.delay.as_mut() {
                    Some(d) => d(n),
                    None => Some(0),
                };
                let Some(delay) = delay else {
                    self.stats.unanswered += 1;
                    return;
                };
                let due = if self.serial {
                    now_ns.max(self.last_due_ns).saturating_add(delay)
                } else {
                    now_ns.saturating_add(delay).max(self.last_due_ns)
                };
                self.last_due_ns = due;
                self.sample = self.sample.wrapping_add(1);
                if request == CanRequest::ShortData {
                    let short = ShortData {
                        counts: protocol::netft::scaling::counts16(&counts, &self.scale_factors),
                        status: 0,
                        sample: self.sample as u16,
                    };
                    for m in short.to_messages() {
                        self.queue_message(due, &m);
                    }
                } else {
                    for m in long_replies(counts, 0, self.sample) {
                        self.queue_message(due, &m);
                    }
                }
            }
        }
    }

    fn queue_message(&mut self, due_ns: u64, message: &CanMessage) {
        let Ok(frame) = message.encode(self.base) else {
            return;
        };
        if self.queue.len() < MAX_QUEUED_FRAMES {
            self.queue.push_back((due_ns, frame));
        } else {
            self.stats.overflow += 1;
        }
    }

    /// When the next reply frame is due, if one is queued.
    pub fn poll_timeout(&self) -> Option<u64> {
        self.queue.front().map(|(due, _)| *due)
    }

    /// The next reply frame due by `now_ns`, in order; call until `None`.
    pub fn poll_transmit(&mut self, now_ns: u64) -> Option<CanFrame> {
        if self.poll_timeout()? > now_ns {
            return None;
        }
        let (_, frame) = self.queue.pop_front()?;
        self.stats.sent += 1;
        Some(frame)
    }
}

/// Inferred layout: base+1 (Fx, Tx), base+2 (Fy, Ty), base+3 (Fz, Tz), base+4 (status, sample).
fn long_replies(c: [i32; 6], status: u32, sample: u32) -> [CanMessage; 4] {
    let long = |index, first, second| {
        CanMessage::Long(LongReply {
            index,
            first,
            second,
        })
    };
    [
        long(0, c[0], c[3]),
        long(1, c[1], c[4]),
        long(2, c[2], c[5]),
        long(3, status as i32, sample as i32),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::netft::can::{CanAssembler, CanSample};

    const MS: u64 = 1_000_000;

    fn request(base: u32, r: CanRequest) -> CanFrame {
        CanMessage::Request(r).encode(base).unwrap()
    }

    #[test]
    fn answers_in_order_with_a_late_one_holding_back_the_rest() {
        let mut core = NetftCanCore::new(0x20);
        core.set_answer_delay(Box::new(|n| Some(if n == 2 { 60 * MS } else { 0 })));
        let mut n = 0i32;
        let mut source = move || {
            n += 1;
            [n, 0, 0, 0, 0, 0]
        };
        for k in 0..3 {
            core.handle_frame(k * MS, &request(0x20, CanRequest::ShortData), &mut source);
        }
        assert_eq!(core.poll_transmit(0).unwrap().id(), 0x25);
        assert_eq!(core.poll_transmit(0).unwrap().id(), 0x26);
        assert_eq!(core.poll_transmit(59 * MS), None);
        assert_eq!(core.poll_timeout(), Some(61 * MS));
        let mut asm = CanAssembler::new();
        let mut fx = Vec::new();
        while let Some(f) = core.poll_transmit(61 * MS) {
            if let Some(CanSample::Short(s)) = asm.push(&CanMessage::decode(0x20, &f).unwrap()) {
                fx.push(s.counts[0]);
            }
        }
        assert_eq!(fx, [2, 3]);
    }

    #[test]
    fn bias_long_data_and_foreign_frames() {
        let mut core = NetftCanCore::new(0x20);
        let mut source = || [10, 20, 30, 40, 50, 60];
        core.handle_frame(0, &request(0x20, CanRequest::Bias), &mut source);
        core.handle_frame(0, &request(0x20, CanRequest::LongData), &mut source);
        core.handle_frame(0, &CanFrame::new(0x25, &[0; 8]).unwrap(), &mut source);
        core.handle_frame(0, &CanFrame::new(0x20, &[0x77]).unwrap(), &mut source);
        let mut asm = CanAssembler::new();
        let mut got = None;
        while let Some(f) = core.poll_transmit(0) {
            got = asm.push(&CanMessage::decode(0x20, &f).unwrap()).or(got);
        }
        let Some(CanSample::Long(l)) = got else {
            panic!("{got:?}")
        };
        assert_eq!((l.counts, l.sample), ([0; 6], 1));
        assert_eq!(core.stats().malformed, 1);
        assert_eq!(core.stats().received, 3);
    }
}
