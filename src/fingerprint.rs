//! Fingerprints of a validated scene: what a maps file was made for and which tiles belong to
//! one render.
//!
//! A fingerprint is the XXH3-64 of the scene's `Debug` text, streamed into the hasher (no
//! string is built), so it covers every value the renderer reads, loaded meshes, grids and
//! textures included, with floats printed exactly (Rust's shortest round-trip form). It is
//! stable for one build of beamrad; the files that carry one also carry the version that made
//! it, and that is checked first.

use std::fmt::Write as _;

use xxhash_rust::xxh3::Xxh3;

use crate::scene::Scene;

/// `fmt::Write` into an XXH3 state.
struct HashWriter(Xxh3);

impl std::fmt::Write for HashWriter {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        self.0.update(s.as_bytes());
        Ok(())
    }
}

fn hash_debug(parts: &[&dyn std::fmt::Debug]) -> u64 {
    let mut w = HashWriter(Xxh3::new());
    for p in parts {
        // Writing into the hasher cannot fail; a `Debug` impl that fails would only make the
        // hash cover less.
        let _ = write!(w, "{p:?}\u{0}");
    }
    w.0.digest()
}

/// The scene itself: camera, media, materials, shapes and lights (not its file name, nor the
/// `[render]` and `[integrator]` settings).
pub fn scene_hash(scene: &Scene) -> u64 {
    hash_debug(&[
        &scene.camera,
        &scene.media,
        &scene.global_medium,
        &scene.materials,
        &scene.shapes,
        &scene.lights,
    ])
}

/// The settings a prepared render's data (photon maps, radii, disc hierarchy, irradiance
/// cache) depends on, as text: all of `[render]` and `[integrator]` but the samples per pixel,
/// which only the pixel pass reads (the cache's pre-pass places its records by pixel, not by
/// sample). A maps file keeps it, so that a mismatch can name the keys ([`differences`]).
pub fn settings_text(scene: &Scene) -> String {
    let mut render = scene.render.clone();
    render.spp = 0;
    let mut integrator = scene.integrator.clone();
    integrator.path_spp = 0;
    // How a progressive render shrinks radii between passes; one pass (a maps file) is the
    // same without it.
    integrator.alpha = 0.0;
    format!("{render:?}\n{integrator:?}")
}

/// The hash of [`settings_text`].
pub fn settings_hash(scene: &Scene) -> u64 {
    xxhash_rust::xxh3::xxh3_64(settings_text(scene).as_bytes())
}

/// The keys whose values differ between two [`settings_text`]s, as `render.seed = 1 (LABEL:
/// 2)` lines with `other_label` naming the second, in the scene file's key names where they
/// match (`render.*`, `integrator.*`).
pub fn differences(ours: &str, other: &str, other_label: &str) -> Vec<String> {
    let fields = |text: &str| -> Vec<(String, String)> {
        text.lines()
            .flat_map(|line| {
                let (table, body) = line.split_once(" { ").unwrap_or(("", line));
                let table = match table {
                    "RenderSettings" => "render",
                    "IntegratorSettings" => "integrator",
                    t => t,
                };
                top_level_fields(body.strip_suffix(" }").unwrap_or(body))
                    .into_iter()
                    .map(move |(k, v)| (format!("{table}.{k}"), v))
            })
            .collect()
    };
    let (a, b) = (fields(ours), fields(other));
    let mut out: Vec<String> = a
        .iter()
        .filter_map(|(k, v)| match b.iter().find(|(k2, _)| k2 == k) {
            Some((_, w)) if w == v => None,
            Some((_, w)) => Some(format!("{k} = {v} ({other_label}: {w})")),
            None => Some(format!("{k} = {v} ({other_label}: not set)")),
        })
        .collect();
    if out.is_empty() && ours != other {
        out.push("the settings differ".into());
    }
    out
}

/// `a: 1, b: Foo { c: 2 }` as `[(a, 1), (b, Foo { c: 2 })]`: split at the commas outside
/// brackets.
fn top_level_fields(body: &str) -> Vec<(String, String)> {
    let (mut out, mut depth, mut start) = (Vec::new(), 0i32, 0usize);
    let mut push = |piece: &str| {
        if let Some((k, v)) = piece.split_once(": ") {
            out.push((k.trim().to_string(), v.trim().to_string()));
        }
    };
    for (i, c) in body.char_indices() {
        match c {
            '{' | '[' | '(' => depth += 1,
            '}' | ']' | ')' => depth -= 1,
            ',' if depth == 0 => {
                push(&body[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    push(&body[start..]);
    out
}

/// The identity of one image: the scene, every setting (samples per pixel included) and the
/// version of beamrad, as 16 hex digits. Tiles of one render carry the same id; tiles of
/// another render (other settings, another scene, another build) do not.
pub fn render_id(scene: &Scene) -> String {
    let all = hash_debug(&[
        &scene_hash(scene),
        &scene.render,
        &scene.integrator,
        &env!("CARGO_PKG_VERSION"),
    ]);
    format!("{all:016x}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::parse_str;

    const SCENE: &str = r#"
        [render]
        width = 8
        height = 8
        spp = 2
        [camera]
        from = [0, 0, 5]
        to = [0, 0, 0]
        fov = 40
        [[light]]
        type = "point"
        position = [0, 1, 0]
        intensity = [1, 1, 1]
        [[medium]]
        name = "fog"
        sigma_a = [0.1, 0.1, 0.1]
        sigma_s = [0.5, 0.5, 0.5]
        [scene]
        medium = "fog"
    "#;

    fn scene(extra: &str) -> Scene {
        parse_str(
            &format!("{SCENE}{extra}"),
            std::path::Path::new("test.toml"),
            &[],
        )
        .unwrap()
    }

    #[test]
    fn each_fingerprint_covers_its_part_and_only_it() {
        let a = scene("");
        let mut b = a.clone();
        assert_eq!(
            (scene_hash(&a), settings_hash(&a), render_id(&a)),
            (scene_hash(&b), settings_hash(&b), render_id(&b))
        );
        b.render.spp = 7;
        b.source = "elsewhere.toml".into();
        assert_eq!(scene_hash(&a), scene_hash(&b));
        assert_eq!(
            settings_hash(&a),
            settings_hash(&b),
            "spp is not a map setting"
        );
        assert_ne!(render_id(&a), render_id(&b), "spp changes the image");
        b.integrator.volume_photons += 1;
        assert_ne!(settings_hash(&a), settings_hash(&b));
        assert_eq!(scene_hash(&a), scene_hash(&b));
        let mut c = a.clone();
        c.media[0].g = 0.25;
        assert_ne!(scene_hash(&a), scene_hash(&c));
        assert_eq!(settings_hash(&a), settings_hash(&c));
        assert_eq!(render_id(&a).len(), 16);
        let mut d = a.clone();
        d.render.seed = 9;
        d.integrator.k = 3;
        assert_eq!(
            differences(&settings_text(&d), &settings_text(&a), "other"),
            [
                format!("render.seed = 9 (other: {})", a.render.seed),
                format!("integrator.k = 3 (other: {})", a.integrator.k)
            ]
        );
    }
}
