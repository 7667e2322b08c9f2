//! Time histories: strain against time with the goal bands, and stacked
//! strain, temperature and voltage panels.

use std::path::Path;

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::axes::{Chart, PALETTE, Trace, axes, bounds, draw_trace, legend, quiet_corner};
use super::lines::{Polyline, clip, continuous, thin};
use super::loops::MAX_POINTS;
use super::{SIZE, render};
use crate::error::CliError;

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
        let x = time_range(&t);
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
        let steps = voltage_steps(&samples, &t, starts);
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

/// The range of the finite times `t`, s: one second around a single
/// instant, `0..1` without any.
fn time_range(t: &[f64]) -> (f64, f64) {
    let (x0, x1) = t
        .iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if x0 < x1 {
        (x0, x1)
    } else if x0.is_finite() {
        (x0 - 0.5, x0 + 0.5)
    } else {
        (0.0, 1.0)
    }
}

/// The voltage held up to each sample, from the one before it, as steps:
/// one polyline per continuous piece of `samples` (at times `t`).
fn voltage_steps(samples: &[TimeSample], t: &[f64], starts: &[f64]) -> Vec<Polyline> {
    continuous(t, starts, |i| samples[i].voltage_v.is_finite())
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
        .collect()
}

/// The strain axis label.
pub const STRAIN_DESC: &str = "strain (%)";
/// The temperature axis label.
pub const TEMPERATURE_DESC: &str = "temperature (°C)";
/// The voltage axis label.
pub const VOLTAGE_DESC: &str = "voltage (V)";

/// Size of a stacked time history, pixels.
pub const PANELS_SIZE: (u32, u32) = (1024, 900);

pub(super) fn draw_panels<DB: DrawingBackend>(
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
