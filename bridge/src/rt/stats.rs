//! Per-cycle timing of the real-time loop in HDR histograms: wake-up lateness, compute time,
//! input ages, deadline misses. Recording never allocates (the histograms are sized up front
//! and saturate at their upper bound).

use hdrhistogram::Histogram;
use serde::Serialize;

/// Upper bound of every histogram: 10 s in ns. Larger values saturate.
const MAX_NS: u64 = 10_000_000_000;

/// Timing statistics of one loop, updated once per cycle from the RT thread.
#[derive(Debug)]
pub struct LoopStats {
    lateness: Histogram<u64>,
    compute: Histogram<u64>,
    input_age: Histogram<u64>,
    budget_ns: u64,
    cycles: u64,
    deadline_misses: u64,
    missed_periods: u64,
}

/// p50 / p99 / p99.9 / max of one histogram, in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest value seen.
    pub max_us: f64,
}

/// A snapshot of [`LoopStats`] for printing and the capture.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoopSummary {
    /// Cycles recorded.
    pub cycles: u64,
    /// Cycles whose compute time exceeded the budget.
    pub deadline_misses: u64,
    /// Whole periods skipped after overruns.
    pub missed_periods: u64,
    /// Wake-up lateness after the deadline.
    pub lateness: Percentiles,
    /// Compute time of one cycle (wake-up to command sent).
    pub compute: Percentiles,
    /// Age of the oldest input used in a cycle.
    pub input_age: Percentiles,
}

fn histogram() -> Histogram<u64> {
    // 3 significant digits from 1 ns to 10 s: about 40 kB each, allocated once here.
    Histogram::new_with_bounds(1, MAX_NS, 3).expect("constant histogram bounds are valid")
}

impl LoopStats {
    /// Statistics for a loop whose compute budget per cycle is `budget_ns`.
    pub fn new(budget_ns: u64) -> Self {
        Self {
            lateness: histogram(),
            compute: histogram(),
            input_age: histogram(),
            budget_ns,
            cycles: 0,
            deadline_misses: 0,
            missed_periods: 0,
        }
    }

    /// Records one cycle. Allocation-free.
    pub fn record(
        &mut self,
        lateness_ns: u64,
        compute_ns: u64,
        oldest_input_age_ns: u64,
        missed_periods: u64,
    ) {
        self.cycles += 1;
        self.lateness
            .saturating_record(lateness_ns.clamp(1, MAX_NS));
        self.compute.saturating_record(compute_ns.clamp(1, MAX_NS));
        self.input_age
            .saturating_record(oldest_input_age_ns.clamp(1, MAX_NS));
        if compute_ns > self.budget_ns {
            self.deadline_misses += 1;
        }
        self.missed_periods += missed_periods;
    }

    /// Cycles recorded so far.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Cycles whose compute time exceeded the budget.
    pub fn deadline_misses(&self) -> u64 {
        self.deadline_misses
    }

    /// Percentiles of everything recorded so far.
    pub fn summary(&self) -> LoopSummary {
        LoopSummary {
            cycles: self.cycles,
            deadline_misses: self.deadline_misses,
            missed_periods: self.missed_periods,
            lateness: percentiles(&self.lateness),
            compute: percentiles(&self.compute),
            input_age: percentiles(&self.input_age),
        }
    }
}

fn percentiles(h: &Histogram<u64>) -> Percentiles {
    let us = |v: u64| v as f64 / 1000.0;
    if h.is_empty() {
        return Percentiles {
            p50_us: 0.0,
            p99_us: 0.0,
            p999_us: 0.0,
            max_us: 0.0,
        };
    }
    Percentiles {
        p50_us: us(h.value_at_quantile(0.5)),
        p99_us: us(h.value_at_quantile(0.99)),
        p999_us: us(h.value_at_quantile(0.999)),
        max_us: us(h.max()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn misses_and_percentiles_are_counted() {
        let mut stats = LoopStats::new(500_000);
        for i in 0..1000u64 {
            // 990 cycles well inside budget, 10 over it.
            let compute = if i % 100 == 0 { 800_000 } else { 100_000 };
            stats.record(20_000 + i, compute, 1_000_000, u64::from(i == 500));
        }
        let s = stats.summary();
        assert_eq!(s.cycles, 1000);
        assert_eq!(s.deadline_misses, 10);
        assert_eq!(s.missed_periods, 1);
        assert!((s.compute.p50_us - 100.0).abs() < 0.2, "{s:?}");
        assert!((s.compute.max_us - 800.0).abs() < 1.0, "{s:?}");
        assert!(
            s.lateness.p50_us > 20.0 && s.lateness.p50_us < 21.0,
            "{s:?}"
        );
    }

    #[test]
    fn huge_values_saturate_instead_of_failing() {
        let mut stats = LoopStats::new(1);
        stats.record(u64::MAX, u64::MAX, 0, 0);
        assert_eq!(stats.summary().cycles, 1);
        assert!(stats.summary().compute.max_us >= 9.9e6);
    }
}
