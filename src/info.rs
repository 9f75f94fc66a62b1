//! The text of `beamrad info`: what a scene holds and what a render of it will do.

use std::fmt::Write;

use crate::plan::Plan;
use crate::scene::{Geometry, LightDesc, MaterialKind, Note, Scene};

/// A human-readable description of `scene` and its pipeline `plan`.
pub fn describe(scene: &Scene, plan: &Plan) -> String {
    let mut s = String::new();
    let r = &scene.render;
    let i = &scene.integrator;
    let _ = writeln!(s, "scene      {}", scene.source.display());
    let _ = writeln!(
        s,
        "image      {}x{}, spp {}, seed {}, max_depth {}",
        r.width, r.height, r.spp, r.seed, r.max_depth
    );
    let _ = writeln!(
        s,
        "estimator  {} (backend {}, k {}, radius {}, step {}, kernel {}, path_spp {}, final_gather {}, irradiance_cache {})",
        i.estimator.name(),
        i.backend.name(),
        i.k,
        if i.radius > 0.0 {
            i.radius.to_string()
        } else {
            format!("adaptive ({})", i.radius_rule.name())
        },
        i.step,
        i.kernel.name(),
        i.path_spp,
        i.final_gather,
        i.irradiance_cache
    );
    let _ = writeln!(
        s,
        "embree     {}, {} kernels (docs/determinism.md)",
        crate::embree::embree_version(),
        crate::embree::environment_kernels()
    );
    let _ = writeln!(
        s,
        "lights     {}",
        scene.lights.len()
            + scene
                .shapes
                .iter()
                .filter(|x| x.emission.max_element() > 0.0)
                .count()
    );
    for l in &scene.lights {
        let _ = match l {
            LightDesc::Point { position, intensity } => writeln!(s, "  point    at {position} intensity {intensity}"),
            LightDesc::Spot { position, to, intensity, cone_deg, falloff_start_deg } => writeln!(
                s,
                "  spot     at {position} -> {to} intensity {intensity} cone {cone_deg} deg (falloff from {falloff_start_deg})"
            ),
            LightDesc::Distant { direction, irradiance, angle_deg } if *angle_deg > 0.0 => writeln!(
                s,
                "  sun      along {direction} irradiance {irradiance} angular radius {angle_deg} deg"
            ),
            LightDesc::Distant { direction, irradiance, .. } => writeln!(
                s,
                "  directional along {direction} irradiance {irradiance}"
            ),
            LightDesc::Environment { radiance } => {
                writeln!(s, "  constant environment radiance {radiance}")
            }
            LightDesc::EnvironmentMap { map } => {
                let (w, h) = map.dims();
                writeln!(
                    s,
                    "  envmap   {} ({w} x {h}), scale {}, integral of radiance {}",
                    map.file.display(),
                    map.scale,
                    map.integral()
                )
            }
        };
    }
    for (k, sh) in scene
        .shapes
        .iter()
        .enumerate()
        .filter(|(_, x)| x.emission.max_element() > 0.0)
    {
        let _ = writeln!(s, "  area     shape {k} emission {}", sh.emission);
    }
    let _ = writeln!(s, "media      {}", scene.media.len());
    for (k, m) in scene.media.iter().enumerate() {
        let place = match (m.bounds, scene.global_medium == Some(k)) {
            (Some(_), _) if m.interior_of.is_some() => {
                let s = m.interior_of.unwrap_or_default();
                let what = match scene.shapes[s].geometry {
                    crate::scene::Geometry::Box { .. } => "box",
                    crate::scene::Geometry::Sphere { .. } => "sphere",
                    _ => "closed mesh",
                };
                format!("inside shape {s} ({what})")
            }
            (Some(b), _) => format!("in box {} .. {}", b.min, b.max),
            (None, true) => "fills all space".to_string(),
            (None, false) => "unused (unbounded and not named by [scene] medium)".to_string(),
        };
        let coefficients = match &m.albedo {
            Some(_) => format!("sigma_t {} albedo grid", m.sigma_s),
            None => format!("sigma_a {} sigma_s {}", m.sigma_a, m.sigma_s),
        };
        let _ = writeln!(s, "  {:<8} {coefficients} g {} {place}", m.name, m.g);
        if let Some(g) = &m.density {
            let [nx, ny, nz] = g.grid.dims();
            let _ = writeln!(
                s,
                "           grid {}: {nx} x {ny} x {nz} voxels ({} non-zero, max density {}), {} bricks of 8^3 stored, {:.1} MiB, {}",
                g.source,
                g.grid.nonzero_voxels(),
                g.grid.max_density(),
                g.grid.stored_bricks(),
                g.memory_bytes() as f64 / (1u64 << 20) as f64,
                g.interpolation.name()
            );
        }
        if let Some(a) = &m.albedo {
            let [nx, ny, nz] = a.dims();
            let _ = writeln!(
                s,
                "           albedo {}: {nx} x {ny} x {nz} voxels, {}, max {}, {:.1} MiB",
                a.source,
                if a.is_grey() { "grey" } else { "RGB" },
                a.max,
                a.memory_bytes() as f64 / (1u64 << 20) as f64
            );
        }
    }
    let _ = writeln!(s, "shapes     {}", scene.shapes.len());
    for (k, sh) in scene.shapes.iter().enumerate() {
        let kind = match &sh.geometry {
            Geometry::Quad { .. } => "quad".to_string(),
            Geometry::Box { .. } => "box".to_string(),
            Geometry::Sphere { .. } => "sphere".to_string(),
            Geometry::Mesh { indices, file, .. } if file.as_os_str().is_empty() => {
                format!("mesh (inline, {} triangles)", indices.len())
            }
            Geometry::Mesh { indices, file, .. } => {
                format!("mesh {} ({} triangles)", file.display(), indices.len())
            }
        };
        let mat = match sh.material.map(|m| &scene.materials[m]) {
            None => "black".to_string(),
            Some(m) => match m.kind {
                MaterialKind::Dielectric { ior, .. } => {
                    format!("{} (dielectric, ior {ior})", m.name)
                }
                MaterialKind::ThinDielectric { ior, .. } => {
                    format!("{} (thin dielectric, ior {ior})", m.name)
                }
                ref kind => format!("{} ({})", m.name, kind.type_name()),
            },
        };
        let _ = writeln!(s, "  {k:<3} {kind}, material {mat}");
    }
    let _ = writeln!(s, "stages");
    for st in &plan.stages {
        let _ = writeln!(
            s,
            "  {:<13} {:<8} {}",
            st.name,
            if st.run { "run" } else { "left out" },
            st.reason
        );
    }
    let _ = writeln!(
        s,
        "photons    volume {}, surface {}",
        plan.volume_photons, plan.surface_photons
    );
    let _ = writeln!(
        s,
        "memory     about {:.1} MiB",
        plan.estimated_bytes as f64 / (1u64 << 20) as f64
    );
    s
}

/// How a translated scene file was read (`notes` of a Mitsuba scene): every element and
/// what it became, then the approximations, one per line.
pub fn describe_notes(notes: &[Note]) -> String {
    let mut s = String::new();
    if notes.is_empty() {
        return s;
    }
    let warnings = notes.iter().filter(|n| n.warning).count();
    let _ = writeln!(
        s,
        "read       {} elements noted, {warnings} approximation{}",
        notes.len() - warnings,
        if warnings == 1 { "" } else { "s" }
    );
    for n in notes.iter().filter(|n| !n.warning) {
        let _ = writeln!(s, "  {n}");
    }
    if warnings > 0 {
        let _ = writeln!(s, "warnings");
        for n in notes.iter().filter(|n| n.warning) {
            let _ = writeln!(s, "  {n}");
        }
    }
    s
}
