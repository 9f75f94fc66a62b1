//! `sweep.png`: relMSE against total seconds, log-log, one colour per estimator and backend.
//! Every configuration (mean over its seeds) is a point; the line joins the curve's
//! error-time front (the points no other point of the curve beats on both).
//!
//! Text needs a TrueType font: plotters' ab_glyph backend is given DejaVu Sans from the
//! Debian package `fonts-dejavu-core` (see `scripts/install-deps.sh`). Without it the plot is
//! drawn without text rather than not at all.

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::combinators::IntoLogRange;
use plotters::prelude::*;

use crate::image::{srgb_decode, Image};
use crate::math::Rgb;

use super::report::{groups, pareto_front, Group, Row};
use super::SweepError;

/// Plot size in pixels.
const SIZE: (u32, u32) = (960, 640);

/// Where the plot's font is looked for, in order.
const FONT_FILES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Registers the first font found as `sans-serif`, once; whether one was.
fn font_available() -> bool {
    static FOUND: OnceLock<bool> = OnceLock::new();
    *FOUND.get_or_init(|| {
        for f in FONT_FILES {
            if let Ok(bytes) = std::fs::read(f) {
                // Leaked once per process: plotters keeps fonts for the program's lifetime.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

const COLOURS: &[RGBColor] = &[
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// A positive range around `values`, padded by a factor on each side (log axes).
fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for v in values.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (1e-3, 1.0);
    }
    if hi <= lo * 1.01 {
        (lo / 2.0, hi * 2.0)
    } else {
        (lo / 1.5, hi * 1.5)
    }
}

/// Draws the plot of `rows` into `path` (PNG).
pub fn plot(path: &Path, title: &str, rows: &[Row]) -> Result<(), SweepError> {
    let gs = groups(rows);
    let ok: Vec<&Group> = gs
        .iter()
        .filter(|g| g.seeds > 0 && g.relmse > 0.0 && g.seconds_total > 0.0)
        .collect();
    let noise = rows
        .iter()
        .map(|r| r.ref_relmse_noise)
        .find(|x| x.is_finite() && *x > 0.0);
    let (x0, x1) = log_range(ok.iter().map(|g| g.seconds_total));
    let (y0, y1) = log_range(ok.iter().map(|g| g.relmse).chain(noise.map(|n| 2.0 * n)));
    let mut curves: Vec<String> = Vec::new();
    for g in &ok {
        if !curves.contains(&g.curve) {
            curves.push(g.curve.clone());
        }
    }
    let text = font_available();
    let mut buffer = vec![255u8; (SIZE.0 * SIZE.1 * 3) as usize];
    {
        let err = |e: &dyn std::fmt::Display| SweepError::Plot(e.to_string());
        let root = BitMapBackend::with_buffer(&mut buffer, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let mut builder = ChartBuilder::on(&root);
        builder.margin(20);
        if text {
            builder
                .caption(format!("error against time: {title}"), ("sans-serif", 22))
                .x_label_area_size(45)
                .y_label_area_size(80);
        }
        let mut chart = builder
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(|e| err(&e))?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("total seconds (photon maps + render)")
                .y_desc("relMSE against the reference")
                .y_label_formatter(&|y| format!("{y:.0e}"))
                .x_label_formatter(&|x| format!("{x:.2}"))
                .label_style(("sans-serif", 15));
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(|e| err(&e))?;
        if let Some(n) = noise {
            let line = chart
                .draw_series(LineSeries::new(
                    [(x0, 2.0 * n), (x1, 2.0 * n)],
                    ShapeStyle::from(&BLACK.mix(0.5)).stroke_width(1),
                ))
                .map_err(|e| err(&e))?;
            if text {
                line.label("2x reference noise (below: unresolved)")
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.mix(0.5)));
            }
        }
        for (ci, curve) in curves.iter().enumerate() {
            let colour = COLOURS[ci % COLOURS.len()];
            let members: Vec<&Group> = ok.iter().copied().filter(|g| &g.curve == curve).collect();
            let front = pareto_front(&members);
            let line = chart
                .draw_series(LineSeries::new(
                    front.iter().map(|g| (g.seconds_total, g.relmse)),
                    ShapeStyle::from(&colour).stroke_width(2),
                ))
                .map_err(|e| err(&e))?;
            if text {
                line.label(curve.as_str()).legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            }
            chart
                .draw_series(
                    members
                        .iter()
                        .map(|g| Circle::new((g.seconds_total, g.relmse), 4, colour.filled())),
                )
                .map_err(|e| err(&e))?;
        }
        if text {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 15))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(|e| err(&e))?;
        }
        root.present().map_err(|e| err(&e))?;
    }
    // Through our own image writer (sRGB PNG): decode the 8-bit codes to the linear values
    // it re-encodes exactly.
    let mut image = Image::new(SIZE.0, SIZE.1);
    for (px, rgb) in image.pixels.iter_mut().zip(buffer.chunks_exact(3)) {
        let d = |c: u8| srgb_decode(c as f32 / 255.0);
        *px = Rgb::new(d(rgb[0]), d(rgb[1]), d(rgb[2]));
    }
    // `Image::write` is atomic: a reader never sees half a plot.
    Ok(image.write(path)?)
}
