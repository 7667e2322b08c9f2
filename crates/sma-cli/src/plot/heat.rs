//! A heat map with a colour bar (the policy over its states).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{SIZE, render};
use crate::error::CliError;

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
