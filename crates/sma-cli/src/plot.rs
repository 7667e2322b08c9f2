//! Plots, as SVG or PNG by the file's extension: hysteresis loops, time
//! histories with the goal's tolerance band, learning curves, and the policy
//! as a heat map.

use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use crate::error::CliError;

/// Default plot size, pixels.
pub const SIZE: (u32, u32) = (1024, 640);

fn fail(path: &Path, e: impl std::fmt::Display) -> CliError {
    CliError::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(format!("plotting failed: {e}")),
    }
}

/// Draws with `draw` on an SVG or PNG of `path`.
fn render(
    path: &Path,
    size: (u32, u32),
    draw: impl Fn(&DrawingArea<SVGBackend, Shift>) -> Result<(), String>,
    draw_png: impl Fn(&DrawingArea<BitMapBackend, Shift>) -> Result<(), String>,
) -> Result<(), CliError> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        // Both are drawn away from the target (in memory, or in a temporary
        // file beside it) and then put in place atomically.
        Some("svg") => {
            let mut text = String::new();
            {
                let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
                root.fill(&WHITE).map_err(|e| fail(path, e))?;
                draw(&root).map_err(|e| fail(path, e))?;
                root.present().map_err(|e| fail(path, e))?;
            }
            crate::atomic::write(path, text.as_bytes())
        }
        Some("png") => crate::atomic::write_via_path(path, ".png", |tmp| {
            let root = BitMapBackend::new(tmp, size).into_drawing_area();
            root.fill(&WHITE).map_err(|e| fail(path, e))?;
            draw_png(&root).map_err(|e| fail(path, e))?;
            root.present().map_err(|e| fail(path, e))
        }),
        _ => Err(CliError::Usage(format!(
            "{}: the plot file must end in .svg or .png",
            path.display()
        ))),
    }
}

/// Every series of points, drawn by one generic function for both backends,
/// on a picture of `$size` pixels.
macro_rules! both {
    ($path:expr, $size:expr, $f:ident, $($arg:expr),*) => {
        render($path, $size, |root| $f(root, $($arg),*), |root| $f(root, $($arg),*))
    };
}

fn bounds(points: impl Iterator<Item = (f64, f64)>) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in points {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if !x0.is_finite() {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let pad = |a: f64, b: f64| {
        // A constant (a sweep's voltage of 0 V) gets a range around it, not
        // one of 1e-9 that labels every tick alike.
        let d = if b - a > 1e-9 * (1.0 + a.abs().max(b.abs())) {
            (b - a) * 0.04
        } else {
            (a.abs() * 0.05).max(0.5)
        };
        (a - d, b + d)
    };
    (pad(x0, x1), pad(y0, y1))
}

/// At most `n` points, evenly picked, so big logs plot quickly and small.
pub fn thin<T: Copy>(points: &[T], n: usize) -> Vec<T> {
    if points.len() <= n {
        return points.to_vec();
    }
    (0..n)
        .map(|i| points[i * (points.len() - 1) / (n - 1)])
        .collect()
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The largest font size, up to 26, at which `caption` fits across `root`
/// (down to 14: a longer caption is cut by the edges, never wrapped).
fn caption_size<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, caption: &str) -> u32 {
    let room = root.dim_in_pixel().0.saturating_sub(40);
    (14..=26)
        .rev()
        .find(|&size| {
            root.estimate_text_size(caption, &TextStyle::from(("sans-serif", size).into_font()))
                .is_ok_and(|(w, _)| w <= room)
        })
        .unwrap_or(14)
}

/// A chart with a caption and labelled axes, as every line plot here has.
fn axes<'a, DB: DrawingBackend + 'a>(
    root: &'a DrawingArea<DB, Shift>,
    caption: String,
    x: (f64, f64),
    y: (f64, f64),
    x_desc: &str,
    y_desc: &str,
) -> Result<Chart<'a, DB>, String> {
    let size = caption_size(root, &caption);
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", size))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}

/// The legend of a chart.
fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    position: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()
        .map_err(|e| e.to_string())
}

/// A polyline: points joined in order, in data coordinates.
pub type Polyline = Vec<(f64, f64)>;

/// A consecutive step longer than this many times the median step of a log
/// is a jump (a reset the log did not record), not a path.
const GAP_STEPS: f64 = 4.0;

/// Splits the samples at times `t` into continuous pieces, as index ranges,
/// each with the episode it belongs to (the index into `starts` of the last
/// start at or before it; `None` before the first). A piece ends where
///
/// * an episode or case starts (`starts`: plant times, in any order; the
///   sample at or after a start begins the new piece): a reset moves the
///   wire from one state to another without a physical path between them;
/// * a sample is not `drawable` (a field not finite, or missing), which is
///   left out;
/// * time runs backwards or jumps by more than [`GAP_STEPS`] median steps.
///
/// Pieces of one sample are kept (a reached goal can be one sample).
pub fn continuous(
    t: &[f64],
    starts: &[f64],
    drawable: impl Fn(usize) -> bool,
) -> Vec<(Option<usize>, std::ops::Range<usize>)> {
    let mut starts: Vec<f64> = starts.iter().copied().filter(|s| s.is_finite()).collect();
    starts.sort_by(f64::total_cmp);
    let mut steps: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| d.is_finite() && *d > 0.0)
        .collect();
    let gap = if steps.is_empty() {
        f64::INFINITY
    } else {
        let mid = steps.len() / 2;
        let (_, median, _) = steps.select_nth_unstable_by(mid, f64::total_cmp);
        *median * GAP_STEPS
    };
    let episode = |t: f64| starts.partition_point(|&s| s <= t).checked_sub(1);
    let mut pieces: Vec<(Option<usize>, std::ops::Range<usize>)> = Vec::new();
    let mut open = false;
    for i in 0..t.len() {
        if !(t[i].is_finite() && drawable(i)) {
            open = false;
            continue;
        }
        let e = episode(t[i]);
        let joins = open && {
            let dt = t[i] - t[i - 1];
            dt >= 0.0 && dt <= gap && episode(t[i - 1]) == e
        };
        if joins {
            pieces.last_mut().expect("an open piece").1.end = i + 1;
        } else {
            pieces.push((e, i..i + 1));
        }
        open = true;
    }
    pieces
}

/// The part of segment `a`–`b` inside the rectangle `x` × `y`
/// (Liang–Barsky), if any.
fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    x: (f64, f64),
    y: (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - x.0),
        (dx, x.1 - a.0),
        (-dy, a.1 - y.0),
        (dy, y.1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let at = |t: f64| {
        (
            (a.0 + t * dx).clamp(x.0, x.1),
            (a.1 + t * dy).clamp(y.0, y.1),
        )
    };
    Some((at(t0), at(t1)))
}

/// `line` cut to the rectangle `x` × `y`: the pieces inside it (a line that
/// leaves and comes back is two pieces). Non-finite points end a piece.
pub fn clip(line: &[(f64, f64)], x: (f64, f64), y: (f64, f64)) -> Vec<Polyline> {
    let inside = |p: (f64, f64)| (x.0..=x.1).contains(&p.0) && (y.0..=y.1).contains(&p.1);
    let mut out: Vec<Polyline> = Vec::new();
    let mut current: Polyline = Vec::new();
    let flush = |current: &mut Polyline, out: &mut Vec<Polyline>| {
        if !current.is_empty() {
            out.push(std::mem::take(current));
        }
    };
    if line.len() == 1 && inside(line[0]) {
        return vec![line.to_vec()];
    }
    for w in line.windows(2) {
        let (a, b) = (w[0], w[1]);
        let finite = a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite();
        match clip_segment(a, b, x, y).filter(|_| finite) {
            Some((p, q)) => {
                if current.last() != Some(&p) {
                    flush(&mut current, &mut out);
                    current.push(p);
                }
                current.push(q);
                if q != b {
                    flush(&mut current, &mut out);
                }
            }
            None => flush(&mut current, &mut out),
        }
    }
    flush(&mut current, &mut out);
    out
}

/// Splits a polyline, in pixels, where it turns by 90° or more, and drops
/// repeated pixels. Plotters strokes a wide line as one polygon with mitred
/// joins and no limit on the inner side: at a near reversal (a loop that
/// heats and cools back along itself) the join's vertex lands far away and
/// the stroke runs out of the axes, across the title. Pieces that never turn
/// that sharply stroke cleanly, and meet end to end.
fn strokes<DB: DrawingBackend>(chart: &Chart<'_, DB>, line: &[(f64, f64)]) -> Vec<Polyline> {
    let mut out: Vec<Polyline> = Vec::new();
    let mut current: Polyline = Vec::new();
    let mut pixels: Vec<(i32, i32)> = Vec::new();
    for &p in line {
        let px = chart.backend_coord(&p);
        if pixels.last() == Some(&px) {
            continue;
        }
        if let [.., a, b] = pixels[..] {
            let (u, v) = ((b.0 - a.0, b.1 - a.1), (px.0 - b.0, px.1 - b.1));
            if i64::from(u.0) * i64::from(v.0) + i64::from(u.1) * i64::from(v.1) <= 0 {
                let last = *current.last().expect("a point");
                out.push(std::mem::take(&mut current));
                current.push(last);
                pixels = vec![b];
            }
        }
        pixels.push(px);
        current.push(p);
    }
    if current.len() == 1 && out.is_empty() {
        // A single point: a dot, as a zero-length line.
        current.push(current[0]);
    }
    if current.len() > 1 {
        out.push(current);
    }
    out
}

/// One series: its polylines, drawn in one colour, with a legend entry if
/// labelled.
#[derive(Debug, Clone)]
pub struct Trace {
    /// The legend entry.
    pub label: Option<String>,
    /// Colour.
    pub color: RGBColor,
    /// Stroke width, pixels.
    pub width: u32,
    /// The continuous pieces.
    pub lines: Vec<Polyline>,
}

/// How often each (temperature, strain) cell was visited: a light 2-D
/// histogram drawn behind the loops of a long log.
#[derive(Debug, Clone)]
pub struct Density {
    /// Cells across, along x.
    pub nx: usize,
    /// Cells up, along y.
    pub ny: usize,
    /// Counts, `ny` rows of `nx`, row 0 at the bottom.
    pub counts: Vec<u32>,
}

/// A temperature–strain picture, computed before anything is drawn: the
/// ranges of its axes, what is drawn in them, and its title.
#[derive(Debug, Clone)]
pub struct LoopPlot {
    /// Title.
    pub title: String,
    /// x (temperature) range of the axes.
    pub x: (f64, f64),
    /// y (strain) range of the axes.
    pub y: (f64, f64),
    /// Visited states, for a long log.
    pub density: Option<Density>,
    /// The loops drawn.
    pub traces: Vec<Trace>,
    /// The episodes drawn, by number, where a long log was thinned to them.
    pub shown: Vec<u64>,
    /// Episodes in the log.
    pub episodes: usize,
}

/// More points than this in a plot are thinned.
pub const MAX_POINTS: usize = 20_000;
/// A log of more episodes than this is thinned to [`SHOWN_EPISODES`]
/// episodes over the density of every state visited.
pub const MAX_EPISODES: usize = 150;
/// Episodes drawn of a long log.
pub const SHOWN_EPISODES: usize = 6;
const DENSITY_CELLS: (usize, usize) = (120, 75);

/// `n` with thousands separated by commas: `20,000`.
pub fn thousands(n: u64) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// Names the episodes drawn of `total`: `episodes 1, 4,000 and 8,000 of 20,000`.
pub fn shown_label(shown: &[u64], total: usize) -> String {
    let names: Vec<String> = shown.iter().map(|&n| thousands(n)).collect();
    let list = match names.as_slice() {
        [] => String::new(),
        [one] => one.clone(),
        [init @ .., last] => format!("{} and {last}", init.join(", ")),
    };
    let word = if shown.len() == 1 {
        "episode"
    } else {
        "episodes"
    };
    format!("{word} {list} of {}", thousands(total as u64))
}

/// `n` indices evenly spread over `0..len`, first and last included.
fn spread(len: usize, n: usize) -> Vec<usize> {
    match (len, n) {
        (0, _) | (_, 0) => Vec::new(),
        _ if len <= n => (0..len).collect(),
        (_, 1) => vec![0],
        _ => (0..n).map(|i| i * (len - 1) / (n - 1)).collect(),
    }
}

/// Thins each polyline so that all of them have at most `max` points
/// together, each in proportion to its length (and keeping its ends).
fn thin_lines(lines: Vec<Polyline>, max: usize) -> Vec<Polyline> {
    let total: usize = lines.iter().map(Vec::len).sum();
    if total <= max {
        return lines;
    }
    lines
        .into_iter()
        .map(|l| {
            let keep = (l.len() * max / total).max(2);
            thin(&l, keep)
        })
        .collect()
}

fn corner_counts(
    lines: &[&Polyline],
    x: (f64, f64),
    y: (f64, f64),
) -> [(usize, SeriesLabelPosition); 4] {
    // A legend takes about a third of the width and a quarter of the height.
    let (wx, wy) = ((x.1 - x.0) * 0.35, (y.1 - y.0) * 0.3);
    let mut counts = [
        (0, SeriesLabelPosition::UpperRight),
        (0, SeriesLabelPosition::UpperLeft),
        (0, SeriesLabelPosition::LowerRight),
        (0, SeriesLabelPosition::LowerLeft),
    ];
    for &(px, py) in lines.iter().flat_map(|l| l.iter()) {
        let (left, right) = (px < x.0 + wx, px > x.1 - wx);
        let (low, high) = (py < y.0 + wy, py > y.1 - wy);
        for (flag, i) in [
            (high && right, 0),
            (high && left, 1),
            (low && right, 2),
            (low && left, 3),
        ] {
            counts[i].0 += usize::from(flag);
        }
    }
    counts
}

/// The corner of the axes where a legend covers the fewest points.
fn quiet_corner(lines: &[&Polyline], x: (f64, f64), y: (f64, f64)) -> SeriesLabelPosition {
    let counts = corner_counts(lines, x, y);
    counts
        .iter()
        .min_by_key(|c| c.0)
        .map_or(SeriesLabelPosition::UpperRight, |c| c.1.clone())
}

impl LoopPlot {
    /// Named series of points, each drawn in its own colour, broken where a
    /// point is not finite and thinned to [`MAX_POINTS`] in all.
    pub fn of_series(series: &[(&str, Vec<(f64, f64)>)], title: &str) -> Self {
        let n_series = series.len().max(1);
        let traces: Vec<Trace> = series
            .iter()
            .enumerate()
            .map(|(i, (name, pts))| {
                let t: Vec<f64> = (0..pts.len()).map(|i| i as f64).collect();
                let lines = continuous(&t, &[], |j| pts[j].0.is_finite() && pts[j].1.is_finite())
                    .into_iter()
                    .map(|(_, r)| pts[r].to_vec())
                    .collect();
                Trace {
                    label: Some(name.to_string()),
                    color: PALETTE[i % PALETTE.len()],
                    width: 2,
                    lines: thin_lines(lines, MAX_POINTS / n_series),
                }
            })
            .collect();
        Self::framed(format!("Hysteresis: {title}"), None, traces, Vec::new(), 0)
    }

    /// The loops of a session log: `samples` are `(t_s, temperature_c,
    /// strain_pct)`, `starts` the plant times its episodes (or cases) began,
    /// `numbers` their numbers (the `n`th start is episode `numbers[n]`, or
    /// `n + 1` past its end). The line breaks at every reset and jump
    /// ([`continuous`]). A log of more than [`MAX_EPISODES`] episodes or
    /// [`MAX_POINTS`] points draws [`SHOWN_EPISODES`] evenly spread
    /// episodes, each in its own colour and named in the legend, over a
    /// light density of every state the log visited.
    pub fn of_log(
        samples: &[(f64, f64, f64)],
        starts: &[f64],
        numbers: &[u64],
        name: &str,
    ) -> Self {
        let t: Vec<f64> = samples.iter().map(|s| s.0).collect();
        let finite = |i: usize| samples[i].1.is_finite() && samples[i].2.is_finite();
        let pieces = continuous(&t, starts, finite);
        let line = |r: &std::ops::Range<usize>| -> Polyline {
            samples[r.clone()].iter().map(|s| (s.1, s.2)).collect()
        };
        let points: usize = pieces.iter().map(|p| p.1.len()).sum();
        let mut episodes: Vec<usize> = pieces.iter().filter_map(|p| p.0).collect();
        episodes.dedup();
        let n_episodes = starts.len().max(episodes.len());
        let number = |e: usize| numbers.get(e).copied().unwrap_or(e as u64 + 1);
        if n_episodes <= MAX_EPISODES && points <= MAX_POINTS || episodes.len() < 2 {
            let lines = thin_lines(pieces.iter().map(|p| line(&p.1)).collect(), MAX_POINTS);
            let trace = Trace {
                label: Some("measured strain".into()),
                color: PALETTE[0],
                width: 2,
                lines,
            };
            return Self::framed(
                format!("Hysteresis: {name}"),
                None,
                vec![trace],
                Vec::new(),
                n_episodes,
            );
        }
        // Episodes with a path to draw (at least two samples), evenly spread.
        let mut with_path: Vec<usize> = pieces
            .iter()
            .filter(|p| p.1.len() > 1)
            .filter_map(|p| p.0)
            .collect();
        with_path.dedup();
        let candidates = if with_path.len() >= SHOWN_EPISODES {
            with_path
        } else {
            episodes
        };
        // Evenly spread over the log's episodes (1, 4,000, 8,000, … of
        // 20,000), each the first with a path at or after its place.
        let mut picked: Vec<usize> = spread(n_episodes, SHOWN_EPISODES)
            .into_iter()
            .map(|target| {
                let at = candidates.partition_point(|&e| e < target);
                candidates[at.min(candidates.len() - 1)]
            })
            .collect();
        picked.dedup();
        let traces = picked
            .iter()
            .enumerate()
            .map(|(k, &e)| Trace {
                label: Some(format!("episode {}", thousands(number(e)))),
                color: PALETTE[k % PALETTE.len()],
                width: 2,
                lines: pieces
                    .iter()
                    .filter(|p| p.0 == Some(e))
                    .map(|p| line(&p.1))
                    .collect(),
            })
            .collect();
        let all: Vec<(f64, f64)> = pieces
            .iter()
            .flat_map(|p| samples[p.1.clone()].iter().map(|s| (s.1, s.2)))
            .collect();
        let shown: Vec<u64> = picked.iter().map(|&e| number(e)).collect();
        Self::framed(
            format!("Hysteresis: {name}"),
            Some(all),
            traces,
            shown,
            n_episodes,
        )
    }

    /// Ranges from everything drawn, every line clipped to them; the
    /// episodes `shown` of a thinned log are named in the title.
    fn framed(
        mut title: String,
        visited: Option<Vec<(f64, f64)>>,
        mut traces: Vec<Trace>,
        shown: Vec<u64>,
        episodes: usize,
    ) -> Self {
        let (x, y) = bounds(
            traces
                .iter()
                .flat_map(|t| t.lines.iter().flatten().copied())
                .chain(visited.iter().flatten().copied()),
        );
        for t in &mut traces {
            t.lines = t.lines.iter().flat_map(|l| clip(l, x, y)).collect();
        }
        if !shown.is_empty() {
            title = format!("{title}, {}", shown_label(&shown, episodes));
        }
        let density = visited.map(|pts| {
            let (nx, ny) = DENSITY_CELLS;
            let mut counts = vec![0u32; nx * ny];
            let cell = |v: f64, r: (f64, f64), n: usize| {
                (((v - r.0) / (r.1 - r.0) * n as f64) as usize).min(n - 1)
            };
            for (px, py) in pts {
                if (x.0..=x.1).contains(&px) && (y.0..=y.1).contains(&py) {
                    counts[cell(py, y, ny) * nx + cell(px, x, nx)] += 1;
                }
            }
            Density { nx, ny, counts }
        });
        Self {
            title,
            x,
            y,
            density,
            traces,
            shown,
            episodes,
        }
    }

    /// Every point drawn.
    pub fn points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.traces
            .iter()
            .flat_map(|t| t.lines.iter().flatten().copied())
    }

    /// The centres of the density's visited cells.
    fn visited_cells(&self) -> Polyline {
        let Some(d) = &self.density else {
            return Vec::new();
        };
        let (wx, wy) = (
            (self.x.1 - self.x.0) / d.nx as f64,
            (self.y.1 - self.y.0) / d.ny as f64,
        );
        (0..d.counts.len())
            .filter(|&k| d.counts[k] > 0)
            .map(|k| {
                (
                    self.x.0 + ((k % d.nx) as f64 + 0.5) * wx,
                    self.y.0 + ((k / d.nx) as f64 + 0.5) * wy,
                )
            })
            .collect()
    }

    fn density_label(&self) -> String {
        format!(
            "measured strain, all {} episodes (density)",
            thousands(self.episodes as u64)
        )
    }
}

const DENSITY_LIGHT: RGBColor = RGBColor(236, 236, 236);
const DENSITY_DARK: RGBColor = RGBColor(120, 120, 120);

fn density_color(level: f64) -> RGBColor {
    let lerp = |a: u8, b: u8| (f64::from(a) + (f64::from(b) - f64::from(a)) * level) as u8;
    RGBColor(
        lerp(DENSITY_LIGHT.0, DENSITY_DARK.0),
        lerp(DENSITY_LIGHT.1, DENSITY_DARK.1),
        lerp(DENSITY_LIGHT.2, DENSITY_DARK.2),
    )
}

/// Draws the pieces of `trace`, labelled in the legend if it has a label.
fn draw_trace<DB: DrawingBackend>(chart: &mut Chart<'_, DB>, trace: &Trace) -> Result<(), String> {
    let style = trace.color.stroke_width(trace.width);
    let pieces: Vec<Polyline> = trace.lines.iter().flat_map(|l| strokes(chart, l)).collect();
    let drawn = chart
        .draw_series(pieces.into_iter().map(|p| PathElement::new(p, style)))
        .map_err(|e| e.to_string())?;
    if let Some(label) = &trace.label {
        drawn
            .label(label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    }
    Ok(())
}

fn draw_loops<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    plot: &LoopPlot,
) -> Result<(), String> {
    let mut chart = axes(
        root,
        plot.title.clone(),
        plot.x,
        plot.y,
        "temperature (°C)",
        "strain (%)",
    )?;
    if let Some(d) = &plot.density {
        let max = d.counts.iter().copied().max().unwrap_or(0).max(1);
        let (wx, wy) = (
            (plot.x.1 - plot.x.0) / d.nx as f64,
            (plot.y.1 - plot.y.0) / d.ny as f64,
        );
        let cells = d
            .counts
            .iter()
            .enumerate()
            .filter(|c| *c.1 > 0)
            .map(|(k, &c)| {
                let (i, j) = (k % d.nx, k / d.nx);
                let (x0, y0) = (plot.x.0 + i as f64 * wx, plot.y.0 + j as f64 * wy);
                // Logarithmic: a state visited once still shows.
                let level = (1.0 + f64::from(c)).ln() / (1.0 + f64::from(max)).ln();
                Rectangle::new(
                    [(x0, y0), (x0 + wx, y0 + wy)],
                    density_color(0.15 + 0.85 * level).filled(),
                )
            });
        chart
            .draw_series(cells)
            .map_err(|e| e.to_string())?
            .label(plot.density_label())
            .legend(|(x, y)| {
                Rectangle::new([(x, y - 6), (x + 20, y + 6)], density_color(0.6).filled())
            });
    }
    for trace in &plot.traces {
        draw_trace(&mut chart, trace)?;
    }
    let mut lines: Vec<&Polyline> = plot.traces.iter().flat_map(|t| t.lines.iter()).collect();
    let visited = plot.visited_cells();
    lines.push(&visited);
    legend(&mut chart, quiet_corner(&lines, plot.x, plot.y))
}

/// Temperature–strain loops, one series each.
pub fn hysteresis(
    path: &Path,
    series: &[(&str, Vec<(f64, f64)>)],
    title: &str,
) -> Result<(), CliError> {
    loops(path, &LoopPlot::of_series(series, title))
}

/// Draws a [`LoopPlot`].
pub fn loops(path: &Path, plot: &LoopPlot) -> Result<(), CliError> {
    both!(path, SIZE, draw_loops, plot)
}

/// A goal held over a time interval: `(t_from_s, t_to_s, goal_pct, lower_pct, upper_pct)`.
pub type GoalSpan = (f64, f64, f64, f64, f64);

fn draw_time_history<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    points: &[(f64, f64)],
    goals: &[GoalSpan],
    title: &str,
) -> Result<(), String> {
    let (xr, yr) = bounds(
        points
            .iter()
            .copied()
            .chain(goals.iter().flat_map(|g| [(g.0, g.3), (g.1, g.4)])),
    );
    let mut chart = axes(
        root,
        format!("Time history: {title}"),
        (xr.0, xr.1),
        (yr.0, yr.1),
        "time (s)",
        "strain (%)",
    )?;
    draw_goals(&mut chart, goals, xr, yr)?;
    let t: Vec<f64> = points.iter().map(|p| p.0).collect();
    let lines: Vec<Polyline> = continuous(&t, &[], |i| points[i].1.is_finite())
        .into_iter()
        .flat_map(|(_, r)| clip(&points[r], xr, yr))
        .collect();
    let trace = Trace {
        label: Some("strain".into()),
        color: PALETTE[0],
        width: 2,
        lines,
    };
    draw_trace(&mut chart, &trace)?;
    let refs: Vec<&Polyline> = trace.lines.iter().collect();
    legend(&mut chart, quiet_corner(&refs, xr, yr))
}

/// The goal bands (clipped to the axes) and their centre lines.
fn draw_goals<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    goals: &[GoalSpan],
    x: (f64, f64),
    y: (f64, f64),
) -> Result<(), String> {
    if goals.is_empty() {
        return Ok(());
    }
    let band = RGBColor(44, 160, 44);
    let (cx, cy) = (|v: f64| v.clamp(x.0, x.1), |v: f64| v.clamp(y.0, y.1));
    chart
        .draw_series(goals.iter().map(|g| {
            Rectangle::new(
                [(cx(g.0), cy(g.3)), (cx(g.1), cy(g.4))],
                band.mix(0.2).filled(),
            )
        }))
        .map_err(|e| e.to_string())?
        .label("goal ± tolerance")
        .legend(move |(x, y)| {
            Rectangle::new([(x, y - 5), (x + 20, y + 5)], band.mix(0.3).filled())
        });
    chart
        .draw_series(
            goals
                .iter()
                .flat_map(|g| clip(&[(g.0, g.2), (g.1, g.2)], x, y))
                .map(|l| PathElement::new(l, band.stroke_width(1))),
        )
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Strain against time, with the goal bands.
pub fn time_history(
    path: &Path,
    points: &[(f64, f64)],
    goals: &[GoalSpan],
    title: &str,
) -> Result<(), CliError> {
    let points = thin(points, MAX_POINTS);
    both!(path, SIZE, draw_time_history, &points, goals, title)
}

/// One sample of a time history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeSample {
    /// Plant time, s.
    pub t_s: f64,
    /// Strain, %.
    pub strain_pct: f64,
    /// Temperature, °C.
    pub temperature_c: f64,
    /// Voltage held during the hold that ended at `t_s`, V.
    pub voltage_v: f64,
}

/// One panel of a [`TimePlot`].
#[derive(Debug, Clone)]
pub struct Panel {
    /// y label, with unit.
    pub y_desc: &'static str,
    /// y range.
    pub y: (f64, f64),
    /// The lines.
    pub traces: Vec<Trace>,
    /// Horizontal reference lines: value and legend entry.
    pub levels: Vec<(f64, String)>,
}

/// Stacked panels over one time axis, computed before anything is drawn:
/// strain with the goal bands, temperature with the over-temperature
/// cutoff, and the voltage applied as steps.
#[derive(Debug, Clone)]
pub struct TimePlot {
    /// Title.
    pub title: String,
    /// Time range, s.
    pub x: (f64, f64),
    /// Goal bands, on the strain panel.
    pub goals: Vec<GoalSpan>,
    /// Instants each case settled, s: a vertical mark across every panel.
    pub settled: Vec<f64>,
    /// Strain, temperature, voltage.
    pub panels: Vec<Panel>,
}

impl TimePlot {
    /// The panels of `samples` (thinned to [`MAX_POINTS`]), broken at the
    /// `starts` of episodes or cases (a reset is not recorded), at jumps and
    /// at missing values ([`continuous`]); `goals` are clipped to the time
    /// range, `settled` instants outside it dropped, and the cutoff
    /// `ceiling_c` (°C) drawn on the temperature panel if the log has one.
    pub fn new(
        samples: &[TimeSample],
        starts: &[f64],
        goals: &[GoalSpan],
        settled: &[f64],
        ceiling_c: Option<f64>,
        title: &str,
    ) -> Self {
        let samples = thin(samples, MAX_POINTS);
        let t: Vec<f64> = samples.iter().map(|s| s.t_s).collect();
        let x_of = |pts: &mut dyn Iterator<Item = f64>| {
            pts.filter(|v| v.is_finite())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(v), b.max(v))
                })
        };
        let (x0, x1) = x_of(&mut samples.iter().map(|s| s.t_s));
        let x = if x0 < x1 {
            (x0, x1)
        } else if x0.is_finite() {
            (x0 - 0.5, x0 + 0.5)
        } else {
            (0.0, 1.0)
        };
        let goals: Vec<GoalSpan> = goals
            .iter()
            .filter(|g| g.1 >= x.0 && g.0 <= x.1)
            .map(|g| (g.0.max(x.0), g.1.min(x.1), g.2, g.3, g.4))
            .collect();
        let field = |f: fn(&TimeSample) -> f64| -> Vec<Polyline> {
            continuous(&t, starts, |i| f(&samples[i]).is_finite())
                .into_iter()
                .map(|(_, r)| samples[r].iter().map(|s| (s.t_s, f(s))).collect())
                .collect()
        };
        // The voltage held up to each sample, from the one before it.
        let steps: Vec<Polyline> = continuous(&t, starts, |i| samples[i].voltage_v.is_finite())
            .into_iter()
            .map(|(_, r)| {
                let s = &samples[r];
                let mut line = Vec::with_capacity(2 * s.len());
                for w in s.windows(2) {
                    line.push((w[0].t_s, w[1].voltage_v));
                    line.push((w[1].t_s, w[1].voltage_v));
                }
                line
            })
            .filter(|l| !l.is_empty())
            .collect();
        let strain = field(|s| s.strain_pct);
        let temperature = field(|s| s.temperature_c);
        let range = |lines: &[Polyline], extra: &[f64]| {
            bounds(
                lines
                    .iter()
                    .flatten()
                    .map(|p| (x.0, p.1))
                    .chain(extra.iter().map(|&v| (x.0, v))),
            )
            .1
        };
        let goal_edges: Vec<f64> = goals.iter().flat_map(|g| [g.3, g.4]).collect();
        let ceiling: Vec<f64> = ceiling_c.filter(|c| c.is_finite()).into_iter().collect();
        let volts_range = {
            let r = range(&steps, &[0.0]);
            (r.0.max(0.0).min(r.1 - 1e-9), r.1)
        };
        let panel = |y_desc, y: (f64, f64), label: &str, color, lines: Vec<Polyline>| Panel {
            y_desc,
            y,
            traces: vec![Trace {
                label: Some(label.to_string()),
                color,
                width: 2,
                lines: lines.iter().flat_map(|l| clip(l, x, y)).collect(),
            }],
            levels: Vec::new(),
        };
        let mut panels = vec![
            panel(
                STRAIN_DESC,
                range(&strain, &goal_edges),
                "strain",
                PALETTE[0],
                strain,
            ),
            panel(
                TEMPERATURE_DESC,
                range(&temperature, &ceiling),
                "temperature",
                PALETTE[1],
                temperature,
            ),
            panel(
                VOLTAGE_DESC,
                volts_range,
                "voltage applied",
                PALETTE[4],
                steps,
            ),
        ];
        panels[1].levels = ceiling
            .iter()
            .map(|&c| (c, format!("over-temperature cutoff {c:.0} °C")))
            .collect();
        Self {
            title: format!("Time history: {title}"),
            x,
            goals,
            settled: settled
                .iter()
                .copied()
                .filter(|s| (x.0..=x.1).contains(s))
                .collect(),
            panels,
        }
    }
}

/// The strain axis label.
pub const STRAIN_DESC: &str = "strain (%)";
/// The temperature axis label.
pub const TEMPERATURE_DESC: &str = "temperature (°C)";
/// The voltage axis label.
pub const VOLTAGE_DESC: &str = "voltage (V)";

/// Size of a stacked time history, pixels.
pub const PANELS_SIZE: (u32, u32) = (1024, 900);

fn draw_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    plot: &TimePlot,
) -> Result<(), String> {
    let root = root
        .titled(&plot.title, ("sans-serif", 26))
        .map_err(|e| e.to_string())?;
    let h = root.dim_in_pixel().1 as i32;
    // Strain gets the most room; the time labels go under the last panel.
    let areas = root.split_by_breakpoints([] as [i32; 0], [h * 42 / 100, h * 70 / 100]);
    let cutoff = RGBColor(214, 39, 40);
    let mark = RGBColor(90, 90, 90);
    let n = plot.panels.len();
    for (k, (area, panel)) in areas.iter().zip(&plot.panels).enumerate() {
        let last = k + 1 == n;
        let mut chart = ChartBuilder::on(area)
            .margin_left(16)
            .margin_right(24)
            .margin_top(if k == 0 { 4 } else { 14 })
            .margin_bottom(if last { 8 } else { 0 })
            .x_label_area_size(if last { 48 } else { 0 })
            .y_label_area_size(72)
            .build_cartesian_2d(plot.x.0..plot.x.1, panel.y.0..panel.y.1)
            .map_err(|e| e.to_string())?;
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(panel.y_desc)
            .y_labels(if last { 5 } else { 6 })
            .label_style(("sans-serif", 16));
        if last {
            mesh.x_desc("time (s)");
        }
        mesh.draw().map_err(|e| e.to_string())?;
        if k == 0 {
            draw_goals(&mut chart, &plot.goals, plot.x, panel.y)?;
        }
        if !plot.settled.is_empty() {
            let style = ShapeStyle::from(mark.mix(0.7)).stroke_width(1);
            let drawn = chart
                .draw_series(plot.settled.iter().map(|&t| {
                    DashedPathElement::new(vec![(t, panel.y.0), (t, panel.y.1)], 4, 3, style)
                }))
                .map_err(|e| e.to_string())?;
            if k == 0 {
                drawn.label("settled").legend(move |(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + 20, y)], 4, 3, style)
                });
            }
        }
        for (level, label) in &panel.levels {
            let style = cutoff.stroke_width(2);
            chart
                .draw_series(std::iter::once(DashedPathElement::new(
                    vec![(plot.x.0, *level), (plot.x.1, *level)],
                    8,
                    5,
                    style,
                )))
                .map_err(|e| e.to_string())?
                .label(label.as_str())
                .legend(move |(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + 20, y)], 6, 3, style)
                });
        }
        for trace in &panel.traces {
            draw_trace(&mut chart, trace)?;
        }
        // A panel's own line is named by its axis: a legend only for more.
        let more = !panel.levels.is_empty() || (k == 0 && !plot.goals.is_empty());
        if more {
            let lines: Vec<&Polyline> = panel.traces.iter().flat_map(|t| t.lines.iter()).collect();
            legend(&mut chart, quiet_corner(&lines, plot.x, panel.y))?;
        }
    }
    Ok(())
}

/// Strain, temperature and voltage against time, in stacked panels.
pub fn time_panels(path: &Path, plot: &TimePlot) -> Result<(), CliError> {
    both!(path, PANELS_SIZE, draw_panels, plot)
}

fn draw_learning_curve<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    raw: &[(f64, f64)],
    mean: &[(f64, f64)],
    title: &str,
) -> Result<(), String> {
    let (xr, yr) = bounds(raw.iter().copied().chain(mean.iter().copied()));
    let mut chart = axes(
        root,
        format!("Learning curve: {title}"),
        (xr.0.max(0.0), xr.1),
        (0.0, yr.1),
        "episode",
        "actions to reach the goal",
    )?;
    let dots = PALETTE[0];
    chart
        .draw_series(
            raw.iter()
                .map(|&(x, y)| Circle::new((x, y), 2, dots.mix(0.5).filled())),
        )
        .map_err(|e| e.to_string())?
        .label("actions per episode")
        .legend(move |(x, y)| Circle::new((x + 10, y), 3, dots.filled()));
    let line = PALETTE[1];
    chart
        .draw_series(LineSeries::new(mean.iter().copied(), line.stroke_width(2)))
        .map_err(|e| e.to_string())?
        .label("moving mean")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], line.stroke_width(2)));
    legend(&mut chart, SeriesLabelPosition::UpperRight)
}

/// Actions per episode (thesis Fig. 14) with a moving mean.
pub fn learning_curve(path: &Path, episodes: &[(f64, f64)], title: &str) -> Result<(), CliError> {
    let window = (episodes.len() / 100).max(1);
    let mut mean = Vec::new();
    let mut sum = 0.0;
    for (i, &(x, y)) in episodes.iter().enumerate() {
        sum += y;
        if i >= window {
            sum -= episodes[i - window].1;
        }
        if i + 1 >= window {
            mean.push((x, sum / window as f64));
        }
    }
    let raw = thin(episodes, 5_000);
    let mean = thin(&mean, 5_000);
    both!(path, SIZE, draw_learning_curve, &raw, &mean, title)
}

/// A heat map: `values[i][j]` at (`xs[i]`, `ys[j]`).
pub struct HeatMap<'a> {
    /// x nodes.
    pub xs: &'a [f64],
    /// y nodes.
    pub ys: &'a [f64],
    /// Values, NaN where unknown.
    pub values: Vec<Vec<f64>>,
    /// Name of the value, with its unit.
    pub value_name: &'a str,
    /// Title.
    pub title: &'a str,
    /// x label, with unit.
    pub x_desc: &'a str,
    /// y label, with unit.
    pub y_desc: &'a str,
}

fn color_of(t: f64) -> RGBColor {
    // A perceptually ordered blue → yellow ramp.
    let t = t.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64| (a + (b - a) * t) as u8;
    RGBColor(lerp(40.0, 250.0), lerp(30.0, 220.0), lerp(120.0, 40.0))
}

fn draw_heat<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    map: &HeatMap<'_>,
) -> Result<(), String> {
    let (main, legend) = root.split_horizontally(SIZE.0 - 140);
    let half = |v: &[f64], i: usize| {
        let lo = if i == 0 {
            v[0] - (v.get(1).unwrap_or(&(v[0] + 1.0)) - v[0]) / 2.0
        } else {
            (v[i - 1] + v[i]) / 2.0
        };
        let hi = if i + 1 == v.len() {
            v[i] + (v[i] - v.get(i.wrapping_sub(1)).copied().unwrap_or(v[i] - 1.0)) / 2.0
        } else {
            (v[i] + v[i + 1]) / 2.0
        };
        (lo, hi)
    };
    let (x0, x1) = (half(map.xs, 0).0, half(map.xs, map.xs.len() - 1).1);
    let (y0, y1) = (half(map.ys, 0).0, half(map.ys, map.ys.len() - 1).1);
    let (vmin, vmax) = map
        .values
        .iter()
        .flatten()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let span = (vmax - vmin).max(1e-9);
    let mut chart = ChartBuilder::on(&main)
        .caption(map.title, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(map.x_desc)
        .y_desc(map.y_desc)
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|e| e.to_string())?;
    let mut cells = Vec::new();
    for (i, row) in map.values.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            if v.is_finite() {
                let (xa, xb) = half(map.xs, i);
                let (ya, yb) = half(map.ys, j);
                cells.push(Rectangle::new(
                    [(xa, ya), (xb, yb)],
                    color_of((v - vmin) / span).filled(),
                ));
            }
        }
    }
    chart.draw_series(cells).map_err(|e| e.to_string())?;
    // Colour bar as the legend.
    let mut bar = ChartBuilder::on(&legend)
        .margin_top(60)
        .margin_bottom(60)
        .margin_right(10)
        .y_label_area_size(70)
        .caption(map.value_name, ("sans-serif", 16))
        .build_cartesian_2d(0.0..1.0, vmin..vmin + span)
        .map_err(|e| e.to_string())?;
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    bar.draw_series((0..100).map(|k| {
        let a = vmin + span * k as f64 / 100.0;
        let b = vmin + span * (k + 1) as f64 / 100.0;
        Rectangle::new([(0.0, a), (1.0, b)], color_of(k as f64 / 99.0).filled())
    }))
    .map_err(|e| e.to_string())?;
    Ok(())
}

/// A heat map.
pub fn heat_map(path: &Path, map: &HeatMap<'_>) -> Result<(), CliError> {
    both!(path, SIZE, draw_heat, map)
}

#[cfg(test)]
mod tests {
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
}
