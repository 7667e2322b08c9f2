//! Tests of the plots: what is computed before drawing, and that it draws.

use super::axes::bounds;
use super::lines::{clip, continuous};
use super::loops::{MAX_EPISODES, SHOWN_EPISODES, draw_loops, thousands};
use super::time::{STRAIN_DESC, TEMPERATURE_DESC, VOLTAGE_DESC};
use super::*;

/// A log of `episodes` episodes of `per` samples each, one second apart,
/// each episode starting (after a reset) at a state unrelated to where
/// the last one ended: `(samples, starts)`.
fn learn_log(episodes: usize, per: usize) -> (Vec<(f64, f64, f64)>, Vec<f64>) {
    let (mut samples, mut starts) = (Vec::new(), Vec::new());
    let mut t = 0.0;
    for e in 0..episodes {
        starts.push(t);
        // Episode e lives at its own strain level, so a line joining two
        // episodes would show as a change of level inside a polyline.
        let level = e as f64;
        for k in 0..per {
            samples.push((t, 20.0 + 10.0 * k as f64, level));
            t += 1.0;
        }
    }
    (samples, starts)
}

fn in_range(p: (f64, f64), x: (f64, f64), y: (f64, f64)) -> bool {
    (x.0..=x.1).contains(&p.0) && (y.0..=y.1).contains(&p.1)
}

#[test]
fn continuous_pieces_end_at_starts_jumps_backward_time_and_missing_values() {
    let t = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 40.0, 41.0, 42.0, 30.0, 31.0];
    let bad = 4; // not drawable
    let pieces = continuous(&t, &[2.0], |i| i != bad);
    let ranges: Vec<_> = pieces.iter().map(|p| p.1.clone()).collect();
    assert_eq!(
        ranges,
        [0..2, 2..4, 5..6, 6..9, 9..11],
        "a start at 2 s, the missing sample 4, the jump 5 → 40 s and the step back 42 → 30 s"
    );
    assert_eq!(pieces[0].0, None, "before the first start");
    assert!(pieces[1..].iter().all(|p| p.0 == Some(0)));
}

#[test]
fn a_reset_between_episodes_is_never_joined_by_a_line() {
    for episodes in [40, 400] {
        let (samples, starts) = learn_log(episodes, 4);
        let plot = LoopPlot::of_log(&samples, &starts, &[], "log");
        let lines: Vec<&Polyline> = plot.traces.iter().flat_map(|t| &t.lines).collect();
        assert!(!lines.is_empty());
        for l in lines {
            let level = l[0].1;
            assert!(
                l.iter().all(|p| p.1 == level),
                "{episodes} episodes: a polyline spans two episodes: {l:?}"
            );
        }
    }
    // The same samples with no starts are one line (no time jumps).
    let (samples, _) = learn_log(40, 4);
    let plot = LoopPlot::of_log(&samples, &[], &[], "log");
    assert_eq!(plot.traces[0].lines.len(), 1);
}

#[test]
fn a_long_log_draws_a_few_evenly_spread_episodes_and_names_them() {
    let (samples, starts) = learn_log(1000, 3);
    let numbers: Vec<u64> = (1..=1000).collect();
    let plot = LoopPlot::of_log(&samples, &starts, &numbers, "learn.mcap");
    assert!(plot.traces.len() <= SHOWN_EPISODES && plot.traces.len() >= 2);
    assert_eq!(plot.shown.len(), plot.traces.len());
    assert_eq!(plot.shown.first(), Some(&1));
    assert_eq!(plot.shown.last(), Some(&1000));
    let gaps: Vec<u64> = plot.shown.windows(2).map(|w| w[1] - w[0]).collect();
    assert!(
        gaps.iter().all(|g| (150..=250).contains(g)),
        "evenly spread: {:?}",
        plot.shown
    );
    for (trace, n) in plot.traces.iter().zip(&plot.shown) {
        assert_eq!(
            trace.label.as_deref(),
            Some(format!("episode {}", thousands(*n)).as_str())
        );
        // Episode n is at strain level n - 1.
        assert!(trace.lines.iter().flatten().all(|p| p.1 == (*n - 1) as f64));
    }
    let label = shown_label(&plot.shown, 1000);
    assert!(label.starts_with("episodes 1, ") && label.ends_with(" and 1,000 of 1,000"));
    assert!(plot.title.contains(&label), "{}", plot.title);
    let d = plot.density.as_ref().expect("a density behind");
    assert_eq!(d.counts.iter().map(|&c| c as usize).sum::<usize>(), 3000);

    // A short log is drawn whole, as one series.
    let (samples, starts) = learn_log(MAX_EPISODES, 3);
    let plot = LoopPlot::of_log(&samples, &starts, &[], "learn.mcap");
    assert!(plot.density.is_none() && plot.shown.is_empty());
    assert_eq!(plot.traces.len(), 1);
    assert_eq!(plot.traces[0].label.as_deref(), Some("measured strain"));
    assert_eq!(plot.traces[0].lines.len(), MAX_EPISODES);
    assert_eq!(plot.title, "Hysteresis: learn.mcap");
}

#[test]
fn episode_labels_read_well() {
    assert_eq!(thousands(1), "1");
    assert_eq!(thousands(999), "999");
    assert_eq!(thousands(20_000), "20,000");
    assert_eq!(thousands(1_234_567), "1,234,567");
    assert_eq!(shown_label(&[7], 10), "episode 7 of 10");
    assert_eq!(
        shown_label(&[1, 4_000, 20_000], 20_000),
        "episodes 1, 4,000 and 20,000 of 20,000"
    );
}

#[test]
fn every_point_drawn_lies_inside_the_axes() {
    // Missing and infinite values, and an outlier, among ordinary ones.
    let (mut samples, starts) = learn_log(300, 5);
    samples[7].1 = f64::NAN;
    samples[20].2 = f64::INFINITY;
    samples[33].1 = f64::NEG_INFINITY;
    samples[50].2 = 1e6;
    for n in [40, 300] {
        let plot = LoopPlot::of_log(&samples[..n * 5], &starts[..n], &[], "log");
        assert!(plot.x.0.is_finite() && plot.x.1.is_finite());
        assert!(
            plot.y.1 >= 1e6,
            "the outlier is in range, not drawn outside it"
        );
        let mut drawn = 0;
        for p in plot.points() {
            assert!(
                in_range(p, plot.x, plot.y),
                "{p:?} outside {:?} {:?}",
                plot.x,
                plot.y
            );
            drawn += 1;
        }
        assert!(drawn > 0);
    }
    let series = LoopPlot::of_series(
        &[(
            "data",
            vec![(0.0, 1.0), (f64::NAN, 2.0), (3.0, 4.0), (5.0, 0.5)],
        )],
        "fit",
    );
    assert_eq!(series.traces[0].lines.len(), 2, "broken at the NaN");
    assert!(series.points().all(|p| in_range(p, series.x, series.y)));

    // A time window: lines, goal bands and marks all inside it.
    let samples: Vec<TimeSample> = (0..200)
        .map(|i| TimeSample {
            t_s: i as f64,
            strain_pct: if i == 50 {
                f64::NAN
            } else {
                (i % 7) as f64 * 0.5
            },
            temperature_c: 20.0 + (i % 11) as f64 * 5.0,
            voltage_v: (i % 5) as f64 * 0.6,
        })
        .collect();
    let goals = [(-50.0, 60.0, 1.0, 0.9, 1.1), (60.0, 500.0, 2.0, 1.9, 2.1)];
    let plot = TimePlot::new(
        &samples[20..120],
        &[0.0, 60.0, 100.0],
        &goals,
        &[10.0, 70.0, 130.0],
        Some(120.0),
        "test",
    );
    assert_eq!(plot.x, (20.0, 119.0));
    assert_eq!(plot.settled, [70.0], "marks outside the window are dropped");
    assert!(
        plot.goals
            .iter()
            .all(|g| g.0 >= plot.x.0 && g.1 <= plot.x.1)
    );
    assert_eq!(plot.panels.len(), 3);
    let descs: Vec<&str> = plot.panels.iter().map(|p| p.y_desc).collect();
    assert_eq!(descs, [STRAIN_DESC, TEMPERATURE_DESC, VOLTAGE_DESC]);
    assert!(plot.panels[1].y.1 >= 120.0, "the cutoff is in range");
    assert_eq!(plot.panels[1].levels.len(), 1);
    for panel in &plot.panels {
        let points: Vec<(f64, f64)> = panel
            .traces
            .iter()
            .flat_map(|t| t.lines.iter().flatten().copied())
            .collect();
        assert!(!points.is_empty(), "{}", panel.y_desc);
        for p in points {
            assert!(in_range(p, plot.x, panel.y), "{}: {p:?}", panel.y_desc);
        }
    }
    // Strain breaks at the starts at 60 and 100 s and at the NaN at 50 s.
    assert_eq!(plot.panels[0].traces[0].lines.len(), 4);
    // The voltage is drawn as steps: flat between samples.
    let steps = &plot.panels[2].traces[0].lines[0];
    assert!(steps.chunks(2).all(|c| c.len() < 2 || c[0].1 == c[1].1));
}

#[test]
fn a_constant_gets_a_readable_range_around_it() {
    for v in [0.0, 21.0, -3.0] {
        let (_, y) = bounds([(0.0, v), (1.0, v)].into_iter());
        assert!(y.0 < v && v < y.1 && y.1 - y.0 >= 1.0, "{v}: {y:?}");
    }
    let (_, y) = bounds([(0.0, 1.0), (1.0, 2.0)].into_iter());
    assert!((y.0 - 0.96).abs() < 1e-12 && (y.1 - 2.04).abs() < 1e-12);
}

#[test]
fn clipping_cuts_a_line_at_the_edges() {
    let cut = clip(
        &[(-1.0, 0.5), (0.5, 0.5), (0.5, 2.0), (0.8, 0.2)],
        (0.0, 1.0),
        (0.0, 1.0),
    );
    // The last segment crosses y = 1 at x = 0.5 + 0.3 · (1 / 1.8).
    let want = [
        vec![(0.0, 0.5), (0.5, 0.5), (0.5, 1.0)],
        vec![(0.5 + 0.3 / 1.8, 1.0), (0.8, 0.2)],
    ];
    assert_eq!(cut.len(), want.len(), "{cut:?}");
    for (got, want) in cut.iter().zip(&want) {
        assert_eq!(got.len(), want.len(), "{cut:?}");
        for (g, w) in got.iter().zip(want) {
            assert!(
                (g.0 - w.0).abs() < 1e-12 && (g.1 - w.1).abs() < 1e-12,
                "{cut:?}"
            );
        }
    }
    assert!(clip(&[(2.0, 2.0), (3.0, 3.0)], (0.0, 1.0), (0.0, 1.0)).is_empty());
}

/// The bug this guards against: a wide line that doubles back on
/// itself, stroked by plotters as one polygon, threw spikes across the
/// picture. Every pixel outside the plotting area but the axes' own
/// labels, ticks and title stays white.
#[test]
fn a_loop_that_doubles_back_stays_inside_its_axes() {
    // Heating and cooling back along nearly the same path, many times,
    // with tiny sideways offsets: near-reversals at every turn.
    let mut pts = Vec::new();
    for k in 0..400 {
        let f = (k % 2) as f64;
        let a = 20.0 + (k % 9) as f64 * 9.0;
        pts.push((a + f * 0.01, 0.1 + (k % 13) as f64 * 0.25));
        pts.push((a + 40.0, 3.0 - (k % 5) as f64 * 0.02 + f * 0.001));
    }
    let plot = LoopPlot::of_series(&[("strain", pts)], "");
    let (w, h) = SIZE;
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, SIZE).into_drawing_area();
        root.fill(&WHITE).expect("fill");
        draw_loops(&root, &plot).expect("drawn");
        root.present().expect("present");
    }
    let white = |x: u32, y: u32| {
        let i = ((y * w + x) * 3) as usize;
        buf[i..i + 3] == [255, 255, 255]
    };
    // The margins: the right and bottom edges, and the top edge above
    // the caption, are never drawn on.
    for y in 0..h {
        for x in w - 12..w {
            assert!(
                white(x, y),
                "pixel ({x}, {y}) in the right margin is drawn on"
            );
        }
    }
    for x in 0..w {
        for y in (h - 6..h).chain(0..3) {
            assert!(white(x, y), "pixel ({x}, {y}) in a margin is drawn on");
        }
    }
}
