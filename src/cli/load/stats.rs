//! Percentiles of recorded durations.

use std::time::Duration;

/// Durations in microseconds, sorted on demand.
#[derive(Default)]
pub struct Samples(Vec<u64>);

impl Samples {
    /// Records one duration.
    pub fn push(&mut self, d: Duration) {
        self.0.push(d.as_micros().min(u64::MAX as u128) as u64);
    }

    /// Adds another set.
    pub fn extend(&mut self, other: Samples) {
        self.0.extend(other.0);
    }

    /// p50, p90, p99, max in milliseconds (sorts).
    pub fn summary(&mut self) -> Summary {
        self.0.sort_unstable();
        let q = |p: f64| -> f64 {
            if self.0.is_empty() {
                return 0.0;
            }
            let i = ((self.0.len() as f64 * p).ceil() as usize).clamp(1, self.0.len()) - 1;
            self.0[i] as f64 / 1000.0
        };
        Summary {
            p50: q(0.50),
            p90: q(0.90),
            p99: q(0.99),
            max: q(1.0),
        }
    }
}

/// Percentiles, ms.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Summary {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "p50 {:.2}  p90 {:.2}  p99 {:.2}  max {:.2} ms",
            self.p50, self.p90, self.p99, self.max
        )
    }
}
