//! Temperature–strain pictures: the loops of named series or of a session
//! log (a long one thinned to a few episodes over a density of every state
//! visited).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::axes::{PALETTE, Trace, axes, bounds, draw_trace, legend, quiet_corner};
use super::lines::{Polyline, clip, continuous, spread, thin_lines};
use super::{SIZE, render};
use crate::error::CliError;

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

pub(super) fn draw_loops<DB: DrawingBackend>(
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
