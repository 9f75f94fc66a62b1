//! `<integrator>` -> `[integrator]` and `render.max_depth`.
//!
//! - `photonmapper` (Mitsuba 0.6's, whose volume estimate is the beam radiance estimate) ->
//!   `estimator = "beam"` with `kernel = "biweight"` (its kernel `K2 = (3/pi)(1 - d^2/r^2)^2`
//!   is beamrad's biweight): `volumePhotons` -> `volume_photons`, `globalPhotons` ->
//!   `surface_photons`, `volumeLookupSize` (default `lookupSize`, 120) -> `k`, and Mitsuba's
//!   radius rule (the distance to the `sqrt(k)`-th nearest photon scaled by `sqrt(k / sqrt(k))`,
//!   an area ratio) -> `radius_rule = "area-ratio"`.
//! - `volpath`, `volpath_simple`, `path` (and 3's `volpathmis`) -> `estimator = "path"`,
//!   whose samples per pixel (`path_spp`) are the sampler's.
//! - `moment` (Mitsuba 3's wrapper that adds the second moment of each inner integrator as
//!   extra channels) -> its first inner integrator, with a warning: the image is that
//!   integrator's, the moments are not produced.
//!
//! Depth: Mitsuba's `maxDepth` counts path vertices after the camera (1: only emitters seen
//! directly, 2: direct light), beamrad's `max_depth` scattering events (1: direct light), so
//! `max_depth = maxDepth - 1`. `maxDepth = -1` (unbounded) becomes 127: what Mitsuba's photon
//! mapper itself uses for -1 (128), and for the path tracers a bound with a warning.

use super::document::Element;
use super::plugin::{Plugin, Reader, Result};

/// What the integrator gives; counts as `i64` (the shared validation checks ranges).
pub(super) struct Integrator<'d> {
    pub estimator: &'static str,
    pub kernel: Option<&'static str>,
    pub radius_rule: Option<&'static str>,
    pub max_depth: Option<(i64, &'d Element)>,
    pub volume_photons: Option<(i64, &'d Element)>,
    pub surface_photons: Option<(i64, &'d Element)>,
    pub k: Option<(i64, &'d Element)>,
    /// `path_spp` is the sampler's count (path tracers only).
    pub path_spp_from_sampler: bool,
    pub el: &'d Element,
}

/// beamrad's depth for Mitsuba's `maxDepth = -1`.
const UNBOUNDED_DEPTH: i64 = 127;

pub(super) fn integrator<'d>(
    r: &Reader<'d>,
    el: &'d Element,
    has_media: bool,
) -> Result<Integrator<'d>> {
    let p = Plugin::new(r, el)?;
    if p.ty == "moment" {
        let inner = p.take("integrator")?;
        let Some(first) = inner.first() else {
            return Err(p.error("a moment integrator needs the integrator it wraps"));
        };
        p.finish()?;
        p.warn(format!(
            "moment: beamrad renders the image of the integrator it wraps{}; the second \
             moment (Mitsuba's extra channels) is not produced",
            if inner.len() > 1 {
                format!(
                    " (the first of {}; the others are not rendered)",
                    inner.len()
                )
            } else {
                String::new()
            }
        ));
        return integrator(r, first.el, has_media);
    }
    let photon_mapper = match p.ty.as_str() {
        "photonmapper" => true,
        "volpath" | "volpath_simple" | "path" | "volpathmis" => false,
        other => {
            return Err(p.error(format!(
                "integrator \"{other}\" is not supported (beamrad maps photonmapper to its beam \
                 estimate, volpath, volpath_simple and path to its path tracer, and renders the \
                 integrator inside a moment){}",
                if matches!(other, "irrcache" | "adaptive" | "multichannel") {
                    "; put the inner integrator at the top level"
                } else {
                    ""
                }
            )))
        }
    };
    if let Some((true, h_el)) = p.boolean("hide_emitters")? {
        return Err(r.error(
            h_el,
            "hideEmitters is not supported: beamrad always shows the emitters it sees",
        ));
    }
    let max_depth = match p.int("max_depth")? {
        None if photon_mapper => {
            p.note(
                "maxDepth -1 (Mitsuba's default): as Mitsuba's photon mapper, 128 -> max_depth 127",
            );
            Some((UNBOUNDED_DEPTH, el))
        }
        None => {
            p.warn(format!(
                "maxDepth -1 (Mitsuba's default, unbounded): beamrad bounds paths at max_depth \
                 {UNBOUNDED_DEPTH} (Russian roulette ends nearly all of them sooner)"
            ));
            Some((UNBOUNDED_DEPTH, el))
        }
        Some((-1, d_el)) => {
            if !photon_mapper {
                r.warn(
                    d_el,
                    format!("maxDepth -1 (unbounded): beamrad bounds paths at max_depth {UNBOUNDED_DEPTH}"),
                );
            }
            Some((UNBOUNDED_DEPTH, d_el))
        }
        Some((d, d_el)) if d < 2 => {
            return Err(r.error(
                d_el,
                format!(
                    "maxDepth {d}: beamrad renders at least direct light (maxDepth 2, max_depth 1)"
                ),
            ))
        }
        Some((d, d_el)) => Some((d - 1, d_el)),
    };
    p.ignore(&["rr_depth"], "beamrad's Russian roulette is its own");
    let mut out = Integrator {
        estimator: if photon_mapper { "beam" } else { "path" },
        kernel: None,
        radius_rule: None,
        max_depth,
        volume_photons: None,
        surface_photons: None,
        k: None,
        path_spp_from_sampler: !photon_mapper,
        el,
    };
    if photon_mapper {
        out.kernel = Some("biweight");
        out.radius_rule = Some("area-ratio");
        out.volume_photons = Some(p.int("volume_photons")?.unwrap_or((250_000, el)));
        out.surface_photons = Some(p.int("global_photons")?.unwrap_or((250_000, el)));
        let lookup = p.int("lookup_size")?;
        let volume_lookup = p.int("volume_lookup_size")?;
        let k = volume_lookup.or(lookup).unwrap_or((120, el));
        out.k = Some(k);
        for key in ["global_lookup_size", "caustic_lookup_size"] {
            if let Some((n, n_el)) = p.int(key)? {
                if n != k.0 {
                    r.warn(
                        n_el,
                        format!("beamrad uses one k ({}) for every photon map", k.0),
                    );
                }
            }
        }
        match p.int("caustic_photons")? {
            Some((0, _)) => {}
            c => p.warn(format!(
                "causticPhotons {}: beamrad keeps no separate caustic map (its surface map, \
                 globalPhotons, holds caustic paths too)",
                c.map_or(250_000, |(n, _)| n)
            )),
        }
        for key in ["global_lookup_radius", "caustic_lookup_radius"] {
            if let Some((_, l_el)) = p.float(key)? {
                r.warn(l_el, "beamrad's surface estimate gathers the k nearest photons, without a radius bound");
            }
        }
        p.ignore(
            &[
                "direct_samples",
                "glossy_samples",
                "max_specular_depth",
                "granularity",
                "gather_locally",
                "auto_cancel_gathering",
            ],
            "beamrad samples direct light once per camera sample and follows specular paths",
        );
        p.note(format!(
            "-> estimator beam, kernel biweight, radius_rule area-ratio, volume_photons {}, surface_photons {}, k {}",
            out.volume_photons.map_or(0, |v| v.0),
            out.surface_photons.map_or(0, |v| v.0),
            k.0
        ));
    } else {
        p.ignore(&["strict_normals"], "beamrad's normals are geometric");
        if p.ty == "path" && has_media {
            p.warn("Mitsuba's path tracer ignores participating media; beamrad's renders them");
        }
        p.note("-> estimator path (path_spp = the sampler's sample count)");
    }
    p.finish()?;
    Ok(out)
}
