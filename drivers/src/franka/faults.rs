//! Seeded fault injection for the emulator's UDP state stream: drop, delay, duplicate,
//! reorder, stall and connection reset. Deterministic for a given seed.

use serde::{Deserialize, Serialize};

/// Which faults the emulator injects. Rates are probabilities per state datagram in [0, 1].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultConfig {
    /// Seed of the pseudo-random generator.
    pub seed: u64,
    /// Probability of dropping a state datagram.
    pub drop_rate: f64,
    /// Probability of sending a state datagram twice.
    pub duplicate_rate: f64,
    /// Probability of holding a state back and sending it after the next one.
    pub reorder_rate: f64,
    /// Fixed extra delay of every state datagram, in whole milliseconds (cycles).
    pub delay_ms: u32,
    /// Stall: after `stall_after_ms` of motion, send nothing for `stall_ms` (states keep
    /// being produced and are lost). `stall_ms = 0` disables it.
    pub stall_after_ms: u64,
    /// Length of the stall, ms.
    pub stall_ms: u64,
    /// Close the TCP connection and stop streaming after this many ms from Connect (0 = never).
    pub reset_after_ms: u64,
    /// Apply drop/duplicate/reorder only while a motion runs (the default), or always.
    pub only_in_motion: bool,
}

impl Default for FaultConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            drop_rate: 0.0,
            duplicate_rate: 0.0,
            reorder_rate: 0.0,
            delay_ms: 0,
            stall_after_ms: 0,
            stall_ms: 0,
            reset_after_ms: 0,
            only_in_motion: true,
        }
    }
}

impl FaultConfig {
    /// True when no fault is configured.
    pub fn is_none(&self) -> bool {
        self.drop_rate <= 0.0
            && self.duplicate_rate <= 0.0
            && self.reorder_rate <= 0.0
            && self.delay_ms == 0
            && self.stall_ms == 0
            && self.reset_after_ms == 0
    }

    /// Checks that rates are probabilities.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("drop_rate", self.drop_rate),
            ("duplicate_rate", self.duplicate_rate),
            ("reorder_rate", self.reorder_rate),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name} must be in [0, 1], got {v}"));
            }
        }
        Ok(())
    }
}

/// SplitMix64: a small, fast, seedable generator (no external dependency).
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// Generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && self.next_f64() < p
    }
}

/// What to do with one outgoing state datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Send it now.
    Send,
    /// Drop it.
    Drop,
    /// Send it twice.
    Duplicate,
    /// Hold it and send it after the next datagram.
    Reorder,
}

/// Decides the fate of each state datagram.
#[derive(Debug, Clone)]
pub struct FaultInjector {
    config: FaultConfig,
    rng: SplitMix64,
}

impl FaultInjector {
    /// Injector for `config`.
    pub fn new(config: FaultConfig) -> Self {
        let rng = SplitMix64::new(config.seed);
        Self { config, rng }
    }

    /// The configuration.
    pub fn config(&self) -> &FaultConfig {
        &self.config
    }

    /// Verdict for a datagram sent `motion_ms` ms into the current motion (`None` when idle).
    pub fn verdict(&mut self, motion_ms: Option<u64>) -> Verdict {
        let c = &self.config;
        if let Some(t) = motion_ms {
            if c.stall_ms > 0 && t >= c.stall_after_ms && t < c.stall_after_ms + c.stall_ms {
                return Verdict::Drop;
            }
        } else if c.only_in_motion {
            return Verdict::Send;
        }
        // Always draw three numbers so that the sequence depends only on the seed.
        let (d, u, r) = (
            self.rng.next_f64(),
            self.rng.next_f64(),
            self.rng.next_f64(),
        );
        if d < c.drop_rate {
            Verdict::Drop
        } else if u < c.duplicate_rate {
            Verdict::Duplicate
        } else if r < c.reorder_rate {
            Verdict::Reorder
        } else {
            Verdict::Send
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drop_rate_is_roughly_respected_and_seeded() {
        let cfg = FaultConfig {
            drop_rate: 0.1,
            seed: 7,
            ..FaultConfig::default()
        };
        let mut a = FaultInjector::new(cfg.clone());
        let mut b = FaultInjector::new(cfg);
        let va: Vec<_> = (0..10_000).map(|i| a.verdict(Some(i))).collect();
        let vb: Vec<_> = (0..10_000).map(|i| b.verdict(Some(i))).collect();
        assert_eq!(va, vb);
        let drops = va.iter().filter(|v| **v == Verdict::Drop).count();
        assert!((800..1200).contains(&drops), "{drops}");
    }

    #[test]
    fn stall_drops_a_window_and_idle_is_clean() {
        let mut f = FaultInjector::new(FaultConfig {
            stall_after_ms: 10,
            stall_ms: 5,
            ..FaultConfig::default()
        });
        let v: Vec<_> = (0..20).map(|i| f.verdict(Some(i))).collect();
        assert!(v[10..15].iter().all(|x| *x == Verdict::Drop));
        assert!(v[..10].iter().chain(&v[15..]).all(|x| *x == Verdict::Send));
        assert_eq!(f.verdict(None), Verdict::Send);
        assert!(
            FaultConfig {
                drop_rate: 2.0,
                ..FaultConfig::default()
            }
            .validate()
            .is_err()
        );
    }
}
