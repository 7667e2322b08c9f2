//! The learning curve: actions per episode with a moving mean.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{PALETTE, axes, bounds, legend};
use super::lines::thin;
use super::{SIZE, render};
use crate::error::CliError;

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

/// Episodes (thinned) and their moving mean over a hundredth of them.
pub(super) type Curve = (Vec<(f64, f64)>, Vec<(f64, f64)>);

/// `episodes` thinned to 5,000 points, and their moving mean.
pub(super) fn curve(episodes: &[(f64, f64)]) -> Curve {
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
    (thin(episodes, 5_000), thin(&mean, 5_000))
}

/// Draws a [`curve`] on `root`.
pub(super) fn draw_curve<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    curve: &Curve,
    title: &str,
) -> Result<(), String> {
    draw_learning_curve(root, &curve.0, &curve.1, title)
}

/// Actions per episode (thesis Fig. 14) with a moving mean.
pub fn learning_curve(path: &Path, episodes: &[(f64, f64)], title: &str) -> Result<(), CliError> {
    let (raw, mean) = curve(episodes);
    both!(path, SIZE, draw_learning_curve, &raw, &mean, title)
}
