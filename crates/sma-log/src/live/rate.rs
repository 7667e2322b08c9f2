//! What the viewer is sent of a topic that comes faster than it can draw:
//! a token bucket per topic, on the host's wall clock.
//!
//! A topic gets at most `rate` messages a wall-clock second, with a burst
//! of one second's worth; what comes faster is thinned (not offered to the
//! clients, counted). A session that runs as fast as the CPU allows
//! (`sma learn`, `sma test` on the simulated wire) offers hundreds of
//! thousands of messages a second, far more than a plot shows or a 60 Hz
//! screen redraws, and serving them all takes the CPU from the session.
//! The log (`--log`) is not thinned: it has every message.

use std::time::Instant;

/// One topic's bucket.
#[derive(Debug, Clone)]
pub(super) struct Bucket {
    /// Messages a second; 0: every message passes.
    rate: f64,
    tokens: f64,
    last: Option<Instant>,
}

impl Bucket {
    pub(super) fn new(rate: u32) -> Self {
        Self {
            rate: f64::from(rate),
            tokens: f64::from(rate),
            last: None,
        }
    }

    /// Whether a message at `now` passes (and takes a token).
    pub(super) fn admit(&mut self, now: Instant) -> bool {
        if self.rate == 0.0 {
            return true;
        }
        if let Some(last) = self.last {
            let refill = now.saturating_duration_since(last).as_secs_f64() * self.rate;
            self.tokens = (self.tokens + refill).min(self.rate);
        }
        self.last = Some(now);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_burst_of_one_second_then_the_rate() {
        let mut b = Bucket::new(1000);
        let t0 = Instant::now();
        let passed = (0..5000).filter(|_| b.admit(t0)).count();
        assert_eq!(passed, 1000, "one second's worth at once");
        assert!(!b.admit(t0));
        // 1 ms later: one more; 10 ms later: ten more.
        assert!(b.admit(t0 + Duration::from_millis(1)));
        assert!(!b.admit(t0 + Duration::from_millis(1)));
        let t = t0 + Duration::from_millis(11);
        assert_eq!((0..100).filter(|_| b.admit(t)).count(), 10);
        // A long pause refills no more than the burst.
        let t = t + Duration::from_secs(60);
        assert_eq!((0..5000).filter(|_| b.admit(t)).count(), 1000);
    }

    #[test]
    fn a_steady_stream_is_thinned_to_the_rate() {
        let mut b = Bucket::new(100);
        let t0 = Instant::now();
        // 10,000 messages evenly over 10 s: the burst, then 100 a second.
        let passed = (0..10_000)
            .filter(|i| b.admit(t0 + Duration::from_millis(*i)))
            .count();
        assert!((1080..=1110).contains(&passed), "{passed}");
    }

    #[test]
    fn rate_zero_passes_everything() {
        let mut b = Bucket::new(0);
        let t0 = Instant::now();
        assert!((0..10_000).all(|_| b.admit(t0)));
    }
}
