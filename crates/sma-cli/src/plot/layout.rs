//! The panels of `docs/foxglove-layout.json` in one picture, laid out as
//! the layout lays them out: on the left the time history (strain with the
//! goal band, temperature with the cutoff, voltage), on the right the
//! hysteresis (strain against temperature) above the learning curve. For
//! the README: what the layout shows of a session, drawn from its log by
//! this project's plotter, not by Foxglove.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::learning::{Curve, curve, draw_curve};
use super::loops::{LoopPlot, draw_loops};
use super::render;
use super::time::{TimePlot, draw_panels};
use crate::error::CliError;

/// The picture's size, pixels.
pub const LAYOUT_SIZE: (u32, u32) = (1800, 1000);

fn draw_layout<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    time: &TimePlot,
    loops: &LoopPlot,
    learning: &Curve,
    learning_title: &str,
) -> Result<(), String> {
    // The layout's splits: 60 % | 40 %; on the right 55 % over 45 %.
    let (w, h) = root.dim_in_pixel();
    let (left, right) = root.split_horizontally(w as i32 * 60 / 100);
    let (top, bottom) = right.split_vertically(h as i32 * 55 / 100);
    draw_panels(&left, time)?;
    draw_loops(&top, loops)?;
    if learning.0.is_empty() {
        bottom
            .titled(
                "Learning curve: the log has no episodes",
                ("sans-serif", 22),
            )
            .map_err(|e| e.to_string())?;
        return Ok(());
    }
    draw_curve(&bottom, learning, learning_title)
}

/// Draws the layout's panels: `episodes` are `(episode, actions)`.
pub fn live_layout(
    path: &Path,
    time: &TimePlot,
    loops: &LoopPlot,
    episodes: &[(f64, f64)],
    learning_title: &str,
) -> Result<(), CliError> {
    let learning = curve(episodes);
    render(
        path,
        LAYOUT_SIZE,
        |root| draw_layout(root, time, loops, &learning, learning_title),
        |root| draw_layout(root, time, loops, &learning, learning_title),
    )
}
