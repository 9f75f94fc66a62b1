//! The sweep's files: one CSV row per render (appended and flushed as each finishes, so an
//! interrupted sweep keeps what it did), and the Markdown summary computed from those rows
//! alone, so it can be regenerated from the CSV.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use super::SweepError;
use crate::math::{exp, ln};

/// The CSV columns, in order.
pub const COLUMNS: &[&str] = &[
    "estimator",
    "backend",
    "volume_photons",
    "k",
    "radius",
    "step",
    "seed",
    "width",
    "height",
    "spp",
    "seconds_build",
    "seconds_render",
    "seconds_total",
    "rmse",
    "relmse",
    "mae",
    "bias",
    "variance",
    "bias2",
    "rel_variance",
    "rel_bias2",
    "ref_relmse_noise",
    "status",
    "cpu_seconds",
    "passes",
];

/// The columns a sweep of an older beamrad wrote: without `passes`, and before that without
/// `cpu_seconds` too. [`read_csv`] reads them all.
const OLDER_COLUMNS: [usize; 2] = [COLUMNS.len() - 1, COLUMNS.len() - 2];

/// One render of a sweep, as written to `sweep.csv`.
///
/// `bias` is the render's relative bias `mean t / mean r - 1`. The group columns
/// (`variance`, `bias2`, `rel_variance`, `rel_bias2`) are filled on the last seed of a
/// configuration, once all its seeds are known, and empty (`NaN` here) elsewhere:
/// `variance` is the mean over pixel channels of the sample variance over seeds (the noise of
/// one render), `bias2 = mean MSE - variance - reference variance` (the measured MSE holds the
/// reference's own noise too); the `rel_` ones are the same in relMSE's
/// weighting `1 / (r^2 + 1e-2)`.
///
/// A progressive render's row (estimator `progressive`, `passes` > 0) is its running mean
/// after `passes` passes: its times are those of the whole progressive render up to that
/// pass (no split into build and render: NaN), and its group is that checkpoint over seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub estimator: String,
    pub backend: String,
    pub volume_photons: usize,
    pub k: usize,
    pub radius: f32,
    /// `-` for the beam estimator.
    pub step: String,
    pub seed: u64,
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    /// Photon tracing, kD-trees, radii and hierarchy (shared by the configurations that use
    /// the same photon maps; each row counts it whole, as its own render would).
    pub seconds_build: f64,
    pub seconds_render: f64,
    pub seconds_total: f64,
    /// CPU seconds (user + system, all threads) of the build and the render: what the
    /// comparisons use (see [`Group::cost`]). NaN when unknown (a CSV of an older sweep).
    pub cpu_seconds: f64,
    pub rmse: f64,
    pub relmse: f64,
    pub mae: f64,
    pub bias: f64,
    pub variance: f64,
    pub bias2: f64,
    pub rel_variance: f64,
    pub rel_bias2: f64,
    /// The reference's own expected relMSE (`NaN` when unknown).
    pub ref_relmse_noise: f64,
    /// `ok`, or why the render failed.
    pub status: String,
    /// 0 for a single render; a progressive render's pass count at this row.
    pub passes: u32,
}

impl Row {
    /// Whether the render finished and its errors are finite.
    pub fn ok(&self) -> bool {
        self.status == "ok"
    }

    /// The configuration without its seed (see [`super::config::group_key`]).
    pub fn group(&self) -> String {
        super::config::group_key(
            &self.estimator,
            &self.backend,
            self.volume_photons,
            self.k,
            self.radius,
            &self.step,
            self.passes,
        )
    }

    /// The file stem of this row's kept render (as [`super::Config::file_stem`]).
    pub fn file_stem(&self) -> String {
        super::config::render_stem(
            &self.estimator,
            &self.backend,
            self.volume_photons,
            self.k,
            self.radius,
            &self.step,
            self.seed,
            self.passes,
        )
    }

    /// The estimator and backend: one curve of the plot.
    pub fn curve(&self) -> String {
        if self.backend == "-" {
            self.estimator.clone()
        } else {
            format!("{} ({})", self.estimator, self.backend)
        }
    }

    fn fields(&self) -> Vec<String> {
        let f = |x: f64| {
            if x.is_nan() {
                String::new()
            } else {
                format!("{x:.6e}")
            }
        };
        let s = |x: f64| {
            if x.is_nan() {
                String::new()
            } else {
                format!("{x:.4}")
            }
        };
        vec![
            self.estimator.clone(),
            self.backend.clone(),
            self.volume_photons.to_string(),
            self.k.to_string(),
            self.radius.to_string(),
            self.step.clone(),
            self.seed.to_string(),
            self.width.to_string(),
            self.height.to_string(),
            self.spp.to_string(),
            s(self.seconds_build),
            s(self.seconds_render),
            s(self.seconds_total),
            f(self.rmse),
            f(self.relmse),
            f(self.mae),
            f(self.bias),
            f(self.variance),
            f(self.bias2),
            f(self.rel_variance),
            f(self.rel_bias2),
            f(self.ref_relmse_noise),
            self.status.clone(),
            s(self.cpu_seconds),
            self.passes.to_string(),
        ]
    }

    /// A row from its fields: all of [`COLUMNS`], or those of an older sweep
    /// ([`OLDER_COLUMNS`]: `passes` 0, `cpu_seconds` NaN when missing).
    fn from_fields(v: &[String]) -> Option<Row> {
        if v.len() != COLUMNS.len() && !OLDER_COLUMNS.contains(&v.len()) {
            return None;
        }
        let f = |i: usize| -> Option<f64> {
            if v[i].is_empty() {
                Some(f64::NAN)
            } else {
                v[i].parse().ok()
            }
        };
        Some(Row {
            estimator: v[0].clone(),
            backend: v[1].clone(),
            volume_photons: v[2].parse().ok()?,
            k: v[3].parse().ok()?,
            radius: v[4].parse().ok()?,
            step: v[5].clone(),
            seed: v[6].parse().ok()?,
            width: v[7].parse().ok()?,
            height: v[8].parse().ok()?,
            spp: v[9].parse().ok()?,
            seconds_build: f(10)?,
            seconds_render: f(11)?,
            seconds_total: f(12)?,
            rmse: f(13)?,
            relmse: f(14)?,
            mae: f(15)?,
            bias: f(16)?,
            variance: f(17)?,
            bias2: f(18)?,
            rel_variance: f(19)?,
            rel_bias2: f(20)?,
            ref_relmse_noise: f(21)?,
            status: v[22].clone(),
            cpu_seconds: if v.len() > 23 { f(23)? } else { f64::NAN },
            passes: if v.len() > 24 { v[24].parse().ok()? } else { 0 },
        })
    }
}

/// Quotes a CSV field when it holds a comma, a quote or a line break (RFC 4180).
fn quote(field: &str) -> String {
    if field.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", field.replace('"', "\"\""))
    } else {
        field.to_string()
    }
}

/// Splits one CSV line (RFC 4180 quoting, no line breaks inside fields).
fn split_line(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut field = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            (true, '"') => quoted = false,
            (false, '"') => quoted = true,
            (false, ',') => out.push(std::mem::take(&mut field)),
            _ => field.push(c),
        }
    }
    out.push(field);
    out
}

/// `sweep.csv`, written one flushed row at a time.
pub struct CsvWriter {
    file: std::fs::File,
    path: PathBuf,
}

impl CsvWriter {
    /// Creates (or truncates) `path` and writes the header.
    pub fn create(path: &Path) -> Result<CsvWriter, SweepError> {
        let io = |e| SweepError::io(path, e);
        let mut file = std::fs::File::create(path).map_err(io)?;
        writeln!(file, "{}", COLUMNS.join(",")).map_err(io)?;
        file.flush().map_err(io)?;
        Ok(CsvWriter {
            file,
            path: path.to_path_buf(),
        })
    }

    /// Appends `row` and flushes it to the operating system.
    pub fn append(&mut self, row: &Row) -> Result<(), SweepError> {
        writeln!(self.file, "{}", csv_line(row))
            .and_then(|_| self.file.flush())
            .map_err(|e| SweepError::io(&self.path, e))
    }
}

/// One row as a line of `sweep.csv` (without the newline).
fn csv_line(row: &Row) -> String {
    let line: Vec<String> = row.fields().iter().map(|f| quote(f)).collect();
    line.join(",")
}

/// A whole `sweep.csv`: the header and `rows`.
pub fn csv_text(rows: &[Row]) -> String {
    let mut text = COLUMNS.join(",");
    text.push('\n');
    for row in rows {
        text.push_str(&csv_line(row));
        text.push('\n');
    }
    text
}

/// Reads the rows of a `sweep.csv` (e.g. of an interrupted sweep, to regenerate its report).
pub fn read_csv(path: &Path) -> Result<Vec<Row>, SweepError> {
    let text = std::fs::read_to_string(path).map_err(|e| SweepError::io(path, e))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    let header = split_line(header);
    if header != COLUMNS && !OLDER_COLUMNS.iter().any(|&n| header == COLUMNS[..n]) {
        return Err(SweepError::Csv(format!(
            "{}: the header is not that of a beamrad sweep",
            path.display()
        )));
    }
    lines
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            Row::from_fields(&split_line(l)).ok_or_else(|| {
                SweepError::Csv(format!("{}:{}: malformed row", path.display(), i + 2))
            })
        })
        .collect()
}

/// The finished renders of one configuration over its seeds.
#[derive(Clone, Debug)]
pub struct Group {
    /// The configuration without its seed.
    pub key: String,
    /// The plot curve it belongs to (estimator and backend).
    pub curve: String,
    /// A row of the group (for its settings).
    pub first: Row,
    /// Seeds that finished.
    pub seeds: usize,
    /// Renders that failed, with their status.
    pub failures: Vec<String>,
    pub seconds_total: f64,
    pub seconds_build: f64,
    pub seconds_render: f64,
    pub cpu_seconds: f64,
    pub rmse: f64,
    pub relmse: f64,
    pub rel_variance: f64,
    pub rel_bias2: f64,
}

/// Means over seeds of each configuration, in order of first appearance.
pub fn groups(rows: &[Row]) -> Vec<Group> {
    let mut out: Vec<Group> = Vec::new();
    for r in rows {
        let key = r.group();
        let g = match out.iter_mut().find(|g| g.key == key) {
            Some(g) => g,
            None => {
                out.push(Group {
                    key,
                    curve: r.curve(),
                    first: r.clone(),
                    seeds: 0,
                    failures: Vec::new(),
                    seconds_total: 0.0,
                    seconds_build: 0.0,
                    seconds_render: 0.0,
                    cpu_seconds: 0.0,
                    rmse: 0.0,
                    relmse: 0.0,
                    rel_variance: f64::NAN,
                    rel_bias2: f64::NAN,
                });
                out.last_mut().expect("just pushed")
            }
        };
        if !r.ok() {
            g.failures.push(format!("seed {}: {}", r.seed, r.status));
            continue;
        }
        g.seeds += 1;
        g.seconds_total += r.seconds_total;
        g.seconds_build += r.seconds_build;
        g.seconds_render += r.seconds_render;
        g.cpu_seconds += r.cpu_seconds;
        g.rmse += r.rmse;
        g.relmse += r.relmse;
        if !r.rel_variance.is_nan() {
            g.rel_variance = r.rel_variance;
            g.rel_bias2 = r.rel_bias2;
        }
    }
    for g in &mut out {
        let n = g.seeds.max(1) as f64;
        g.seconds_total /= n;
        g.seconds_build /= n;
        g.seconds_render /= n;
        g.cpu_seconds /= n;
        g.rmse /= n;
        g.relmse /= n;
    }
    out
}

impl Group {
    /// The time the comparisons, fronts and plot use: CPU seconds (user + system, all
    /// threads) when known, which a shared machine's load moves far less than wall seconds,
    /// else wall seconds.
    pub fn cost(&self) -> f64 {
        if self.cpu_seconds.is_finite() && self.cpu_seconds > 0.0 {
            self.cpu_seconds
        } else {
            self.seconds_total
        }
    }

    /// The group's error against the truth rather than the reference: the mean relMSE less
    /// the reference's own expected relMSE (`E[relMSE(t, r)] = relMSE(t, truth) + noise`), or
    /// the mean relMSE when the noise is unknown. It can come out at or below zero for an
    /// unresolved group.
    pub fn relmse_vs_truth(&self, ref_relmse_noise: f64) -> f64 {
        if ref_relmse_noise.is_finite() {
            self.relmse - ref_relmse_noise
        } else {
            self.relmse
        }
    }

    /// Whether the group's mean relMSE is within twice the reference's own (the measured
    /// error is the render's plus the reference's, so the render's own is below the
    /// reference noise): no conclusion can be drawn from it.
    pub fn unresolved(&self, ref_relmse_noise: f64) -> bool {
        ref_relmse_noise.is_finite() && self.seeds > 0 && self.relmse < 2.0 * ref_relmse_noise
    }
}

/// The lower envelope of error against time: the groups no other group beats on both.
pub fn pareto_front<'a>(groups: &[&'a Group]) -> Vec<&'a Group> {
    let mut v: Vec<&Group> = groups.iter().copied().filter(|g| g.seeds > 0).collect();
    v.sort_by(|a, b| a.cost().total_cmp(&b.cost()));
    let mut front: Vec<&Group> = Vec::new();
    for g in v {
        if front.last().map_or(true, |l| g.relmse < l.relmse) {
            front.push(g);
        }
    }
    front
}

/// What the Markdown report says about where the numbers come from.
#[derive(Clone, Debug)]
pub struct ReportContext {
    /// The scene file.
    pub scene: String,
    /// `quick`, `full` or `custom`.
    pub preset: String,
    /// The reference image and how it was made.
    pub reference: String,
    /// Worker threads of the renders.
    pub threads: usize,
    /// The scene's own photon count, `k` and step: the equal-photon-map comparison's point.
    pub volume_photons: usize,
    pub k: usize,
    pub step: f32,
}

impl ReportContext {
    /// The context of a sweep of `scene` (its path `scene_path`) with `preset`, measured
    /// against `reference` (its description) on `threads` (`None`: all cores).
    pub fn new(
        scene_path: &Path,
        scene: &crate::scene::Scene,
        preset: &str,
        reference: String,
        threads: Option<usize>,
    ) -> ReportContext {
        let i = &scene.integrator;
        ReportContext {
            scene: scene_path.display().to_string(),
            preset: preset.to_string(),
            reference,
            threads: crate::render::thread_count(threads),
            volume_photons: i.volume_photons,
            k: i.k,
            step: i.step,
        }
    }
}

fn sci(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3e}")
    } else {
        "-".into()
    }
}

/// The Markdown report of `rows`: the table of configurations (means over seeds), that of
/// the progressive renders' checkpoints, the failures, and the equal-photon-map, equal-time
/// and equal-error comparisons of the beam estimate (bbh) against ray marching.
pub fn markdown(cx: &ReportContext, rows: &[Row]) -> String {
    let noise = rows
        .iter()
        .map(|r| r.ref_relmse_noise)
        .find(|x| !x.is_nan())
        .unwrap_or(f64::NAN);
    let mut s = String::new();
    let _ = writeln!(s, "# Sweep of {}\n", cx.scene);
    if let Some(r) = rows.first() {
        let _ = writeln!(
            s,
            "Preset `{}`, {}x{} pixels, {} camera samples per pixel, {} threads. Reference: {}.",
            cx.preset, r.width, r.height, r.spp, cx.threads, cx.reference
        );
    }
    let gs = groups(rows);
    if noise.is_finite() {
        let _ = writeln!(
            s,
            "The reference's own expected relMSE (from its two independent halves) is **{}**: a \
             configuration whose mean relMSE is below twice that is marked *unresolved* (its own \
             error is below the reference's noise). *relMSE vs truth* is the mean relMSE less \
             that noise (the expected relMSE against a noisy reference is the render's own plus \
             the reference's).\n",
            sci(noise)
        );
        let best_beam = gs
            .iter()
            .filter(|g| g.first.estimator == "beam" && g.seeds > 0)
            .map(|g| g.relmse)
            .fold(f64::INFINITY, f64::min);
        if best_beam.is_finite() && noise > 0.0 {
            let ratio = best_beam / noise;
            let _ = writeln!(
                s,
                "Resolution: the best beam configuration's relMSE is **{ratio:.1}x** the \
                 reference's noise{}\n",
                if ratio >= 10.0 {
                    " (at least 10x: every beam row is resolved to within 10%)."
                } else {
                    ": below the 10x a clear verdict needs; the *vs truth* column removes the \
                     reference's expected share, and more reference samples would sharpen it."
                }
            );
        } else {
            s.push('\n');
        }
    } else {
        let _ = writeln!(
            s,
            "The reference's noise is unknown (given with `--reference`): no error is marked \
             unresolved.\n"
        );
    }
    let mut sorted: Vec<&Group> = gs.iter().filter(|g| g.first.passes == 0).collect();
    sorted.sort_by(|a, b| {
        (a.first.estimator.as_str(), a.first.backend.as_str())
            .cmp(&(b.first.estimator.as_str(), b.first.backend.as_str()))
            .then(a.cost().total_cmp(&b.cost()))
    });
    let _ = writeln!(
        s,
        "Means over seeds; times in seconds (build = photon tracing, kD-trees, radii, \
         hierarchy and, for the beam, the irradiance cache when the scene gathers through one \
         (ray marching builds its cache in its render time, with its own step); total = \
         build + render, wall clock; CPU = user + system of both, all \
         threads, what the comparisons below use: a shared machine's load moves it far less). \
         rel bias² = mean relMSE - rel variance (the variance of one render over \
         seeds) - the reference's noise, when two or more seeds finished (it can come out \
         slightly negative: it is an estimate).\n"
    );
    let _ = writeln!(
        s,
        "| estimator | backend | photons | k | radius | step | seeds | build s | render s | total s | CPU s | RMSE | relMSE | relMSE vs truth | rel bias² | rel variance | note |"
    );
    let _ = writeln!(
        s,
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"
    );
    for g in &sorted {
        let r = &g.first;
        let (num, sec) = (group_number(g), group_seconds(g));
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.estimator,
            r.backend,
            r.volume_photons,
            r.k,
            r.radius,
            r.step,
            g.seeds,
            sec(g.seconds_build),
            sec(g.seconds_render),
            sec(g.seconds_total),
            sec(g.cpu_seconds),
            num(g.rmse),
            num(g.relmse),
            num(g.relmse_vs_truth(noise)),
            sci(g.rel_bias2),
            sci(g.rel_variance),
            group_note(g, noise)
        );
    }
    s.push_str(&progressive_table(&gs, noise));
    let failures: Vec<&Row> = rows.iter().filter(|r| !r.ok()).collect();
    if !failures.is_empty() {
        let _ = writeln!(s, "\n## Failed renders\n");
        for r in failures {
            let _ = writeln!(
                s,
                "- {} seed {}: {}",
                r.group(),
                r.seed,
                r.status.replace('|', "\\|")
            );
        }
    }
    s.push_str(&comparisons(cx, &gs, noise));
    s
}

/// A group's error as the tables show it: `-` when no seed finished.
/// A table row's note: unresolved against the reference's noise, failed seeds.
fn group_note(g: &Group, noise: f64) -> String {
    let mut note = Vec::new();
    if g.unresolved(noise) {
        note.push("unresolved".to_string());
    }
    if !g.failures.is_empty() {
        note.push(format!("{} failed", g.failures.len()));
    }
    note.join(", ")
}

fn group_number(g: &Group) -> impl Fn(f64) -> String {
    let ok = g.seeds > 0;
    move |x| if ok { sci(x) } else { "-".into() }
}

/// A group's seconds as the tables show them: `-` when no seed finished or the time was not
/// split so (a progressive row's build and render).
fn group_seconds(g: &Group) -> impl Fn(f64) -> String {
    let ok = g.seeds > 0;
    move |x| {
        if ok && x.is_finite() {
            format!("{x:.2}")
        } else {
            "-".into()
        }
    }
}

/// The progressive renders' checkpoints (means over seeds), by configuration and pass count:
/// error against time along one progressive render.
fn progressive_table(gs: &[Group], noise: f64) -> String {
    let mut s = String::new();
    let mut checkpoints: Vec<&Group> = gs.iter().filter(|g| g.first.passes > 0).collect();
    if checkpoints.is_empty() {
        return s;
    }
    checkpoints.sort_by(|a, b| {
        let (a, b) = (&a.first, &b.first);
        (a.backend.as_str(), a.volume_photons, a.k)
            .cmp(&(b.backend.as_str(), b.volume_photons, b.k))
            .then(a.radius.total_cmp(&b.radius))
            .then(a.passes.cmp(&b.passes))
    });
    let _ = writeln!(
        s,
        "\n## Progressive\n\nOne progressive render of the beam estimate per seed: every pass \
         traces fresh photons and shrinks the radii (`integrator.alpha`); a row is the running \
         mean after that many passes, its times those of the whole render up to that pass \
         (photon tracing, radii, hierarchy and render of every pass; its pass 1 is the single \
         beam render of the same settings and seed). Means over seeds, as above.\n"
    );
    let _ = writeln!(
        s,
        "| backend | photons per pass | k | radius | passes | seeds | total s | CPU s | RMSE | relMSE | relMSE vs truth | rel bias² | rel variance | note |"
    );
    let _ = writeln!(
        s,
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"
    );
    for g in checkpoints {
        let r = &g.first;
        let (num, sec) = (group_number(g), group_seconds(g));
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.backend,
            r.volume_photons,
            r.k,
            r.radius,
            r.passes,
            g.seeds,
            sec(g.seconds_total),
            sec(g.cpu_seconds),
            num(g.rmse),
            num(g.relmse),
            num(g.relmse_vs_truth(noise)),
            sci(g.rel_bias2),
            sci(g.rel_variance),
            group_note(g, noise)
        );
    }
    s
}

/// The three comparisons of the paper, from the group means.
fn comparisons(cx: &ReportContext, gs: &[Group], noise: f64) -> String {
    let mut s = String::new();
    let beam: Vec<&Group> = gs
        .iter()
        .filter(|g| g.first.estimator == "beam" && g.first.backend == "bbh" && g.seeds > 0)
        .collect();
    let conv: Vec<&Group> = gs
        .iter()
        .filter(|g| g.first.estimator == "conventional" && g.seeds > 0)
        .collect();
    if beam.is_empty() || conv.is_empty() {
        return s;
    }
    let _ = writeln!(s, "\n## Beam (bbh) against conventional\n");
    if let Some(h) = headline(gs, noise) {
        s.push_str(&headline_text(&h));
        s.push('\n');
    }
    let step = format!("{}", cx.step);
    let b0 = beam.iter().find(|g| {
        g.first.volume_photons == cx.volume_photons && g.first.k == cx.k && g.first.radius == 0.0
    });
    let c0 = conv.iter().find(|g| {
        g.first.volume_photons == cx.volume_photons && g.first.k == cx.k && g.first.step == step
    });
    if let (Some(b), Some(c)) = (b0, c0) {
        let _ = writeln!(
            s,
            "**Equal photon map** ({} volume photons, k = {}, the same seeds, so the same \
             photons; conventional step {}): beam {:.2} CPU s at relMSE {}, conventional {:.2} \
             CPU s at relMSE {}: the beam estimate takes {:.2}x the time for {:.2}x the error.\n",
            cx.volume_photons,
            cx.k,
            cx.step,
            b.cost(),
            sci(b.relmse),
            c.cost(),
            sci(c.relmse),
            b.cost() / c.cost(),
            b.relmse / c.relmse
        );
    }
    let mut bf = beam.clone();
    bf.sort_by(|a, b| a.cost().total_cmp(&b.cost()));
    let cf = pareto_front(&conv);
    let _ = writeln!(
        s,
        "**Equal time**: for each beam (bbh) configuration, the lowest \
         conventional error reached in at most the same time. **Equal error**: the least \
         time a conventional configuration needed to reach at most the beam's error.\n"
    );
    let _ = writeln!(
        s,
        "| beam config | beam CPU s | beam relMSE | conv. relMSE at <= that time | error ratio conv/beam | conv. CPU s to reach beam's error | time ratio conv/beam |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|");
    for b in &bf {
        let at_time = cf
            .iter()
            .filter(|c| c.cost() <= b.cost())
            .map(|c| c.relmse)
            .fold(f64::INFINITY, f64::min);
        let to_error = cf
            .iter()
            .filter(|c| c.relmse <= b.relmse)
            .map(|c| c.cost())
            .fold(f64::INFINITY, f64::min);
        let unres = if b.unresolved(noise) {
            " (unresolved)"
        } else {
            ""
        };
        let _ = writeln!(
            s,
            "| {}{} | {:.2} | {} | {} | {} | {} | {} |",
            b.key,
            unres,
            b.cost(),
            sci(b.relmse),
            if at_time.is_finite() {
                sci(at_time)
            } else {
                "none that fast".into()
            },
            if at_time.is_finite() {
                format!("{:.2}", at_time / b.relmse)
            } else {
                "-".into()
            },
            if to_error.is_finite() {
                format!("{to_error:.2}")
            } else {
                "not reached".into()
            },
            if to_error.is_finite() {
                format!("{:.2}", to_error / b.cost())
            } else {
                "-".into()
            },
        );
    }
    s
}

/// Whether a number from the error-time front is exact, or a bound beyond the measured range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reach {
    /// Interpolated between two measured configurations.
    Interpolated(f64),
    /// The fastest measured configuration already does better: the value is an upper bound.
    AtMost(f64),
    /// No measured configuration gets there.
    NotReached,
}

impl Reach {
    pub fn value(self) -> Option<f64> {
        match self {
            Reach::Interpolated(x) | Reach::AtMost(x) => Some(x),
            Reach::NotReached => None,
        }
    }
}

/// An error-time front as `(seconds, error)`, in increasing time and decreasing error, of
/// the groups whose error against the truth is resolved (above the reference's noise): the
/// [`pareto_front`] of those groups (the noise is one constant, so ordering by relMSE or by
/// relMSE less the noise picks the same front).
pub fn resolved_front(groups: &[&Group], noise: f64) -> Vec<(f64, f64)> {
    let resolved: Vec<&Group> = groups
        .iter()
        .copied()
        .filter(|g| !g.unresolved(noise) && g.cost() > 0.0 && g.relmse_vs_truth(noise) > 0.0)
        .collect();
    pareto_front(&resolved)
        .iter()
        .map(|g| (g.cost(), g.relmse_vs_truth(noise)))
        .collect()
}

/// The least time at which `front` reaches `error`: linear in log time against log error
/// between the two configurations around it (error falls as a power of time between them).
pub fn time_to_error(front: &[(f64, f64)], error: f64) -> Reach {
    let Some(&(t0, e0)) = front.first() else {
        return Reach::NotReached;
    };
    if e0 <= error {
        return Reach::AtMost(t0);
    }
    for w in front.windows(2) {
        let ((t1, e1), (t2, e2)) = (w[0], w[1]);
        if e2 <= error {
            let f = (ln(error) - ln(e1)) / (ln(e2) - ln(e1));
            return Reach::Interpolated(exp(ln(t1) + f * (ln(t2) - ln(t1))));
        }
    }
    Reach::NotReached
}

/// The error `front` reaches in `seconds`, interpolated as [`time_to_error`] does; beyond
/// its slowest configuration, that configuration's error (an upper bound).
pub fn error_at_time(front: &[(f64, f64)], seconds: f64) -> Reach {
    match front.first() {
        None => return Reach::NotReached,
        Some(&(t0, _)) if seconds < t0 => return Reach::NotReached,
        _ => {}
    }
    for w in front.windows(2) {
        let ((t1, e1), (t2, e2)) = (w[0], w[1]);
        if seconds <= t2 {
            let f = (ln(seconds) - ln(t1)) / (ln(t2) - ln(t1));
            return Reach::Interpolated(exp(ln(e1) + f * (ln(e2) - ln(e1))));
        }
    }
    Reach::AtMost(front.last().expect("not empty").1)
}

/// The headline numbers of a sweep: how much sooner the beam estimate (bbh) reaches the best
/// error ray marching reaches, and how their errors compare at ray marching's time for it.
/// Errors are against the truth ([`Group::relmse_vs_truth`]); unresolved groups take no part.
#[derive(Clone, Debug, PartialEq)]
pub struct Headline {
    /// The conventional configuration with the lowest error, its time and error.
    pub conv_key: String,
    pub conv_seconds: f64,
    pub conv_relmse: f64,
    /// The beam estimate's time to reach `conv_relmse`.
    pub beam_seconds: Reach,
    /// The beam estimate's error in `conv_seconds`.
    pub beam_relmse: Reach,
}

impl Headline {
    /// Ray marching's time over the beam estimate's, at equal error (a lower bound when the
    /// beam's time is one of [`Reach::AtMost`]).
    pub fn speedup(&self) -> Option<f64> {
        self.beam_seconds.value().map(|t| self.conv_seconds / t)
    }

    /// Ray marching's error over the beam estimate's, at equal time.
    pub fn error_ratio(&self) -> Option<f64> {
        self.beam_relmse.value().map(|e| self.conv_relmse / e)
    }
}

/// The [`Headline`] of `gs`, if both estimators have a resolved configuration.
pub fn headline(gs: &[Group], noise: f64) -> Option<Headline> {
    let beam: Vec<&Group> = gs
        .iter()
        .filter(|g| g.first.estimator == "beam" && g.first.backend == "bbh")
        .collect();
    let best = gs
        .iter()
        .filter(|g| g.first.estimator == "conventional" && g.seeds > 0 && !g.unresolved(noise))
        .filter(|g| g.relmse_vs_truth(noise) > 0.0)
        .min_by(|a, b| {
            a.relmse_vs_truth(noise)
                .total_cmp(&b.relmse_vs_truth(noise))
        })?;
    let front = resolved_front(&beam, noise);
    if front.is_empty() {
        return None;
    }
    let e = best.relmse_vs_truth(noise);
    Some(Headline {
        conv_key: best.key.clone(),
        conv_seconds: best.cost(),
        conv_relmse: e,
        beam_seconds: time_to_error(&front, e),
        beam_relmse: error_at_time(&front, best.cost()),
    })
}

/// `ratio` = ray marching's error over the beam's, said the way round that reads: "**2.0x
/// lower**" or, when ray marching is ahead, "**2.5x higher** (ray marching is ahead here)".
fn lower_or_higher(ratio: f64, bound: &str) -> String {
    if ratio >= 1.0 {
        format!("**{bound}{ratio:.1}x lower**")
    } else {
        format!(
            "**{:.1}x higher** (ray marching is ahead here)",
            1.0 / ratio
        )
    }
}

/// The headline as one Markdown paragraph.
fn headline_text(h: &Headline) -> String {
    let mut s = format!(
        "**Equal error**: ray marching's best error is relMSE {} ({}, {:.2} CPU s); ",
        sci(h.conv_relmse),
        h.conv_key,
        h.conv_seconds
    );
    match h.beam_seconds {
        Reach::Interpolated(t) => {
            let _ = write!(
                s,
                "the beam estimate reaches it in {t:.2} CPU s: **{:.1}x sooner**. ",
                h.conv_seconds / t
            );
        }
        Reach::AtMost(t) => {
            let _ = write!(
                s,
                "the beam estimate's fastest configuration ({t:.2} CPU s) is already below it: \
                 **at least {:.1}x sooner**. ",
                h.conv_seconds / t
            );
        }
        Reach::NotReached => s.push_str("no beam configuration of the sweep reaches it. "),
    }
    match h.beam_relmse {
        Reach::Interpolated(e) => {
            let _ = write!(
                s,
                "**Equal time** ({:.2} CPU s): the beam estimate's relMSE is {}, {}.",
                h.conv_seconds,
                sci(e),
                lower_or_higher(h.conv_relmse / e, "")
            );
        }
        Reach::AtMost(e) => {
            let _ = write!(
                s,
                "**Equal time** ({:.2} CPU s): the beam estimate's slowest configuration is faster \
                 and reaches relMSE {}: {}.",
                h.conv_seconds,
                sci(e),
                lower_or_higher(h.conv_relmse / e, "at least ")
            );
        }
        Reach::NotReached => {
            let _ = write!(
                s,
                "**Equal time** ({:.2} CPU s): every beam configuration takes longer.",
                h.conv_seconds
            );
        }
    }
    s.push_str(
        " (Errors against the truth: mean relMSE less the reference's noise; times and errors \
         between two configurations are interpolated log-log along the beam's error-time front.)\n",
    );
    s
}

/// Writes a report file whole (see [`crate::atomic_file::write_atomically`]), so a reader
/// never sees half a report.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), SweepError> {
    crate::atomic_file::write_atomically(path, bytes).map_err(|e| SweepError::io(path, e))
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// A row of the tests here and in `plot`.
    pub(in crate::sweep) fn row(est: &str, t: f64, e: f64, status: &str) -> Row {
        Row {
            estimator: est.into(),
            backend: if est == "beam" { "bbh" } else { "-" }.into(),
            volume_photons: 10,
            k: 4,
            radius: 0.0,
            step: if est == "beam" { "-" } else { "0.1" }.into(),
            seed: 0,
            width: 4,
            height: 2,
            spp: 1,
            seconds_build: 0.5,
            seconds_render: t - 0.5,
            seconds_total: t,
            cpu_seconds: f64::NAN,
            rmse: e.sqrt(),
            relmse: e,
            mae: e,
            bias: -0.01,
            variance: f64::NAN,
            bias2: f64::NAN,
            rel_variance: f64::NAN,
            rel_bias2: f64::NAN,
            ref_relmse_noise: 1e-6,
            status: status.into(),
            passes: 0,
        }
    }

    #[test]
    fn csv_round_trips_with_quoted_status() {
        let dir = std::env::temp_dir().join(format!("beamrad-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("sweep.csv");
        let rows = vec![
            row("beam", 1.0, 0.01, "ok"),
            row(
                "conventional",
                2.0,
                0.02,
                "invalid: `step`, \"must be > 0\"",
            ),
        ];
        let mut w = CsvWriter::create(&path).unwrap();
        for r in &rows {
            w.append(r).unwrap();
        }
        let back = read_csv(&path).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[1].status, rows[1].status);
        assert_eq!(back[0].relmse, 0.01);
        assert!(back[0].variance.is_nan());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn csv_of_an_older_sweep_reads_as_single_renders() {
        let dir = std::env::temp_dir().join(format!("beamrad-csv-old-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("sweep.csv");
        let mut progressive = row("progressive", 2.0, 0.01, "ok");
        progressive.passes = 8;
        let text = csv_text(&[row("beam", 1.0, 0.02, "ok"), progressive]);
        assert!(
            text.starts_with("estimator,") && text.lines().next().unwrap().ends_with(",passes")
        );
        std::fs::write(&path, &text).unwrap();
        let back = read_csv(&path).unwrap();
        assert_eq!(back[1].passes, 8);
        assert_eq!(
            back[1].group(),
            "progressive - N=10 k=4 r=0 step=0.1 passes=8"
        );
        assert!(!back[0].group().contains("passes"));
        // Without the `passes` column, and without `cpu_seconds` too.
        for drop in [1, 2] {
            let old: Vec<String> = text
                .lines()
                .take(2)
                .map(|l| {
                    let v = split_line(l);
                    v[..v.len() - drop].join(",")
                })
                .collect();
            std::fs::write(&path, old.join("\n") + "\n").unwrap();
            let back = read_csv(&path).unwrap();
            assert_eq!((back[0].passes, back[0].relmse), (0, 0.02));
            assert!(back[0].cpu_seconds.is_nan());
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn front_keeps_only_undominated_points() {
        let rows = vec![
            row("conventional", 1.0, 0.1, "ok"),
            row("conventional", 2.0, 0.2, "ok"),
            row("conventional", 3.0, 0.05, "ok"),
        ];
        let rows: Vec<Row> = rows
            .into_iter()
            .enumerate()
            .map(|(i, mut r)| {
                r.k = i;
                r
            })
            .collect();
        let gs = groups(&rows);
        let refs: Vec<&Group> = gs.iter().collect();
        let f = pareto_front(&refs);
        assert_eq!(f.len(), 2);
        assert_eq!(f[1].relmse, 0.05);
    }

    #[test]
    fn comparisons_use_cpu_seconds_when_the_sweep_recorded_them() {
        let mut r = row("beam", 3.0, 1e-3, "ok");
        assert_eq!(groups(&[r.clone()])[0].cost(), 3.0);
        r.cpu_seconds = 5.5;
        assert_eq!(groups(&[r])[0].cost(), 5.5);
    }

    #[test]
    fn time_and_error_interpolate_log_log_along_the_front() {
        // relMSE = 1e-2 / t: the front is a line of slope -1 in log-log.
        let front = [(1.0, 1e-2), (10.0, 1e-3), (100.0, 1e-4)];
        let t = time_to_error(&front, 3e-4).value().unwrap();
        assert!((t - 1e-2 / 3e-4).abs() < 1e-9 * t, "{t}");
        let e = error_at_time(&front, 50.0).value().unwrap();
        assert!((e - 1e-2 / 50.0).abs() < 1e-12, "{e}");
        assert_eq!(time_to_error(&front, 5e-2), Reach::AtMost(1.0));
        assert_eq!(time_to_error(&front, 1e-5), Reach::NotReached);
        assert_eq!(error_at_time(&front, 0.5), Reach::NotReached);
        assert_eq!(error_at_time(&front, 500.0), Reach::AtMost(1e-4));
    }

    #[test]
    fn headline_compares_errors_against_the_truth_and_skips_unresolved_groups() {
        let mut rows = vec![
            row("beam", 1.0, 4e-3, "ok"),
            row("beam", 10.0, 4e-4, "ok"),
            row("beam", 20.0, 1.5e-6, "ok"), // below twice the noise (1e-6): unresolved
            row("conventional", 30.0, 1e-3 + 1e-6, "ok"),
        ];
        for (i, r) in rows.iter_mut().enumerate() {
            r.volume_photons = 10 + i;
        }
        let h = headline(&groups(&rows), 1e-6).unwrap();
        assert!((h.conv_relmse - 1e-3).abs() < 1e-15);
        // The beam front (1 s, 4e-3 - 1e-6), (10 s, 4e-4 - 1e-6): 1e-3 is reached in between.
        let t = h.beam_seconds.value().unwrap();
        assert!(t > 1.0 && t < 10.0, "{t}");
        assert!((h.speedup().unwrap() - 30.0 / t).abs() < 1e-12);
        // At 30 s the beam's slowest resolved point (10 s) bounds its error.
        assert_eq!(h.beam_relmse, Reach::AtMost(4e-4 - 1e-6));
    }
}
