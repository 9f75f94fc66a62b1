//! `sweep.png`: relMSE against total seconds, log-log, one colour per estimator and backend.
//! Every configuration (mean over its seeds) is a point; the line joins the curve's
//! error-time front (the points no other point of the curve beats on both), except for a
//! progressive render's curve, whose line joins its checkpoints in pass order: the error
//! against time of one progressive render, however the reference's noise makes it wander. The grey band is
//! where errors say nothing (below twice the reference's noise); the headline's equal-error
//! (diamond, dashed horizontal) and equal-time (cross, dashed vertical) points are marked.
//! Axis labels are on 1, 2 and 5 times powers of ten (and 3 and 7 on a narrow range) only, so
//! they never crowd or repeat.
//!
//! Text needs a TrueType font: plotters' ab_glyph backend is given DejaVu Sans from the
//! Debian package `fonts-dejavu-core` (see `scripts/install-deps.sh`). Without it the plot is
//! drawn without text rather than not at all.

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::combinators::IntoLogRange;
use plotters::prelude::*;

use crate::image::{srgb_decode, Image};
use crate::math::{log10, Rgb};

use super::report::{groups, headline, pareto_front, Group, Row};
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

/// The axis labels between `lo` and `hi` (log axis): 1, 2 and 5 times powers of ten, with
/// 3 added when that leaves fewer than four (a narrow range), so labels never crowd or repeat
/// and a narrow range still has several.
fn round_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let pick = |mantissas: &[f64]| -> Vec<f64> {
        let mut v = Vec::new();
        let (d0, d1) = (log10(lo).floor() as i32, log10(hi).ceil() as i32);
        for d in d0..=d1 {
            for m in mantissas {
                let x = m * 10f64.powi(d);
                if x >= lo && x <= hi {
                    v.push(x);
                }
            }
        }
        v
    };
    let v = pick(&[1.0, 2.0, 5.0]);
    if v.len() >= 4 {
        v
    } else {
        pick(&[1.0, 2.0, 3.0, 5.0, 7.0])
    }
}

/// A seconds label: as few digits as the value needs (0.2, 3, 50, 1000).
fn seconds_label(x: f64) -> String {
    let digits = (-log10(x).floor()).max(0.0) as usize;
    format!("{x:.digits$}")
}

/// An error label in scientific notation with one digit (2e-4).
fn error_label(y: f64) -> String {
    format!("{y:.0e}")
}

/// The lines a curve's `members` draw: the error-time front of its single renders, and one
/// line per progressive render configuration through its checkpoints in pass order.
fn lines<'a>(members: &[&'a Group]) -> Vec<Vec<&'a Group>> {
    let (progressive, single): (Vec<&Group>, Vec<&Group>) =
        members.iter().copied().partition(|g| g.first.passes > 0);
    let mut out = Vec::new();
    if !single.is_empty() {
        out.push(pareto_front(&single));
    }
    // A progressive configuration: its checkpoints' group without the pass count.
    let family = |g: &Group| {
        let r = &g.first;
        (r.volume_photons, r.k, r.radius.to_bits(), r.step.clone())
    };
    let mut families: Vec<Vec<&Group>> = Vec::new();
    for g in progressive {
        match families.iter_mut().find(|f| family(f[0]) == family(g)) {
            Some(f) => f.push(g),
            None => families.push(vec![g]),
        }
    }
    for mut f in families {
        f.sort_by_key(|g| g.first.passes);
        out.push(f);
    }
    out
}

/// Draws the plot of `rows` into `path` (PNG).
pub fn plot(path: &Path, title: &str, rows: &[Row]) -> Result<(), SweepError> {
    let gs = groups(rows);
    let ok: Vec<&Group> = gs
        .iter()
        .filter(|g| g.seeds > 0 && g.relmse > 0.0 && g.cost() > 0.0)
        .collect();
    let noise = rows
        .iter()
        .map(|r| r.ref_relmse_noise)
        .find(|x| x.is_finite() && *x > 0.0);
    let (x0, x1) = log_range(ok.iter().map(|g| g.cost()));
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
            .build_cartesian_2d(
                (x0..x1).log_scale().with_key_points(round_ticks(x0, x1)),
                (y0..y1).log_scale().with_key_points(round_ticks(y0, y1)),
            )
            .map_err(|e| err(&e))?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("CPU seconds, all threads (photon maps + render)")
                .y_desc("relMSE against the reference")
                .y_label_formatter(&|y| error_label(*y))
                .x_label_formatter(&|x| seconds_label(*x))
                // Only the labelled values get a grid line: 40 candidates would grey the plot.
                .light_line_style(TRANSPARENT)
                .bold_line_style(BLACK.mix(0.08))
                .label_style(("sans-serif", 15));
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(|e| err(&e))?;
        if let Some(n) = noise {
            let band = chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x0, y0), (x1, 2.0 * n)],
                    RGBColor(200, 200, 200).mix(0.5).filled(),
                )))
                .map_err(|e| err(&e))?;
            if text {
                band.label("below 2x the reference's noise: unresolved")
                    .legend(|(x, y)| {
                        Rectangle::new(
                            [(x, y - 5), (x + 20, y + 5)],
                            RGBColor(200, 200, 200).filled(),
                        )
                    });
            }
        }
        for (ci, curve) in curves.iter().enumerate() {
            let colour = COLOURS[ci % COLOURS.len()];
            let members: Vec<&Group> = ok.iter().copied().filter(|g| &g.curve == curve).collect();
            for (li, line) in lines(&members).iter().enumerate() {
                let line = chart
                    .draw_series(LineSeries::new(
                        line.iter().map(|g| (g.cost(), g.relmse)),
                        ShapeStyle::from(&colour).stroke_width(2),
                    ))
                    .map_err(|e| err(&e))?;
                if text && li == 0 {
                    line.label(curve.as_str()).legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2))
                    });
                }
            }
            chart
                .draw_series(
                    members
                        .iter()
                        .map(|g| Circle::new((g.cost(), g.relmse), 4, colour.filled())),
                )
                .map_err(|e| err(&e))?;
        }
        if let Some(h) = headline(&gs, noise.unwrap_or(f64::NAN)) {
            // Drawn on the plot's scale: the measured relMSE holds the reference's noise.
            let lift = noise.unwrap_or(0.0);
            let (tc, ec) = (h.conv_seconds, h.conv_relmse + lift);
            let dashed = |a: (f64, f64), b: (f64, f64)| {
                DashedLineSeries::new([a, b], 6, 4, BLACK.stroke_width(1))
            };
            if let Some(tb) = h.beam_seconds.value() {
                chart
                    .draw_series(dashed((tb, ec), (tc, ec)))
                    .map_err(|e| err(&e))?;
                let m = chart
                    .draw_series(std::iter::once(Polygon::new(
                        vec![
                            (tb, ec * 1.12),
                            (tb * 1.06, ec),
                            (tb, ec / 1.12),
                            (tb / 1.06, ec),
                        ],
                        BLACK.filled(),
                    )))
                    .map_err(|e| err(&e))?;
                if text {
                    m.label(format!(
                        "equal error: {:.1}x sooner",
                        h.speedup().unwrap_or(f64::NAN)
                    ))
                    .legend(|(x, y)| {
                        Polygon::new(
                            vec![(x + 10, y - 6), (x + 16, y), (x + 10, y + 6), (x + 4, y)],
                            BLACK.filled(),
                        )
                    });
                }
            }
            if let Some(eb) = h.beam_relmse.value() {
                let eb = eb + lift;
                chart
                    .draw_series(dashed((tc, ec), (tc, eb)))
                    .map_err(|e| err(&e))?;
                let m = chart
                    .draw_series(std::iter::once(Cross::new(
                        (tc, eb),
                        6,
                        BLACK.stroke_width(2),
                    )))
                    .map_err(|e| err(&e))?;
                if text {
                    m.label(format!(
                        "equal time: {:.1}x lower error",
                        h.error_ratio().unwrap_or(f64::NAN)
                    ))
                    .legend(|(x, y)| Cross::new((x + 10, y), 6, BLACK.stroke_width(2)));
                }
            }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::report::tests::row;

    #[test]
    fn a_progressive_render_is_a_line_through_its_checkpoints_in_pass_order() {
        let mut rows = Vec::new();
        // Single renders: the front leaves out the dominated one (k = 1).
        for (k, t, e) in [(0, 1.0, 1e-2), (1, 2.0, 2e-2), (2, 3.0, 5e-3)] {
            let mut r = row("beam", t, e, "ok");
            r.k = k;
            rows.push(r);
        }
        // Two progressive configurations; pass 4 of the first is worse than pass 2 (the
        // reference's noise), and stays on its line.
        for (n, passes, t, e) in [
            (10, 1, 1.0, 1e-2),
            (10, 2, 2.0, 4e-3),
            (10, 4, 4.0, 5e-3),
            (20, 2, 3.0, 3e-3),
            (20, 1, 1.5, 8e-3),
        ] {
            let mut r = row("progressive", t, e, "ok");
            (r.backend, r.step, r.volume_photons, r.passes) = ("bbh".into(), "-".into(), n, passes);
            rows.push(r);
        }
        let gs = groups(&rows);
        let refs: Vec<&Group> = gs.iter().collect();
        let (single, progressive): (Vec<&Group>, Vec<&Group>) =
            refs.iter().partition(|g| g.curve == "beam (bbh)");
        let shape = |ls: Vec<Vec<&Group>>| -> Vec<Vec<(usize, u32)>> {
            ls.iter()
                .map(|l| {
                    l.iter()
                        .map(|g| (g.first.volume_photons, g.first.passes))
                        .collect()
                })
                .collect()
        };
        assert_eq!(lines(&single).len(), 1);
        assert_eq!(
            lines(&single)[0]
                .iter()
                .map(|g| g.first.k)
                .collect::<Vec<_>>(),
            [0, 2]
        );
        assert_eq!(
            shape(lines(&progressive)),
            [vec![(10, 1), (10, 2), (10, 4)], vec![(20, 1), (20, 2)]]
        );
    }
}
