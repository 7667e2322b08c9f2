//! Plots, as SVG or PNG by the file's extension: hysteresis loops, time
//! histories with the goal's tolerance band, learning curves, the policy
//! as a heat map, and a resistive sensor's estimate against the position
//! sensor.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::CliError;

/// Every series of points, drawn by one generic function for both backends,
/// on a picture of `$size` pixels.
macro_rules! both {
    ($path:expr, $size:expr, $f:ident, $($arg:expr),*) => {
        render($path, $size, |root| $f(root, $($arg),*), |root| $f(root, $($arg),*))
    };
}

mod assembly;
mod axes;
mod heat;
mod layout;
mod learning;
mod lines;
mod loops;
mod sensing;
#[cfg(test)]
mod tests;
mod time;

pub use assembly::{AssemblyPlot, WireSeries, assembly};
pub use heat::{HeatMap, heat_map};
pub use layout::live_layout;
pub use learning::learning_curve;
pub use lines::Polyline;
pub use loops::{LoopPlot, hysteresis, loops, shown_label};
pub use sensing::{Sensed, sensing};
pub use time::{GoalSpan, TimePlot, TimeSample, time_history, time_panels};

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
