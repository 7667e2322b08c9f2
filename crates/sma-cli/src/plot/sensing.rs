//! `--kind sensing`: the strain a session's resistive sensor estimated
//! against what its position sensor measured beside it.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{PALETTE, axes, bounds, legend};
use super::lines::thin;
use super::render;
use crate::error::CliError;

/// One sample: plant time, estimated strain and measured strain, %.
pub type Sensed = (f64, f64, f64);

fn draw_sensing<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    samples: &[Sensed],
    title: &str,
) -> Result<(), String> {
    let (left, right) = root.split_horizontally(root.dim_in_pixel().0 / 2);
    // Estimate against measurement, with the identity and ±0.05 / ±0.1 %.
    let (xr, yr) = bounds(samples.iter().map(|s| (s.2, s.1)));
    let lo = xr.0.min(yr.0);
    let hi = xr.1.max(yr.1);
    let mut chart = axes(
        &left,
        format!("Estimated vs measured: {title}"),
        (lo, hi),
        (lo, hi),
        "measured strain, % (position sensor)",
        "estimated strain, % (resistance)",
    )?;
    for (band, shade) in [(0.1, 0.25), (0.05, 0.5)] {
        let c = PALETTE[2].mix(shade);
        chart
            .draw_series(LineSeries::new(
                [(lo, lo + band), (hi, hi + band)],
                c.stroke_width(1),
            ))
            .map_err(|e| e.to_string())?
            .label(format!("±{band} %"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(1)));
        chart
            .draw_series(LineSeries::new(
                [(lo, lo - band), (hi, hi - band)],
                c.stroke_width(1),
            ))
            .map_err(|e| e.to_string())?;
    }
    let dots = PALETTE[0];
    chart
        .draw_series(
            samples
                .iter()
                .map(|&(_, e, m)| Circle::new((m, e), 2, dots.mix(0.5).filled())),
        )
        .map_err(|e| e.to_string())?
        .label("sample")
        .legend(move |(x, y)| Circle::new((x + 10, y), 3, dots.filled()));
    legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    // The estimate's error over the session.
    let errors: Vec<(f64, f64)> = samples.iter().map(|&(t, e, m)| (t, e - m)).collect();
    let (tr, er) = bounds(errors.iter().copied());
    let span = er.0.abs().max(er.1.abs()).max(0.06);
    let mut chart = axes(
        &right,
        "Estimate − measurement over the session".to_string(),
        tr,
        (-span, span),
        "plant time, s",
        "error, % strain",
    )?;
    for band in [0.05, -0.05] {
        chart
            .draw_series(LineSeries::new(
                [(tr.0, band), (tr.1, band)],
                PALETTE[2].mix(0.5).stroke_width(1),
            ))
            .map_err(|e| e.to_string())?;
    }
    let red = PALETTE[1];
    chart
        .draw_series(
            errors
                .iter()
                .map(|&p| Circle::new(p, 2, red.mix(0.5).filled())),
        )
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// The picture of `samples` (thinned to 10,000).
pub fn sensing(path: &Path, samples: &[Sensed], title: &str) -> Result<(), CliError> {
    let samples = thin(samples, 10_000);
    render(
        path,
        (1400, 640),
        |root| draw_sensing(root, &samples, title),
        |root| draw_sensing(root, &samples, title),
    )
}
