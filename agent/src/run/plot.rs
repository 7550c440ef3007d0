//! The learning-curve PNG: training episode returns (raw and a moving
//! average) and greedy evaluation means against env steps.
//!
//! Text needs a font: the first of a few usual system TrueType files (or
//! `$AGENT_PLOT_FONT`) is loaded once; without one the curves are drawn
//! unlabelled rather than not at all.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, Result};
use plotters::prelude::*;

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation/LiberationSans-Regular.ttf",
    "/Library/Fonts/Arial.ttf",
];

/// Registers a font for "sans-serif" once; whether one was found.
fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        let candidates = std::env::var("AGENT_PLOT_FONT")
            .ok()
            .into_iter()
            .chain(FONT_PATHS.iter().map(|s| s.to_string()));
        for path in candidates {
            if let Ok(bytes) = std::fs::read(&path) {
                // Leaked once per process: plotters keeps fonts for 'static.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        tracing::debug!("no TrueType font found: the learning curve has no labels");
        false
    })
}

/// What the plot shows.
pub struct Curves<'a> {
    pub title: &'a str,
    /// `(step, return)` per training episode.
    pub episodes: &'a [(u64, f64)],
    /// `(step, mean, std)` per evaluation.
    pub evals: &'a [(u64, f64, f64)],
    pub total_steps: u64,
}

/// Draws `curves` to `path` (via a temporary file, so a reader never sees half a PNG).
pub fn draw(path: &Path, curves: &Curves) -> Result<()> {
    let tmp = path.with_extension("png.tmp.png");
    draw_to(&tmp, curves, font_ready())?;
    std::fs::rename(&tmp, path)?;
    Ok(())
}

fn draw_to(path: &Path, c: &Curves, text: bool) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow!("draw the learning curve: {e}");
    let root = BitMapBackend::new(path, (900, 540)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;

    let values = c
        .episodes
        .iter()
        .map(|e| e.1)
        .chain(c.evals.iter().flat_map(|e| [e.1 - e.2, e.1 + e.2]));
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let (lo, hi) = if lo.is_finite() && hi > lo {
        (lo, hi)
    } else if lo.is_finite() {
        (lo - 1.0, lo + 1.0)
    } else {
        (0.0, 1.0)
    };
    let pad = (hi - lo) * 0.05;
    let x_max = c.total_steps.max(1);

    let mut builder = ChartBuilder::on(&root);
    builder.margin(12);
    if text {
        builder
            .caption(c.title, ("sans-serif", 22))
            .x_label_area_size(40)
            .y_label_area_size(60);
    }
    let mut chart = builder
        .build_cartesian_2d(0u64..x_max, (lo - pad)..(hi + pad))
        .map_err(|e| err(&e))?;
    // Mesh labels are text: without a font the plot has no mesh.
    if text {
        chart
            .configure_mesh()
            .x_desc("env steps")
            .y_desc("return")
            .draw()
            .map_err(|e| err(&e))?;
    }

    let raw = RGBColor(150, 170, 220);
    chart
        .draw_series(LineSeries::new(
            c.episodes.iter().copied(),
            raw.stroke_width(1),
        ))
        .map_err(|e| err(&e))?
        .label("episode return")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], raw));

    let avg = moving_average(c.episodes, 20);
    chart
        .draw_series(LineSeries::new(avg, BLUE.stroke_width(2)))
        .map_err(|e| err(&e))?
        .label("moving average (20 episodes)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));

    let evals = c.evals.iter().map(|e| (e.0, e.1));
    chart
        .draw_series(LineSeries::new(evals.clone(), RED.stroke_width(2)))
        .map_err(|e| err(&e))?
        .label("greedy evaluation mean")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
    chart
        .draw_series(evals.map(|p| Circle::new(p, 3, RED.filled())))
        .map_err(|e| err(&e))?;

    if text {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Trailing mean over the last `window` episodes, at each episode's step.
fn moving_average(points: &[(u64, f64)], window: usize) -> Vec<(u64, f64)> {
    let mut sum = 0.0;
    points
        .iter()
        .enumerate()
        .map(|(i, &(step, r))| {
            sum += r;
            if i >= window {
                sum -= points[i - window].1;
            }
            (step, sum / (i + 1).min(window) as f64)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_average_trails() {
        let pts = [(1, 1.0), (2, 3.0), (3, 5.0)];
        assert_eq!(moving_average(&pts, 2), vec![(1, 1.0), (2, 2.0), (3, 4.0)]);
    }

    #[test]
    fn draws_a_png_with_and_without_text() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let episodes: Vec<(u64, f64)> = (0..50).map(|i| (i * 20, (i % 7) as f64)).collect();
        let curves = Curves {
            title: "test",
            episodes: &episodes,
            evals: &[(500, 3.0, 1.0), (1000, 4.0, 0.5)],
            total_steps: 1000,
        };
        let path = dir.join("curve.png");
        draw(&path, &curves).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        draw_to(&dir.join("plain.png"), &curves, false).unwrap();
        // An empty run still draws.
        let empty = Curves {
            episodes: &[],
            evals: &[],
            ..curves
        };
        draw(&dir.join("empty.png"), &empty).unwrap();
    }
}
