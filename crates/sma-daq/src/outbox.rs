//! What a device has to send, queued so that sending never blocks it.
//!
//! A device that waits for its host to read can be starved: a host that is
//! alive but stopped (`SIGSTOP`, a hung program) fills the link's buffers,
//! a blocking write then never returns, and neither the watchdog nor the
//! temperature check runs. A device therefore queues encoded frames here
//! and hands the link only what it accepts now ([`pending`](Outbox::pending),
//! [`consume`](Outbox::consume)), every pass of its loop.
//!
//! The queue is bounded. Streamed samples may use only part of it
//! ([`STREAM_SHARE`]) and are dropped when it is full; the stream's sequence
//! number counts every sample, so a host sees how many it missed. A reply
//! that does not fit is dropped too: its host is not reading, and will
//! retry or time out. `no_std`, no allocator.

use crate::protocol::{Frame, MAX_WIRE_FRAME, Response, encode};

/// Bytes an [`Outbox`] holds by default: twenty of the longest frames.
pub const DEFAULT_CAPACITY: usize = 20 * MAX_WIRE_FRAME;

/// Part of an outbox that streamed samples may fill, as a fraction
/// `1 / STREAM_SHARE`; the rest stays free for replies.
pub const STREAM_SHARE: usize = 2;

/// A bounded queue of encoded frames.
#[derive(Debug, Clone)]
pub struct Outbox<const N: usize = DEFAULT_CAPACITY> {
    buf: [u8; N],
    start: usize,
    end: usize,
    dropped_samples: u32,
    dropped_replies: u32,
}

impl<const N: usize> Default for Outbox<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Outbox<N> {
    /// An empty outbox.
    pub const fn new() -> Self {
        Self {
            buf: [0; N],
            start: 0,
            end: 0,
            dropped_samples: 0,
            dropped_replies: 0,
        }
    }

    /// Queues `frame`; returns whether it was queued (a `Stream` sample
    /// beyond its share, or any frame beyond the capacity, is dropped and
    /// counted).
    pub fn push(&mut self, frame: &Frame<Response>) -> bool {
        let mut wire = [0u8; MAX_WIRE_FRAME];
        let Ok(n) = encode(frame, &mut wire) else {
            // Every response fits a frame; one that did not is never sent torn.
            self.dropped_replies = self.dropped_replies.saturating_add(1);
            return false;
        };
        let is_sample = matches!(frame.body, Response::Stream(_));
        let room = if is_sample { N / STREAM_SHARE } else { N };
        if self.len() + n > room {
            if is_sample {
                self.dropped_samples = self.dropped_samples.saturating_add(1);
            } else {
                self.dropped_replies = self.dropped_replies.saturating_add(1);
            }
            return false;
        }
        if self.end + n > N {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        self.buf[self.end..self.end + n].copy_from_slice(&wire[..n]);
        self.end += n;
        true
    }

    /// The bytes waiting to be sent, oldest first.
    pub fn pending(&self) -> &[u8] {
        &self.buf[self.start..self.end]
    }

    /// Marks the first `n` pending bytes as sent.
    pub fn consume(&mut self, n: usize) {
        self.start = (self.start + n).min(self.end);
        if self.start == self.end {
            self.start = 0;
            self.end = 0;
        }
    }

    /// Bytes waiting.
    pub fn len(&self) -> usize {
        self.end - self.start
    }

    /// Whether nothing is waiting.
    pub fn is_empty(&self) -> bool {
        self.start == self.end
    }

    /// Stream samples dropped so far because the host did not read.
    pub fn dropped_samples(&self) -> u32 {
        self.dropped_samples
    }

    /// Replies dropped so far because the host did not read.
    pub fn dropped_replies(&self) -> u32 {
        self.dropped_replies
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Sample, decode};

    fn sample(seq: u16) -> Frame<Response> {
        Frame {
            seq,
            body: Response::Stream(Sample {
                time_us: u64::from(seq),
                voltage_v: 1.0,
                commanded_v: 1.0,
                current_a: 0.4,
                thermocouple_raw: 2100,
                temperature_c: 21.0,
                position_raw: 0,
                contraction_mm: 0.0,
                strain: 0.0,
                status: 0,
            }),
        }
    }

    #[test]
    fn a_host_that_never_reads_costs_samples_not_replies() {
        let mut out = Outbox::<1024>::new();
        let mut queued = 0u16;
        for seq in 0..200 {
            queued += u16::from(out.push(&sample(seq)));
        }
        assert!(out.len() <= 512, "samples stay within their share");
        assert_eq!(u32::from(queued) + out.dropped_samples(), 200);
        assert!(out.dropped_samples() > 0);
        // A reply still fits beside them.
        assert!(out.push(&Frame {
            seq: 9,
            body: Response::Ack
        }));
        assert_eq!(out.dropped_replies(), 0);
        // Replies alone fill it to the capacity, then are dropped.
        for _ in 0..400 {
            out.push(&Frame {
                seq: 9,
                body: Response::Ack,
            });
        }
        assert!(out.len() <= 1024);
        assert!(out.dropped_replies() > 0);
    }

    #[test]
    fn frames_come_out_whole_and_in_order_across_partial_sends() {
        let mut out = Outbox::<600>::new();
        let mut received = Vec::new();
        let mut next = 0u16;
        for round in 0..50 {
            while out.push(&sample(next)) {
                next += 1;
            }
            // The link takes a few bytes at a time.
            let take = (round * 7 + 3) % 40 + 1;
            let n = take.min(out.len());
            received.extend_from_slice(&out.pending()[..n]);
            out.consume(n);
        }
        received.extend_from_slice(out.pending());
        let mut seqs = Vec::new();
        for frame in received.split_mut(|&b| b == 0).filter(|f| !f.is_empty()) {
            let f: Frame<Response> = decode(frame).expect("whole frames");
            seqs.push(f.seq);
        }
        assert!(seqs.len() > 20);
        // Samples that were queued arrive in order; dropped ones leave gaps.
        assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");
    }
}
