//! `--kind assembly`: an assembly test's log (`sma test --assembly … --log`)
//! over time: the pose with its goal, then each wire's strain, stress and
//! temperature, one line per wire.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{PALETTE, axes, bounds, legend};
use super::lines::thin;
use super::render;
use crate::error::CliError;

/// A sample of one wire: `(t_s, strain_pct, stress_mpa, temperature_c)`.
pub type WirePoint = (f64, f64, f64, f64);

/// One output of the pose over time: its name and `(t_s, value, goal)`.
pub type PoseSeries = (String, Vec<(f64, f64, f64)>);

/// One wire's series: plant time with its strain %, stress MPa and
/// temperature °C.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WireSeries {
    /// Its samples.
    pub points: Vec<WirePoint>,
}

/// What `--kind assembly` draws.
#[derive(Debug, Clone, PartialEq)]
pub struct AssemblyPlot {
    /// The pose's series: `(t_s, value, goal)` per output (the pair's
    /// position in % of the wire length; the platform's two tilts, °), with
    /// its name.
    pub pose: Vec<PoseSeries>,
    /// The pose's unit, for its axis.
    pub pose_unit: String,
    /// Each wire's series, wire 0 first.
    pub wires: Vec<WireSeries>,
    /// The stress limit to draw, MPa, if known.
    pub max_stress_mpa: Option<f64>,
    /// The title.
    pub title: String,
}

/// Most points drawn per series.
const POINTS: usize = 4_000;
/// A longer step between samples than this, s, is a gap (the reach to the
/// next case's start, not logged): the line breaks there.
const GAP_S: f64 = 0.1;

/// `points` cut where time (`t`) jumps by more than [`GAP_S`].
fn runs<T>(points: &[T], t: impl Fn(&T) -> f64) -> Vec<&[T]> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..points.len() {
        if t(&points[i]) - t(&points[i - 1]) > GAP_S {
            out.push(&points[start..i]);
            start = i;
        }
    }
    if start < points.len() {
        out.push(&points[start..]);
    }
    out
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, p: &AssemblyPlot) -> Result<(), String> {
    let panels = root.split_evenly((4, 1));
    let times = p
        .pose
        .iter()
        .flat_map(|(_, s)| s.iter().map(|q| (q.0, q.1)))
        .chain(
            p.wires
                .iter()
                .flat_map(|w| w.points.iter().map(|q| (q.0, q.1))),
        );
    let (tr, _) = bounds(times);
    // The pose, each output with its goal dashed.
    let (_, yr) = bounds(
        p.pose
            .iter()
            .flat_map(|(_, s)| s.iter().flat_map(|q| [(q.0, q.1), (q.0, q.2)])),
    );
    let mut chart = axes(
        &panels[0],
        format!("{}: the output and its goal", p.title),
        tr,
        yr,
        "plant time, s",
        &p.pose_unit,
    )?;
    for (k, (name, s)) in p.pose.iter().enumerate() {
        let c = PALETTE[(k + 3) % PALETTE.len()];
        let s = thin(s, POINTS);
        for (j, run) in runs(&s, |q| q.0).into_iter().enumerate() {
            let series = chart
                .draw_series(LineSeries::new(
                    run.iter().map(|q| (q.0, q.1)),
                    c.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?;
            if j == 0 {
                series.label(name.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            }
        }
        chart
            .draw_series(
                s.iter()
                    .filter(|q| q.2.is_finite())
                    .map(|q| Circle::new((q.0, q.2), 1, c.mix(0.6).filled())),
            )
            .map_err(|e| e.to_string())?
            .label(format!("{name}: goal"))
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, c.mix(0.6).filled()));
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    // Each wire's strain, stress and temperature.
    type Quantity = (&'static str, &'static str, fn(&WirePoint) -> f64);
    let quantities: [Quantity; 3] = [
        ("strain", "strain, %", |q| q.1),
        ("stress", "stress, MPa", |q| q.2),
        ("temperature", "temperature, °C", |q| q.3),
    ];
    for (panel, (what, unit, f)) in panels[1..].iter().zip(quantities) {
        let mut all: Vec<(f64, f64)> = p
            .wires
            .iter()
            .flat_map(|w| w.points.iter().map(|q| (q.0, f(q))))
            .collect();
        if what == "stress" {
            if let Some(limit) = p.max_stress_mpa {
                all.push((tr.0, limit));
            }
        }
        let (_, yr) = bounds(all.into_iter());
        let mut chart = axes(
            panel,
            format!("each wire's {what}"),
            tr,
            yr,
            "plant time, s",
            unit,
        )?;
        for (i, w) in p.wires.iter().enumerate() {
            let c = PALETTE[i % PALETTE.len()];
            let s = thin(&w.points, POINTS);
            for (j, run) in runs(&s, |q| q.0).into_iter().enumerate() {
                let series = chart
                    .draw_series(LineSeries::new(
                        run.iter().map(|q| (q.0, f(q))),
                        c.stroke_width(2),
                    ))
                    .map_err(|e| e.to_string())?;
                if j == 0 {
                    series.label(format!("wire {i}")).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                    });
                }
            }
        }
        if what == "stress" {
            if let Some(limit) = p.max_stress_mpa {
                chart
                    .draw_series(LineSeries::new(
                        [(tr.0, limit), (tr.1, limit)],
                        BLACK.mix(0.6).stroke_width(1),
                    ))
                    .map_err(|e| e.to_string())?
                    .label(format!("limit {limit:.0} MPa"))
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.6)));
            }
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    }
    Ok(())
}

/// The picture of `plot`, `.svg` or `.png`.
pub fn assembly(path: &Path, plot: &AssemblyPlot) -> Result<(), CliError> {
    render(
        path,
        (1280, 1280),
        |root| draw(root, plot),
        |root| draw(root, plot),
    )
}
