//! Plots, as SVG or PNG by the file's extension: hysteresis loops, time
//! histories with the goal's tolerance band, learning curves, and the policy
//! as a heat map.

use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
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
                let root = SVGBackend::with_string(&mut text, SIZE).into_drawing_area();
                root.fill(&WHITE).map_err(|e| fail(path, e))?;
                draw(&root).map_err(|e| fail(path, e))?;
                root.present().map_err(|e| fail(path, e))?;
            }
            crate::atomic::write(path, text.as_bytes())
        }
        Some("png") => crate::atomic::write_via_path(path, ".png", |tmp| {
            let root = BitMapBackend::new(tmp, SIZE).into_drawing_area();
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

/// Every series of points, drawn by one generic function for both backends.
macro_rules! both {
    ($path:expr, $f:ident, $($arg:expr),*) => {
        render($path, |root| $f(root, $($arg),*), |root| $f(root, $($arg),*))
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
        let d = ((b - a) * 0.04).max(1e-9);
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

/// A chart with a caption and labelled axes, as every line plot here has.
fn axes<'a, DB: DrawingBackend + 'a>(
    root: &'a DrawingArea<DB, Shift>,
    caption: String,
    x: (f64, f64),
    y: (f64, f64),
    x_desc: &str,
    y_desc: &str,
) -> Result<Chart<'a, DB>, String> {
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 26))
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

fn draw_hysteresis<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    series: &[(&str, Vec<(f64, f64)>)],
    title: &str,
) -> Result<(), String> {
    let (xr, yr) = bounds(series.iter().flat_map(|s| s.1.iter().copied()));
    let mut chart = axes(
        root,
        format!("Hysteresis: {title}"),
        (xr.0, xr.1),
        (yr.0, yr.1),
        "temperature (°C)",
        "strain (%)",
    )?;
    for (i, (name, pts)) in series.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(*name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    legend(&mut chart, SeriesLabelPosition::UpperLeft)
}

/// Temperature–strain loops, one series each.
pub fn hysteresis(
    path: &Path,
    series: &[(&str, Vec<(f64, f64)>)],
    title: &str,
) -> Result<(), CliError> {
    let series: Vec<(&str, Vec<(f64, f64)>)> =
        series.iter().map(|(n, p)| (*n, thin(p, 20_000))).collect();
    both!(path, draw_hysteresis, &series, title)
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
    let band = RGBColor(44, 160, 44);
    if !goals.is_empty() {
        chart
            .draw_series(
                goals
                    .iter()
                    .map(|g| Rectangle::new([(g.0, g.3), (g.1, g.4)], band.mix(0.2).filled())),
            )
            .map_err(|e| e.to_string())?
            .label("goal ± tolerance")
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 20, y + 5)], band.mix(0.3).filled())
            });
        chart
            .draw_series(
                goals
                    .iter()
                    .map(|g| PathElement::new(vec![(g.0, g.2), (g.1, g.2)], band.stroke_width(1))),
            )
            .map_err(|e| e.to_string())?;
    }
    let line = PALETTE[0];
    chart
        .draw_series(LineSeries::new(
            points.iter().copied(),
            line.stroke_width(2),
        ))
        .map_err(|e| e.to_string())?
        .label("strain")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], line.stroke_width(2)));
    legend(&mut chart, SeriesLabelPosition::UpperRight)
}

/// Strain against time, with the goal bands.
pub fn time_history(
    path: &Path,
    points: &[(f64, f64)],
    goals: &[GoalSpan],
    title: &str,
) -> Result<(), CliError> {
    let points = thin(points, 20_000);
    both!(path, draw_time_history, &points, goals, title)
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
    both!(path, draw_learning_curve, &raw, &mean, title)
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
    both!(path, draw_heat, map)
}
