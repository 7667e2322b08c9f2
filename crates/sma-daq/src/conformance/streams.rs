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

/// The device time a stream started, as its samples imply: sample `c`
/// comes `(c + 1)` periods after it. `None` unless every sample agrees
/// (to 1 µs), so a counter that does not count every sample (a gap with
/// no time to match, a counter that repeats or does not start at the
/// request) shows; a gap the device counted (samples it skipped when it
/// fell behind, or dropped when the host read late) does not.
fn implied_start(got: &[(u16, Sample)], period_us: u64) -> Option<i128> {
    let starts: Vec<i128> = got
        .iter()
        .map(|(c, x)| i128::from(x.time_us) - (i128::from(*c) + 1) * i128::from(period_us))
        .collect();
    let first = *starts.first()?;
    starts
        .iter()
        .all(|&t| (t - first).abs() <= 1)
        .then_some(first)
}

/// The device's clock now, from a `ReadSample`.
async fn device_now(s: &mut Suite<'_>) -> std::io::Result<Option<u64>> {
    let ex = s.ask(&Request::ReadSample).await?;
    Ok(ex.reply.sample(ex.seq).map(|x| x.time_us))
}

/// The stream period a device uses for `rate_hz`, whole µs.
fn period_of(rate_hz: f32) -> u64 {
    (1e6 / f64::from(rate_hz)).round().max(1.0) as u64
}

/// `stream-samples`: the rate kept, every sample counted.
async fn samples(s: &mut Suite<'_>, rate_hz: f32) -> std::io::Result<()> {
    let before = device_now(s).await?;
    let start = s.ask(&Request::StartStream { rate_hz }).await?;
    let period_us = period_of(rate_hz);
    let period = period_us as f64;
    let wall_period = s.wall(period * 1e-6);
    let got = collect(
        s,
        SAMPLES,
        wall_period * (2 * SAMPLES as u32) + s.link.timeout(),
    )
    .await?;
    let counters: Vec<u16> = got.iter().map(|(c, _)| *c).collect();
    let times: Vec<u64> = got.iter().map(|(_, x)| x.time_us).collect();
    // The period between consecutive samples, per sample counted.
    let per: Vec<f64> = got
        .windows(2)
        .map(|w| {
            let n = f64::from(w[1].0.wrapping_sub(w[0].0)).max(1.0);
            (w[1].1.time_us as f64 - w[0].1.time_us as f64) / n
        })
        .collect();
    let mean = if per.is_empty() {
        f64::NAN
    } else {
        per.iter().sum::<f64>() / per.len() as f64
    };
    let t0 = implied_start(&got, period_us);
    let gaps: u32 = got
        .windows(2)
        .map(|w| u32::from(w[1].0.wrapping_sub(w[0].0)).saturating_sub(1))
        .sum();
    let ok = start.reply.is_ack(start.seq)
        && got.len() == SAMPLES
        && got.windows(2).all(|w| w[1].0 > w[0].0)
        && t0.zip(before).is_some_and(|(t0, b)| t0 >= i128::from(b))
        && (mean - period).abs() <= period * 0.01 + 1.0
        && per.iter().all(|d| (d - period).abs() <= period * 0.1 + 1.0)
        && got.iter().all(|(_, x)| x.status & status::STREAMING != 0);
    s.record(
        &STREAM_SAMPLES,
        ok,
        format!(
            "device time {before:?} µs before; {}; then {} samples, counters {counters:?} ({gaps} counted as skipped or dropped), device times {times:?} µs: mean period {mean:.1} µs against {period:.1}, implying a start at {t0:?} µs",
            start.line,
            got.len()
        ),
    );
    Ok(())
}

/// `stream-restart` and `stream-stop`.
async fn restart_and_stop(s: &mut Suite<'_>, rate_hz: f32) -> std::io::Result<()> {
    let period_us = period_of(rate_hz);
    let period = s.wall(period_us as f64 * 1e-6);
    let before = device_now(s).await?;
    let again = s.ask(&Request::StartStream { rate_hz }).await?;
    let first = collect(s, 2, period * 4 + s.link.timeout()).await?;
    // Counter 0 one period after the restart, or a later counter whose
    // time says the samples before it were counted (skipped by a device
    // that fell behind): never the old stream going on, whose counter
    // implies a start before `before`. The period is the one the two
    // samples show (the rate itself is `stream-samples`' to check).
    let shown_us = match first.as_slice() {
        [(c0, a), (c1, b)] if c1 != c0 => {
            b.time_us.saturating_sub(a.time_us) / u64::from(c1.wrapping_sub(*c0))
        }
        _ => period_us,
    };
    let t0 = implied_start(&first, shown_us);
    s.record(
        &STREAM_RESTART,
        again.reply.is_ack(again.seq)
            && first.len() == 2
            && t0.zip(before).is_some_and(|(t0, b)| t0 >= i128::from(b)),
        format!(
            "device time {before:?} µs before; {}; the next stream samples' counters and times: {:?}, implying a start at {t0:?} µs",
            again.line,
            first
                .iter()
                .map(|(c, x)| (*c, x.time_us))
                .collect::<Vec<_>>()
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
