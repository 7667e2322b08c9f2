//! Streams and their rate limits (protocol.md, "Timing: holds, streams
//! and `time_scale`").

use std::time::{Duration, Instant};

use super::defs::*;
use super::{Reply, Suite};
use crate::protocol::{ErrorCode, MAX_STREAM_HZ, MIN_STREAM_HZ, Request, Response, Sample, status};

/// Stream samples a wall second the checks ask for.
const WALL_HZ: f64 = 50.0;
/// Samples the rate is measured over.
const SAMPLES: usize = 12;

/// The stream samples (counter, sample) that come within `wait`, at most `n`.
async fn collect(
    s: &mut Suite<'_>,
    n: usize,
    wait: Duration,
) -> std::io::Result<Vec<(u16, Sample)>> {
    let deadline = Instant::now() + wait;
    let mut out = Vec::new();
    while out.len() < n {
        let left = deadline.saturating_duration_since(Instant::now());
        match s.link.next(left).await? {
            Reply::Frame(f) => {
                if let Response::Stream(x) = f.body {
                    out.push((f.seq, x));
                }
            }
            Reply::Garbage(_) => {}
            Reply::Silence => break,
        }
    }
    Ok(out)
}

/// The stream checks; no stream runs after them.
pub(super) async fn run(s: &mut Suite<'_>) -> std::io::Result<()> {
    let ts = f64::from(s.info.time_scale).max(1e-6);
    let wall_max = f64::from(s.info.max_stream_wall_hz);
    let mut bad = vec![0.001, 1001.0, f32::NAN, f32::INFINITY];
    let above_link = (wall_max / ts * 2.0) as f32;
    if (MIN_STREAM_HZ..=MAX_STREAM_HZ).contains(&above_link) {
        bad.push(above_link);
    }
    let requests: Vec<Request<'_>> = bad
        .iter()
        .map(|&rate_hz| Request::StartStream { rate_hz })
        .collect();
    let (ok, ev) = s.refused(&requests, ErrorCode::BadValue).await?;
    s.ask(&Request::StopStream).await?;
    s.link.drain(Duration::from_millis(30)).await?;
    s.record(
        &STREAM_RATE_RANGE,
        ok,
        format!("max_stream_wall_hz {wall_max}, time_scale {ts}: {ev}"),
    );
    let rate_hz =
        (WALL_HZ / ts).clamp(f64::from(MIN_STREAM_HZ), (wall_max / ts).min(1000.0)) as f32;
    samples(s, rate_hz).await?;
    restart_and_stop(s, rate_hz).await
}

/// `stream-samples`: the rate kept, the counter without gaps.
async fn samples(s: &mut Suite<'_>, rate_hz: f32) -> std::io::Result<()> {
    let start = s.ask(&Request::StartStream { rate_hz }).await?;
    let period_us = 1e6 / f64::from(rate_hz);
    let wall_period = s.wall(period_us * 1e-6);
    let got = collect(
        s,
        SAMPLES,
        wall_period * (2 * SAMPLES as u32) + s.link.timeout(),
    )
    .await?;
    let counters: Vec<u16> = got.iter().map(|(c, _)| *c).collect();
    let times: Vec<u64> = got.iter().map(|(_, x)| x.time_us).collect();
    let diffs: Vec<f64> = times
        .windows(2)
        .map(|w| w[1] as f64 - w[0] as f64)
        .collect();
    let mean = if diffs.is_empty() {
        f64::NAN
    } else {
        diffs.iter().sum::<f64>() / diffs.len() as f64
    };
    let ok = start.reply.is_ack(start.seq)
        && got.len() == SAMPLES
        && counters.iter().enumerate().all(|(i, &c)| c as usize == i)
        && (mean - period_us).abs() <= period_us * 0.01 + 1.0
        && diffs
            .iter()
            .all(|d| (d - period_us).abs() <= period_us * 0.1 + 1.0)
        && got.iter().all(|(_, x)| x.status & status::STREAMING != 0);
    s.record(
        &STREAM_SAMPLES,
        ok,
        format!(
            "{}; then {} samples, counters {counters:?}, device times {times:?} µs: mean period {mean:.1} µs against {period_us:.1}",
            start.line,
            got.len()
        ),
    );
    Ok(())
}

/// `stream-restart` and `stream-stop`.
async fn restart_and_stop(s: &mut Suite<'_>, rate_hz: f32) -> std::io::Result<()> {
    let period = s.wall(1.0 / f64::from(rate_hz));
    let again = s.ask(&Request::StartStream { rate_hz }).await?;
    let first = collect(s, 1, period * 3 + s.link.timeout()).await?;
    s.record(
        &STREAM_RESTART,
        again.reply.is_ack(again.seq) && first.first().is_some_and(|(c, _)| *c == 0),
        format!(
            "{}; the next stream sample's counter: {:?}",
            again.line,
            first.first().map(|(c, _)| *c)
        ),
    );
    let stop = s.ask(&Request::StopStream).await?;
    let late = collect(s, usize::MAX, period * 3 + Duration::from_millis(50)).await?;
    let after = s.ask(&Request::ReadSample).await?;
    let ok = stop.reply.is_ack(stop.seq)
        && late.is_empty()
        && after
            .reply
            .sample(after.seq)
            .is_some_and(|x| x.status & status::STREAMING == 0);
    s.record(
        &STREAM_STOP,
        ok,
        format!(
            "{}; {} stream sample(s) in the 3 periods after; {}",
            stop.line,
            late.len(),
            after.line
        ),
    );
    Ok(())
}
