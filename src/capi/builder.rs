//! A scene assembled from the C API's calls, validated by the scene-file parser itself.
//!
//! The parser's checks are interleaved with its TOML walk (every check knows its key and span),
//! so they cannot run on a [`Scene`] struct. Rather than copy them (and let the copy drift), the
//! builder writes everything but the mesh geometry as a TOML document and hands it to
//! [`parse_str`]: the same rules, the same messages, keyed as in a file (`medium.0.g`,
//! `light.1.cone`). A mesh cannot go through TOML (shapes reference files), so each mesh is
//! written as a placeholder quad that carries its `material` and `emission` (so names resolve,
//! colours are checked and emissive meshes count as lights exactly as in a file) and its
//! geometry is swapped in after parsing. The geometry itself is checked with the mesh loader's
//! own rules (`check_mesh`) when it is added. A grid medium goes the same way: it is written as
//! the homogeneous medium of its grid's box (so names, coefficients and overlaps are checked as
//! in a file), its grid read or checked when it is added and swapped in after parsing. An
//! environment map is added as the `type = "envmap"` table a file would hold, which the parser
//! reads (the image) and checks when it is added; afterwards a constant environment stands in
//! for it and the map the parser loaded is swapped in, so the image is read once.
//!
//! Each call's values are checked when the call is made, so a bad value is refused and never
//! added (a scene cannot drop an item again): the call's item alone is parsed inside a minimal
//! valid scene (a [`probe`]), with the same rules and messages, its key renumbered to the
//! item's own index and the C argument named. What the probe cannot see is checked against
//! the items added so far: unique names, media boxes that do not overlap, the number of media,
//! one environment.
//! [`SceneBuilder::build`] (`beamrad_scene_commit`) keeps what needs the whole scene and can
//! still be fixed by later calls: `render` and `camera` set, at least one light that emits,
//! the materials meshes name and the global medium (by name) defined, the global medium
//! unbounded.

use std::path::PathBuf;

use toml_edit::{value, Array, ArrayOfTables, DocumentMut, InlineTable, Item, Table};

use crate::embree::MAX_COORDINATE;
use crate::math::{Rgb, Vec3};
use crate::scene::mesh::{check_mesh, TriMesh};
use crate::scene::{
    parse_str, CameraDesc, Geometry, IntegratorSettings, LightDesc, MaterialDesc, MaterialKind,
    MediumDesc, RenderSettings, SampleSequence, Scene, SceneError, MAX_MEDIA,
};

/// What scene errors name as the file of an in-memory scene.
pub const IN_MEMORY: &str = "<in-memory scene>";

/// A triangle mesh shape as the host handed it over.
#[derive(Clone, Debug, Default)]
pub struct MeshShape {
    pub positions: Vec<Vec3>,
    pub indices: Vec<[u32; 3]>,
    /// A material name (resolved by the parser); `None`: black.
    pub material: Option<String>,
    pub emission: Rgb,
}

/// An environment map as the host named it (`beamrad_scene_add_environment_map`).
#[derive(Clone, Debug, PartialEq)]
pub struct EnvMapSource {
    /// The image's path, as given (a relative one from the process's working directory).
    pub file: String,
    /// The factor on the image's values.
    pub scale: f32,
    /// `[axis_x, axis_y, axis_z, degrees]`, the file's `transform.rotate`; `None`: unturned.
    pub rotate: Option<[f32; 4]>,
}

/// A scene under construction: the library's plain descriptions, not yet validated.
#[derive(Clone, Debug, Default)]
pub struct SceneBuilder {
    pub render: Option<RenderSettings>,
    pub camera: Option<CameraDesc>,
    pub integrator: IntegratorSettings,
    pub media: Vec<MediumDesc>,
    /// The name of the medium that fills all space.
    pub global_medium: Option<String>,
    pub materials: Vec<MaterialDesc>,
    pub meshes: Vec<MeshShape>,
    pub lights: Vec<LightDesc>,
}

/// Refuses `name` when `names` (of the items before `key`, e.g. `material.3`) holds it.
fn check_unique<'n>(
    mut names: impl Iterator<Item = &'n str>,
    name: &str,
    key: &str,
) -> Result<(), SceneError> {
    let kind = key.split('.').next().unwrap_or_default();
    match names.position(|n| n == name) {
        Some(i) => Err(scene_error(
            format!("{key}.name"),
            format!("duplicate name \"{name}\" (also `{kind}.{i}.name`) (argument `name`)"),
        )),
        None => Ok(()),
    }
}

pub(crate) fn scene_error(key: String, reason: String) -> SceneError {
    SceneError {
        file: PathBuf::from(IN_MEMORY),
        location: None,
        key,
        reason,
    }
}

/// Checks a mesh about to become `shape.{index}` with the rules a mesh file obeys, plus the
/// coordinate bound Embree enforces (so a huge vertex is a scene error, not a runtime one).
pub fn check_mesh_shape(index: usize, mesh: &MeshShape) -> Result<(), SceneError> {
    let key = format!("shape.{index}");
    let tri = TriMesh {
        positions: mesh.positions.clone(),
        indices: mesh.indices.clone(),
        normals: Vec::new(),
        uvs: Vec::new(),
    };
    check_mesh(&tri).map_err(|reason| scene_error(key.clone(), format!("mesh: {reason}")))?;
    if let Some(i) = mesh
        .positions
        .iter()
        .position(|p| p.abs().max_element() > MAX_COORDINATE)
    {
        return Err(scene_error(
            key,
            format!("mesh: vertex {i} has a coordinate above {MAX_COORDINATE:e} in magnitude"),
        ));
    }
    Ok(())
}

/// A minimal valid scene to parse one call's item in: 1x1 pixel, a camera, one light.
fn skeleton() -> SceneBuilder {
    SceneBuilder {
        render: Some(RenderSettings {
            width: 1,
            height: 1,
            spp: 1,
            seed: 0,
            max_depth: 1,
        }),
        camera: Some(CameraDesc {
            from: Vec3::new(0.0, 0.0, -1.0),
            to: Vec3::ZERO,
            up: Vec3::Y,
            fov_deg: 40.0,
        }),
        lights: vec![LightDesc::Point {
            position: Vec3::ZERO,
            intensity: Vec3::ONE,
        }],
        ..Default::default()
    }
}

/// Parses `scene` (the skeleton plus one call's item at `at`, e.g. `light.1`) and returns its
/// error keyed as the item's own index `key` (e.g. `light.3`), with the C argument that holds
/// the value: `args` maps the key under the item (`cone`) to the argument (`cone_deg`).
fn probe(
    mut scene: SceneBuilder,
    at: &str,
    key: &str,
    args: &[(&str, &str)],
) -> Result<(), SceneError> {
    match scene.build() {
        Ok(_) => Ok(()),
        Err(e) => Err(rekey(e, at, key, args)),
    }
}

/// [`probe`]'s renaming of an error: the key under `at` moved to `key`, the reason followed by
/// the C argument `args` gives for it (`"alpha_u, alpha_v"`: several).
fn rekey(mut e: SceneError, at: &str, key: &str, args: &[(&str, &str)]) -> SceneError {
    let under = if e.key == at {
        Some("")
    } else {
        e.key.strip_prefix(at).and_then(|r| r.strip_prefix('.'))
    };
    if let Some(rest) = under {
        if let Some((_, arg)) = args.iter().find(|(k, _)| *k == rest) {
            let names: Vec<String> = arg.split(", ").map(|a| format!("`{a}`")).collect();
            let noun = if names.len() > 1 {
                "arguments"
            } else {
                "argument"
            };
            e.reason = format!("{} ({noun} {})", e.reason, names.join(", "));
        }
        e.key = if rest.is_empty() {
            key.to_string()
        } else {
            format!("{key}.{rest}")
        };
    }
    e
}

/// Parses a document the builder wrote, with the scene file's rules.
fn parse_generated(doc: &DocumentMut) -> Result<Scene, SceneError> {
    parse_str(&doc.to_string(), &PathBuf::from(IN_MEMORY), &[]).map_err(|mut e| {
        // Line and column point into the generated document, which the host never sees.
        e.location = None;
        e
    })
}

fn vec3(v: Vec3) -> Item {
    value(Array::from_iter(v.to_array().map(f64::from)))
}

/// A count as a TOML integer. The C API checks counts against their limits with the value the
/// caller passed before they get here; one beyond `i64` would saturate (rather than wrap to a
/// small valid number).
fn count(n: u64) -> Item {
    value(i64::try_from(n).unwrap_or(i64::MAX))
}

impl SceneBuilder {
    /// `beamrad_scene_set_render`'s values, checked with the `[render]` rules.
    pub fn set_render(&mut self, render: RenderSettings) -> Result<(), SceneError> {
        let args = [
            ("width", "settings->width"),
            ("height", "settings->height"),
            ("spp", "settings->spp"),
            ("max_depth", "settings->max_depth"),
        ];
        let mut p = skeleton();
        p.render = Some(render.clone());
        probe(p, "render", "render", &args)?;
        self.render = Some(render);
        Ok(())
    }

    /// `beamrad_scene_set_camera`'s values, checked with the `[camera]` rules.
    pub fn set_camera(&mut self, camera: CameraDesc) -> Result<(), SceneError> {
        let args = [
            ("from", "from"),
            ("to", "to"),
            ("up", "up"),
            ("fov", "fov_deg"),
        ];
        let mut p = skeleton();
        p.camera = Some(camera.clone());
        probe(p, "camera", "camera", &args)?;
        self.camera = Some(camera);
        Ok(())
    }

    /// `beamrad_scene_set_integrator`'s values, checked with the `[integrator]` rules (the
    /// counts are checked before they get here, see `scene::count`).
    pub fn set_integrator(&mut self, integrator: IntegratorSettings) -> Result<(), SceneError> {
        let args = [
            ("radius", "settings->radius"),
            ("step", "settings->step"),
            ("path_spp", "settings->path_spp"),
        ];
        self.check_integrator(integrator, &args)
    }

    /// `beamrad_scene_set_final_gather`'s value, checked with the `[integrator]` rules.
    pub fn set_final_gather(&mut self, final_gather: u32) -> Result<(), SceneError> {
        let integrator = IntegratorSettings {
            final_gather,
            ..self.integrator.clone()
        };
        self.check_integrator(integrator, &[("final_gather", "final_gather")])
    }

    /// `beamrad_scene_set_irradiance_cache`'s value, checked with the `[integrator]` rules.
    pub fn set_irradiance_cache(&mut self, irradiance_cache: f32) -> Result<(), SceneError> {
        let integrator = IntegratorSettings {
            irradiance_cache,
            ..self.integrator.clone()
        };
        self.check_integrator(integrator, &[("irradiance_cache", "error")])
    }

    /// Takes `integrator` once it passes the `[integrator]` rules, naming the C argument
    /// `args` gives for a key in an error ([`probe`]).
    fn check_integrator(
        &mut self,
        integrator: IntegratorSettings,
        args: &[(&str, &str)],
    ) -> Result<(), SceneError> {
        let mut p = skeleton();
        p.integrator = integrator.clone();
        probe(p, "integrator", "integrator", args)?;
        self.integrator = integrator;
        Ok(())
    }

    /// `beamrad_scene_add_material`, `beamrad_scene_add_conductor`,
    /// `beamrad_scene_add_rough_dielectric` and `beamrad_scene_add_plastic`: checked with the
    /// `[[material]]` rules and against the names added so far.
    pub fn add_material(&mut self, material: MaterialDesc) -> Result<(), SceneError> {
        let index = self.materials.len();
        let key = format!("material.{index}");
        let mut p = skeleton();
        p.materials.push(material.clone());
        let args = [
            ("name", "name"),
            ("reflectance", "reflectance"),
            ("ior", "ior"),
            ("eta", "eta"),
            ("k", "k"),
            ("specular_reflectance", "specular_reflectance"),
            ("roughness", "alpha_u, alpha_v"),
            ("distribution", "distribution"),
        ];
        probe(p, "material.0", &key, &args)?;
        let names = self.materials.iter().map(|m| m.name.as_str());
        check_unique(names, &material.name, &key)?;
        self.materials.push(material);
        Ok(())
    }

    /// `beamrad_scene_add_mesh`: the geometry with the mesh loader's rules, the emission and
    /// the material's name with the `[[shape]]` ones (whether that material exists is the
    /// commit's to check: it may be added later).
    pub fn add_mesh(&mut self, mesh: MeshShape) -> Result<(), SceneError> {
        let index = self.meshes.len();
        check_mesh_shape(index, &mesh)?;
        let mut p = skeleton();
        // A stand-in for the material named, so that only the name's own rules apply (a blank
        // name is left to `shape.N.material`'s rule).
        if let Some(name) = mesh.material.as_ref().filter(|n| !n.trim().is_empty()) {
            p.materials.push(MaterialDesc {
                name: name.clone(),
                kind: MaterialKind::Diffuse {
                    reflectance: Vec3::ZERO.into(),
                },
            });
        }
        p.meshes.push(MeshShape {
            positions: Vec::new(),
            indices: Vec::new(),
            ..mesh.clone()
        });
        let args = [("material", "material"), ("emission", "emission")];
        probe(p, "shape.0", &format!("shape.{index}"), &args)?;
        self.meshes.push(mesh);
        Ok(())
    }

    /// `beamrad_scene_add_point_light`, `beamrad_scene_add_spot_light`,
    /// `beamrad_scene_add_distant_light` and `beamrad_scene_add_constant_environment`: checked
    /// with the `[[light]]` rules.
    pub fn add_light(&mut self, light: LightDesc) -> Result<(), SceneError> {
        let args = [
            ("position", "position"),
            ("to", "to"),
            ("intensity", "intensity"),
            ("cone", "cone_deg"),
            ("falloff_start", "falloff_start_deg"),
            ("direction", "direction"),
            ("irradiance", "irradiance"),
            ("angle", "angle_deg"),
            ("radiance", "radiance"),
        ];
        let mut p = skeleton();
        // After the skeleton's light: a light that emits nothing is no error of its own.
        p.lights.push(light.clone());
        probe(p, "light.1", &format!("light.{}", self.lights.len()), &args)?;
        self.lights.push(light);
        Ok(())
    }

    /// `beamrad_scene_add_environment_map`: the `[[light]]` table a scene file would hold
    /// (`type = "envmap"`, `file`, `scale`, `transform = { rotate }`), parsed inside the
    /// skeleton, so that the parser itself reads the image and checks it and the values, once.
    /// The map it loaded is what the builder keeps (see [`SceneBuilder::to_toml`]).
    pub fn add_environment_map(&mut self, source: &EnvMapSource) -> Result<(), SceneError> {
        let key = format!("light.{}", self.lights.len());
        let mut t = Table::new();
        t["type"] = value("envmap");
        t["file"] = value(source.file.as_str());
        t["scale"] = value(f64::from(source.scale));
        if let Some(rotate) = source.rotate {
            let mut transform = InlineTable::new();
            transform.insert("rotate", Array::from_iter(rotate.map(f64::from)).into());
            t["transform"] = value(transform);
        }
        let mut doc = skeleton().to_toml();
        let Some(lights) = doc["light"].as_array_of_tables_mut() else {
            unreachable!("the skeleton has a light");
        };
        // After the skeleton's light, as in `add_light`.
        lights.push(t);
        let args = [
            ("file", "path"),
            ("scale", "scale"),
            ("transform.rotate", "rotation_axis, rotation_deg"),
        ];
        let mut scene = parse_generated(&doc).map_err(|e| rekey(e, "light.1", &key, &args))?;
        match scene.lights.pop() {
            Some(map @ LightDesc::EnvironmentMap { .. }) => self.lights.push(map),
            other => unreachable!("an envmap table parsed as {other:?}"),
        }
        Ok(())
    }

    /// The index of the scene's environment light (constant or map; a scene has at most one).
    pub fn environment(&self) -> Option<usize> {
        self.lights.iter().position(|l| {
            matches!(
                l,
                LightDesc::Environment { .. } | LightDesc::EnvironmentMap { .. }
            )
        })
    }

    /// `beamrad_scene_add_medium`: checked with the `[[medium]]` rules, and against the media
    /// added so far (names, overlapping boxes, their number).
    pub fn add_medium(&mut self, medium: MediumDesc) -> Result<(), SceneError> {
        let index = self.media.len();
        let key = format!("medium.{index}");
        if index >= MAX_MEDIA {
            return Err(scene_error(
                key,
                format!("a scene holds at most {MAX_MEDIA} media (photons record their medium in 16 bits)"),
            ));
        }
        let args = [
            ("name", "name"),
            ("sigma_a", "sigma_a"),
            ("sigma_s", "sigma_s"),
            ("g", "g"),
            ("bounds.min", "bounds_min"),
            ("bounds.max", "bounds_max"),
        ];
        let mut p = skeleton();
        p.media.push(medium.clone());
        probe(p, "medium.0", &key, &args)?;
        check_unique(
            self.media.iter().map(|m| m.name.as_str()),
            &medium.name,
            &key,
        )?;
        if let Some(b) = medium.bounds {
            let overlapping = self.media.iter().enumerate().find(|(_, m)| {
                // One box strictly inside the other nests (the inner medium wins).
                m.bounds
                    .is_some_and(|a| a.overlaps(&b) && (a == b || !(a.holds(&b) || b.holds(&a))))
            });
            if let Some((i, other)) = overlapping {
                return Err(scene_error(
                    format!("{key}.bounds"),
                    format!(
                        "the bounds of medium \"{}\" overlap those of medium \"{}\" \
                         (`medium.{i}`): boxes of bounded media must not overlap unless one lies inside \
                         the other (arguments \
                         `bounds_min`, `bounds_max`)",
                        medium.name, other.name
                    ),
                ));
            }
        }
        self.media.push(medium);
        Ok(())
    }

    /// `beamrad_scene_set_global_medium`: a name, or `None`. A medium of that name already
    /// added must have no bounds; one not added yet is the commit's to find.
    pub fn set_global_medium(&mut self, name: Option<String>) -> Result<(), SceneError> {
        if let Some(name) = &name {
            if name.trim().is_empty() {
                // The parser's rule for names (`Field::name`); a stand-in medium below could
                // not carry an empty one.
                return Err(scene_error(
                    "scene.medium".into(),
                    "must not be empty (argument `name`)".into(),
                ));
            }
            let mut p = skeleton();
            p.global_medium = Some(name.clone());
            // The medium itself, or a stand-in so that only the name's own rules apply.
            p.media.push(
                self.media
                    .iter()
                    .find(|m| &m.name == name)
                    .cloned()
                    .unwrap_or_else(|| MediumDesc {
                        name: name.clone(),
                        sigma_a: Vec3::ZERO,
                        sigma_s: Vec3::ZERO,
                        g: 0.0,
                        bounds: None,
                        density: None,
                        albedo: None,
                        interior_of: None,
                    }),
            );
            probe(p, "scene.medium", "scene.medium", &[("", "name")])?;
        }
        self.global_medium = name;
        Ok(())
    }

    /// The TOML document of everything but the mesh geometry and the environment maps' images
    /// (see the module docs).
    fn to_toml(&self) -> DocumentMut {
        fn write_roughness(t: &mut Table, r: Option<&crate::scene::Roughness>) {
            if let Some(r) = r {
                t["roughness"] = value(Array::from_iter([
                    f64::from(r.alpha_u),
                    f64::from(r.alpha_v),
                ]));
                t["distribution"] = value(match r.distribution {
                    crate::scene::MicrofacetKind::Ggx => "ggx",
                    crate::scene::MicrofacetKind::Beckmann => "beckmann",
                });
            }
        }
        let mut doc = DocumentMut::new();
        if let Some(r) = &self.render {
            let mut t = Table::new();
            t["width"] = count(r.width.into());
            t["height"] = count(r.height.into());
            t["spp"] = count(r.spp.into());
            t["max_depth"] = count(r.max_depth.into());
            // The seed is any u64 but TOML integers stop at i64::MAX: it needs no validation,
            // so it is set on the parsed scene instead (see `build`).
            doc["render"] = Item::Table(t);
        }
        if let Some(c) = &self.camera {
            let mut t = Table::new();
            t["from"] = vec3(c.from);
            t["to"] = vec3(c.to);
            t["up"] = vec3(c.up);
            t["fov"] = value(f64::from(c.fov_deg));
            doc["camera"] = Item::Table(t);
        }
        let i = &self.integrator;
        let mut t = Table::new();
        t["estimator"] = value(i.estimator.name());
        t["volume_photons"] = count(i.volume_photons as u64);
        t["surface_photons"] = count(i.surface_photons as u64);
        t["k"] = count(i.k as u64);
        t["radius"] = value(f64::from(i.radius));
        t["step"] = value(f64::from(i.step));
        t["backend"] = value(i.backend.name());
        t["path_spp"] = count(i.path_spp.into());
        t["final_gather"] = count(i.final_gather.into());
        t["irradiance_cache"] = value(f64::from(i.irradiance_cache));
        t["kernel"] = value(i.kernel.name());
        t["radius_rule"] = value(i.radius_rule.name());
        t["sampler"] = value(match i.sampler {
            SampleSequence::QuasiRandom => "sobol",
            SampleSequence::Independent => "independent",
        });
        t["photon_sampler"] = value(match i.photon_sampler {
            SampleSequence::QuasiRandom => "halton",
            SampleSequence::Independent => "independent",
        });
        doc["integrator"] = Item::Table(t);
        if let Some(name) = &self.global_medium {
            let mut t = Table::new();
            t["medium"] = value(name.as_str());
            doc["scene"] = Item::Table(t);
        }

        let mut media = ArrayOfTables::new();
        for m in &self.media {
            let mut t = Table::new();
            t["name"] = value(m.name.as_str());
            t["sigma_a"] = vec3(m.sigma_a);
            t["sigma_s"] = vec3(m.sigma_s);
            t["g"] = value(f64::from(m.g));
            if let Some(b) = m.bounds {
                let mut bounds = InlineTable::new();
                bounds.insert(
                    "min",
                    Array::from_iter(b.min.to_array().map(f64::from)).into(),
                );
                bounds.insert(
                    "max",
                    Array::from_iter(b.max.to_array().map(f64::from)).into(),
                );
                t["bounds"] = value(bounds);
            }
            media.push(t);
        }
        let mut materials = ArrayOfTables::new();
        for m in &self.materials {
            let mut t = Table::new();
            t["name"] = value(m.name.as_str());
            // The C API's materials are constants (it has no textures).
            match &m.kind {
                MaterialKind::Diffuse { reflectance } => {
                    t["type"] = value("diffuse");
                    t["reflectance"] = vec3(reflectance.mean());
                }
                MaterialKind::Mirror { reflectance } => {
                    t["type"] = value("mirror");
                    t["reflectance"] = vec3(reflectance.mean());
                }
                // The C API's glass is clear.
                MaterialKind::Dielectric { ior, .. } => {
                    t["type"] = value("dielectric");
                    t["ior"] = value(f64::from(*ior));
                }
                MaterialKind::ThinDielectric { ior, .. } => {
                    t["type"] = value("thindielectric");
                    t["ior"] = value(f64::from(*ior));
                }
                // A kind the C API has no call for yet, written out for completeness.
                MaterialKind::RoughDiffuse {
                    reflectance,
                    alpha,
                    fast,
                } => {
                    t["type"] = value("diffuse");
                    t["reflectance"] = vec3(reflectance.mean());
                    t["roughness"] = value(f64::from(*alpha));
                    t["fast_approximation"] = value(*fast);
                }
                MaterialKind::Conductor {
                    eta,
                    k,
                    specular_reflectance,
                    roughness,
                } => {
                    t["type"] = value("conductor");
                    t["eta"] = vec3(*eta);
                    t["k"] = vec3(*k);
                    t["specular_reflectance"] = vec3(specular_reflectance.mean());
                    write_roughness(&mut t, roughness.as_ref());
                }
                MaterialKind::RoughDielectric { ior, roughness, .. } => {
                    t["type"] = value("roughdielectric");
                    t["ior"] = value(f64::from(*ior));
                    write_roughness(&mut t, Some(roughness));
                }
                MaterialKind::Plastic {
                    ior,
                    reflectance,
                    specular_reflectance,
                    roughness,
                } => {
                    t["type"] = value("plastic");
                    t["ior"] = value(f64::from(*ior));
                    t["reflectance"] = vec3(reflectance.mean());
                    t["specular_reflectance"] = vec3(*specular_reflectance);
                    write_roughness(&mut t, roughness.as_ref());
                }
            }
            materials.push(t);
        }
        let mut shapes = ArrayOfTables::new();
        for m in &self.meshes {
            // The placeholder: any valid quad; its geometry is replaced after parsing.
            let mut t = Table::new();
            t["type"] = value("quad");
            t["origin"] = vec3(Vec3::ZERO);
            t["edge_u"] = vec3(Vec3::X);
            t["edge_v"] = vec3(Vec3::Z);
            if let Some(name) = &m.material {
                t["material"] = value(name.as_str());
            }
            t["emission"] = vec3(m.emission);
            shapes.push(t);
        }
        let mut lights = ArrayOfTables::new();
        for l in &self.lights {
            let mut t = Table::new();
            match l {
                LightDesc::Point {
                    position,
                    intensity,
                } => {
                    t["type"] = value("point");
                    t["position"] = vec3(*position);
                    t["intensity"] = vec3(*intensity);
                }
                LightDesc::Spot {
                    position,
                    to,
                    intensity,
                    cone_deg,
                    falloff_start_deg,
                } => {
                    t["type"] = value("spot");
                    t["position"] = vec3(*position);
                    t["to"] = vec3(*to);
                    t["intensity"] = vec3(*intensity);
                    t["cone"] = value(f64::from(*cone_deg));
                    t["falloff_start"] = value(f64::from(*falloff_start_deg));
                }
                LightDesc::Distant {
                    direction,
                    irradiance,
                    angle_deg,
                } => {
                    t["direction"] = vec3(*direction);
                    t["irradiance"] = vec3(*irradiance);
                    if *angle_deg > 0.0 {
                        t["type"] = value("sun");
                        t["angle"] = value(f64::from(*angle_deg));
                    } else {
                        t["type"] = value("directional");
                    }
                }
                LightDesc::Environment { radiance } => {
                    t["type"] = value("constant");
                    t["radiance"] = vec3(*radiance);
                }
                LightDesc::EnvironmentMap { .. } => {
                    // Read and checked when it was added (`add_environment_map`); a constant
                    // environment that emits stands in for it (the same "one environment" and
                    // "a light that emits" rules apply) and the map is swapped in after
                    // parsing, so the image is not read again.
                    t["type"] = value("constant");
                    t["radiance"] = vec3(Vec3::ONE);
                }
            }
            lights.push(t);
        }
        for (key, tables) in [
            ("medium", media),
            ("material", materials),
            ("shape", shapes),
            ("light", lights),
        ] {
            if !tables.is_empty() {
                doc[key] = Item::ArrayOfTables(tables);
            }
        }
        doc
    }

    /// Validates the scene with the scene file's rules. On success the mesh data moves into
    /// the scene (the builder is spent); on failure the builder is left as it was, so the host
    /// can fix it and commit again.
    pub fn build(&mut self) -> Result<Scene, SceneError> {
        let mut scene = parse_generated(&self.to_toml())?;
        scene.source = PathBuf::new();
        if let Some(r) = &self.render {
            scene.render.seed = r.seed;
        }
        for (medium, desc) in scene.media.iter_mut().zip(&self.media) {
            medium.density = desc.density.clone();
            medium.albedo = desc.albedo.clone();
        }
        debug_assert_eq!(scene.lights.len(), self.lights.len());
        for (light, desc) in scene.lights.iter_mut().zip(&self.lights) {
            if let LightDesc::EnvironmentMap { .. } = desc {
                *light = desc.clone();
            }
        }
        debug_assert_eq!(scene.shapes.len(), self.meshes.len());
        for (shape, mesh) in scene.shapes.iter_mut().zip(&mut self.meshes) {
            shape.geometry = Geometry::Mesh {
                positions: std::mem::take(&mut mesh.positions),
                indices: std::mem::take(&mut mesh.indices),
                normals: Vec::new(),
                uvs: Vec::new(),
                file: PathBuf::new(),
            };
        }
        self.meshes.clear();
        Ok(scene)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn minimal() -> SceneBuilder {
        SceneBuilder {
            render: Some(RenderSettings {
                width: 8,
                height: 4,
                spp: 1,
                seed: u64::MAX,
                max_depth: 4,
            }),
            camera: Some(CameraDesc {
                from: Vec3::new(0.0, 1.0, -4.0),
                to: Vec3::new(0.0, 1.0, 0.0),
                up: Vec3::Y,
                fov_deg: 40.0,
            }),
            lights: vec![LightDesc::Point {
                position: Vec3::Y,
                intensity: Vec3::splat(1.0),
            }],
            ..Default::default()
        }
    }

    #[test]
    fn a_minimal_scene_builds_and_keeps_a_full_u64_seed() {
        let scene = minimal().build().unwrap();
        assert_eq!(scene.render.seed, u64::MAX);
        assert_eq!(scene.render.width, 8);
    }

    #[test]
    fn errors_are_keyed_like_the_file_without_a_location() {
        let mut b = minimal();
        b.media.push(MediumDesc {
            name: "fog".into(),
            sigma_a: Vec3::ZERO,
            sigma_s: Vec3::ONE,
            g: 1.5,
            bounds: None,
            density: None,
            albedo: None,
            interior_of: None,
        });
        let e = b.build().unwrap_err();
        assert_eq!(e.key, "medium.0.g");
        assert_eq!(e.location, None);
        let mut b = minimal();
        b.meshes.push(MeshShape {
            material: Some("nope".into()),
            ..Default::default()
        });
        assert_eq!(b.build().unwrap_err().key, "shape.0.material");
    }

    #[test]
    fn an_emissive_mesh_is_a_light_and_gets_its_geometry() {
        let mut b = minimal();
        b.lights.clear();
        let mesh = MeshShape {
            positions: vec![Vec3::ZERO, Vec3::X, Vec3::Z],
            indices: vec![[0, 1, 2]],
            material: None,
            emission: Vec3::ONE,
        };
        check_mesh_shape(0, &mesh).unwrap();
        b.meshes.push(mesh);
        let scene = b.build().unwrap();
        assert!(
            matches!(&scene.shapes[0].geometry, Geometry::Mesh { indices, .. } if indices.len() == 1)
        );
    }

    #[test]
    fn an_environment_map_is_read_when_added_and_swapped_in_at_the_build() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("sky.pfm");
        let mut sky = crate::image::Image::new(4, 2);
        sky.pixels.fill(Vec3::new(0.5, 0.25, 1.0));
        sky.write(&file).unwrap();
        let mut b = minimal();
        let source = EnvMapSource {
            file: file.to_str().unwrap().to_string(),
            scale: 2.0,
            rotate: Some([0.0, 0.0, 0.0, 10.0]),
        };
        let e = b.add_environment_map(&source).unwrap_err();
        assert_eq!(e.key, "light.1.transform.rotate");
        assert!(
            e.reason
                .ends_with("(arguments `rotation_axis`, `rotation_deg`)"),
            "{}",
            e.reason
        );
        assert_eq!(b.lights.len(), 1);
        b.add_environment_map(&EnvMapSource {
            rotate: Some([0.0, 1.0, 0.0, 10.0]),
            ..source
        })
        .unwrap();
        assert_eq!(b.environment(), Some(1));
        // The commit does not read the image again.
        std::fs::remove_file(&file).unwrap();
        let scene = b.build().unwrap();
        assert!(matches!(
            &scene.lights[1],
            LightDesc::EnvironmentMap { map } if map.scale == 2.0 && map.file == file
        ));
    }

    #[test]
    fn bad_meshes_are_refused_with_the_loader_rules() {
        let bad_index = MeshShape {
            positions: vec![Vec3::ZERO; 3],
            indices: vec![[0, 1, 3]],
            ..Default::default()
        };
        assert!(check_mesh_shape(2, &bad_index).unwrap_err().key == "shape.2");
        let huge = MeshShape {
            positions: vec![Vec3::splat(1e30); 3],
            indices: vec![[0, 1, 2]],
            ..Default::default()
        };
        assert!(check_mesh_shape(0, &huge).is_err());
    }
}
