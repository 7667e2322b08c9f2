//! What every chart here shares: its ranges, palette, captioned axes and
//! legend, and the stroking of a trace (split at sharp turns) with the
//! legend put in the corner it covers least.

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::Polyline;

pub(super) fn bounds(points: impl Iterator<Item = (f64, f64)>) -> ((f64, f64), (f64, f64)) {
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

pub(super) const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

pub(super) type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The largest font size, up to 26, at which `caption` fits across `root`
/// (down to 14: a longer caption is cut by the edges, never wrapped).
pub(super) fn caption_size<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    caption: &str,
) -> u32 {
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
pub(super) fn axes<'a, DB: DrawingBackend + 'a>(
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
pub(super) fn legend<'a, DB: DrawingBackend + 'a>(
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

/// Splits a polyline, in pixels, where it turns by 90° or more, and drops
/// repeated pixels. Plotters strokes a wide line as one polygon with mitred
/// joins and no limit on the inner side: at a near reversal (a loop that
/// heats and cools back along itself) the join's vertex lands far away and
/// the stroke runs out of the axes, across the title. Pieces that never turn
/// that sharply stroke cleanly, and meet end to end.
pub(super) fn strokes<DB: DrawingBackend>(
    chart: &Chart<'_, DB>,
    line: &[(f64, f64)],
) -> Vec<Polyline> {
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

pub(super) fn corner_counts(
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
pub(super) fn quiet_corner(
    lines: &[&Polyline],
    x: (f64, f64),
    y: (f64, f64),
) -> SeriesLabelPosition {
    let counts = corner_counts(lines, x, y);
    counts
        .iter()
        .min_by_key(|c| c.0)
        .map_or(SeriesLabelPosition::UpperRight, |c| c.1.clone())
}

/// Draws the pieces of `trace`, labelled in the legend if it has a label.
pub(super) fn draw_trace<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    trace: &Trace,
) -> Result<(), String> {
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
