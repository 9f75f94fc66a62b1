//! The maps file: everything a render of one scene reuses across its pixels (the photon maps
//! in kD-tree order, the photon radii, the disc hierarchy, the irradiance cache's records),
//! written once by `beamrad prepare` and read by every `render --maps` tile instead of tracing
//! the photons again.
//!
//! Layout, little-endian (version [`FORMAT_VERSION`]):
//!
//! | bytes      | what                                                                      |
//! |------------|---------------------------------------------------------------------------|
//! | 0..64      | [`Header`]: magic `BEAMRADM`, format version, beamrad version, the scene's and the settings' hashes ([`crate::fingerprint`]), section count, text length, header checksum |
//! | 64..       | one 32-byte [`Entry`] per section: id, element size, count, offset, checksum (XXH3 of its 4 MiB chunks' XXH3s) |
//! | ..         | text: the settings ([`fingerprint::settings_text`]), a NUL, the scene file's path |
//! | 64-aligned | the sections, each the raw bytes of one array, at 64-byte aligned offsets  |
//!
//! The header checksum covers the header (its own field as zero), the table and the text, so
//! a damaged table is found before any section is read. Each section is read straight into
//! the array it becomes, in chunks on every worker thread, each chunk's checksum computed
//! as it arrives (one pass over the bytes, no copy beyond the read itself), then the
//! structures are checked for consistency
//! ([`KdTree::from_parts`], [`Bbh::from_parts`]) so that no query can index out of bounds.
//!
//! What is not stored is rebuilt, deterministically: the squared radii, the photons' bounds,
//! the conventional estimator's occupancy boxes, the irradiance cache's lookup grid, and for
//! the Embree backend its BVH (Embree has no way to save one). A render from the file is
//! therefore bit-identical to one that traced the maps itself.

use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use bytemuck::{Pod, Zeroable};
use rayon::prelude::*;
use xxhash_rust::xxh3::{xxh3_64, Xxh3};

use crate::atomic_file::write_atomically_with;
use crate::embree::{Device, EmbreeError};
use crate::estimate::cache::{IrradianceCache, Record};
use crate::estimate::maps::{DiscIndex, PhotonDiscs, PhotonError, PhotonMaps};
use crate::fingerprint::{self, differences, scene_hash, settings_hash};
use crate::math::{Rgb, Vec3};
use crate::memory::AllocError;
use crate::photon::bbh::{Bbh, LeafQuad, Wide};
use crate::photon::kdtree::{KdTree, Node};
use crate::photon::map::PhotonMap;
use crate::scene::{Backend, Scene};

#[cfg(target_endian = "big")]
compile_error!("the maps file is little-endian and read as it is in memory");

/// The first eight bytes of every maps file.
pub const MAGIC: [u8; 8] = *b"BEAMRADM";
/// The layout this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// Sections start at multiples of this (a cache line; also what a future memory map needs).
const ALIGN: u64 = 64;
/// A section is read and checksummed in chunks of this size, in parallel: most of a large
/// file's load is the kernel faulting in and zeroing the arrays' fresh pages as they are
/// filled, which scales with the cores (a single reader loaded 9.8 GB in 9.2 s here, two in
/// less than half). Small enough that the checksum reads a chunk from the cache.
const CHUNK: usize = 4 << 20;
/// More sections than any version writes: a count beyond it is a damaged header.
const MAX_SECTIONS: u32 = 64;
/// More text than any settings print: a length beyond it is a damaged header.
const MAX_TEXT: u64 = 1 << 20;

#[derive(Clone, Copy, Pod, Zeroable)]
#[repr(C)]
struct Header {
    magic: [u8; 8],
    format_version: u32,
    sections: u32,
    /// `CARGO_PKG_VERSION`, NUL-padded.
    beamrad_version: [u8; 16],
    scene_hash: u64,
    settings_hash: u64,
    text_len: u64,
    checksum: u64,
}

#[derive(Clone, Copy, Pod, Zeroable)]
#[repr(C)]
struct Entry {
    id: u32,
    elem_size: u32,
    count: u64,
    offset: u64,
    checksum: u64,
}

/// Scalars of the prepared render (one element of section [`Id::Meta`]).
#[derive(Clone, Copy, Pod, Zeroable)]
#[repr(C)]
struct Meta {
    volume_paths: u64,
    surface_paths: u64,
    /// Bits: [`HAS_MAPS`], [`HAS_DISCS`], [`HAS_BBH`], [`HAS_CACHE`].
    flags: u32,
    cache_a: f32,
    bbh_extent: f32,
    pad: u32,
}

const HAS_MAPS: u32 = 1;
const HAS_DISCS: u32 = 2;
const HAS_BBH: u32 = 4;
const HAS_CACHE: u32 = 8;

/// The sections, by id. Volume and surface maps share the layout of [`MapIds`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
enum Id {
    Meta = 1,
    Radii = 30,
    BbhWide = 31,
    BbhQuads = 32,
    BbhRoot = 33,
    CacheRecords = 40,
}

/// The section ids of one photon map's arrays.
#[derive(Clone, Copy)]
struct MapIds {
    name: &'static str,
    base: u32,
}

const VOLUME: MapIds = MapIds {
    name: "volume",
    base: 10,
};
const SURFACE: MapIds = MapIds {
    name: "surface",
    base: 20,
};
const MAP_FIELDS: [&str; 8] = [
    "kD-tree nodes",
    "points",
    "order",
    "directions",
    "powers",
    "depths",
    "media",
    "caustic flags",
];

/// A section's name for messages.
fn section_name(id: u32) -> String {
    match id {
        1 => "the metadata".into(),
        30 => "the photon radii".into(),
        31 => "the disc hierarchy's nodes".into(),
        32 => "the disc hierarchy's leaves".into(),
        33 => "the disc hierarchy's root".into(),
        40 => "the irradiance cache's records".into(),
        10..=17 => format!("the volume photons' {}", MAP_FIELDS[id as usize - 10]),
        20..=27 => format!("the surface photons' {}", MAP_FIELDS[id as usize - 20]),
        other => format!("section {other}"),
    }
}

/// Why a maps file cannot be used. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum MapsFileError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: not a beamrad maps file (no `BEAMRADM` magic at its start)", path.display())]
    NotMapsFile { path: PathBuf },
    #[error(
        "{}: maps file format version {found}; this beamrad reads version {FORMAT_VERSION}: \
         run `beamrad prepare` again",
        path.display()
    )]
    Version { path: PathBuf, found: u32 },
    #[error(
        "{}: made by beamrad {found}, this is beamrad {}: every prepare, tile and assemble \
         of a render must run the same build",
        path.display(),
        env!("CARGO_PKG_VERSION")
    )]
    Build { path: PathBuf, found: String },
    #[error("{}: truncated: {len} bytes, its header needs {needed}", path.display())]
    Truncated {
        path: PathBuf,
        len: u64,
        needed: u64,
    },
    #[error("{}: corrupted: {what}", path.display())]
    Corrupt { path: PathBuf, what: String },
    #[error(
        "{}: made for another scene ({}): the camera, media, materials, shapes or lights \
         differ; run `beamrad prepare` on this one",
        path.display(),
        made_from.display()
    )]
    OtherScene { path: PathBuf, made_from: PathBuf },
    #[error(
        "{}: made with other settings: {}; run `beamrad prepare` with the render's settings",
        path.display(),
        differences.join(", ")
    )]
    OtherSettings {
        path: PathBuf,
        differences: Vec<String>,
    },
    #[error("{}: out of memory loading it: {source}", path.display())]
    OutOfMemory { path: PathBuf, source: AllocError },
    #[error("{}: rebuilding the Embree BVH: {source}", path.display())]
    Embree { path: PathBuf, source: EmbreeError },
}

impl MapsFileError {
    /// Whether the file itself is at fault (missing, damaged, made for something else), as
    /// opposed to this machine's memory or Embree: the CLI's exit 2.
    pub fn is_bad_input(&self) -> bool {
        !matches!(
            self,
            MapsFileError::OutOfMemory { .. } | MapsFileError::Embree { .. }
        )
    }
}

/// One section to write: its id and its bytes.
struct Out<'a> {
    id: u32,
    elem_size: u32,
    count: u64,
    bytes: &'a [u8],
}

fn out<T: Pod>(id: u32, items: &[T]) -> Out<'_> {
    Out {
        id,
        elem_size: std::mem::size_of::<T>() as u32,
        count: items.len() as u64,
        bytes: bytemuck::cast_slice(items),
    }
}

fn map_sections<'a>(ids: MapIds, map: &'a PhotonMap, caustic: &'a [u8], out_: &mut Vec<Out<'a>>) {
    let (nodes, points, order) = map.tree.parts();
    let b = ids.base;
    out_.push(out(b, nodes));
    out_.push(out(b + 1, points));
    out_.push(out(b + 2, order));
    out_.push(out(b + 3, &map.directions));
    out_.push(out(b + 4, &map.powers));
    out_.push(out(b + 5, &map.depths));
    out_.push(out(b + 6, &map.media));
    out_.push(out(b + 7, caustic));
}

/// Writes the prepared data of `scene` (`maps` and `cache`, `None` where the estimator has
/// none: `path` writes a file of metadata only) to `path`, atomically. Returns the file's
/// size in bytes.
pub fn write(
    path: &Path,
    scene: &Scene,
    maps: Option<&PhotonMaps>,
    cache: Option<&IrradianceCache>,
) -> std::io::Result<u64> {
    let caustic = |m: &PhotonMap| -> Vec<u8> { m.caustic.iter().map(|&c| c as u8).collect() };
    let (vc, sc) = maps.map_or((Vec::new(), Vec::new()), |m| {
        (caustic(&m.volume), caustic(&m.surface))
    });
    let mut meta = Meta::zeroed();
    let mut sections = Vec::new();
    if let Some(m) = maps {
        meta.flags |= HAS_MAPS;
        meta.volume_paths = m.volume.paths_emitted;
        meta.surface_paths = m.surface.paths_emitted;
        map_sections(VOLUME, &m.volume, &vc, &mut sections);
        map_sections(SURFACE, &m.surface, &sc, &mut sections);
        if let Some(d) = &m.discs {
            meta.flags |= HAS_DISCS;
            sections.push(out(Id::Radii as u32, &d.radii));
            if let DiscIndex::Bbh(b) = &d.index {
                meta.flags |= HAS_BBH;
                let (wide, quads, root, extent) = b.parts();
                meta.bbh_extent = extent;
                sections.push(out(Id::BbhWide as u32, wide));
                sections.push(out(Id::BbhQuads as u32, quads));
                sections.push(out(Id::BbhRoot as u32, std::slice::from_ref(root)));
            }
        }
    }
    if let Some(c) = cache {
        meta.flags |= HAS_CACHE;
        let (a, records) = c.parts();
        meta.cache_a = a;
        sections.push(out(Id::CacheRecords as u32, records));
    }
    let meta = [meta];
    sections.insert(0, out(Id::Meta as u32, &meta));

    let text = format!(
        "{}\0{}",
        fingerprint::settings_text(scene),
        scene.source.display()
    );
    let table_end = (std::mem::size_of::<Header>() + sections.len() * std::mem::size_of::<Entry>())
        as u64
        + text.len() as u64;
    let mut offset = table_end.next_multiple_of(ALIGN);
    let entries: Vec<Entry> = sections
        .iter()
        .map(|s| {
            let e = Entry {
                id: s.id,
                elem_size: s.elem_size,
                count: s.count,
                offset,
                checksum: checksum(s.bytes),
            };
            offset = (offset + s.bytes.len() as u64).next_multiple_of(ALIGN);
            e
        })
        .collect();
    let mut header = Header {
        magic: MAGIC,
        format_version: FORMAT_VERSION,
        sections: sections.len() as u32,
        beamrad_version: version_bytes(env!("CARGO_PKG_VERSION")),
        scene_hash: scene_hash(scene),
        settings_hash: settings_hash(scene),
        text_len: text.len() as u64,
        checksum: 0,
    };
    header.checksum = header_checksum(&header, &entries, text.as_bytes());
    let mut total = 0u64;
    write_atomically_with(path, |w| {
        let mut put = |bytes: &[u8]| w.write_all(bytes);
        put(bytemuck::bytes_of(&header))?;
        put(bytemuck::cast_slice(&entries))?;
        put(text.as_bytes())?;
        let mut next = table_end;
        for (s, e) in sections.iter().zip(&entries) {
            put(&[0u8; ALIGN as usize][..(e.offset - next) as usize])?;
            put(s.bytes)?;
            next = e.offset + s.bytes.len() as u64;
        }
        total = next;
        Ok(())
    })?;
    Ok(total)
}

/// A section's checksum: the XXH3-64 of the little-endian XXH3-64s of its [`CHUNK`]-byte
/// chunks (so that chunks can be read and checked in parallel).
fn checksum(bytes: &[u8]) -> u64 {
    let hashes: Vec<u64> = bytes.par_chunks(CHUNK).map(xxh3_64).collect();
    combine(&hashes)
}

fn combine(chunk_hashes: &[u64]) -> u64 {
    let bytes: Vec<u8> = chunk_hashes.iter().flat_map(|h| h.to_le_bytes()).collect();
    xxh3_64(&bytes)
}

fn version_bytes(v: &str) -> [u8; 16] {
    let mut b = [0u8; 16];
    let n = v.len().min(16);
    b[..n].copy_from_slice(&v.as_bytes()[..n]);
    b
}

fn header_checksum(header: &Header, entries: &[Entry], text: &[u8]) -> u64 {
    let mut h = Xxh3::new();
    let mut zeroed = *header;
    zeroed.checksum = 0;
    h.update(bytemuck::bytes_of(&zeroed));
    h.update(bytemuck::cast_slice(entries));
    h.update(text);
    h.digest()
}

/// What [`read`] loaded.
pub struct Loaded {
    /// `None` when the file was prepared for an estimator without photon maps (`path`).
    pub maps: Option<PhotonMaps>,
    pub cache: Option<IrradianceCache>,
    /// The file's size.
    pub bytes: u64,
}

/// The file's header, table and text, checked against the file's length and `scene`.
struct Opened {
    file: File,
    path: PathBuf,
    entries: Vec<Entry>,
}

/// Opens `path` and checks, in this order, that it is a maps file, of this format version,
/// by this version of beamrad, whole (not truncated), with an intact header, made for this
/// scene and these settings: the first failure is the error.
fn open(path: &Path, scene: &Scene) -> Result<Opened, MapsFileError> {
    let io = |source| MapsFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let corrupt = |what: String| MapsFileError::Corrupt {
        path: path.to_path_buf(),
        what,
    };
    let mut file = File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    let mut header = Header::zeroed();
    let got = read_up_to(&mut file, bytemuck::bytes_of_mut(&mut header)).map_err(io)?;
    if got < 8 || header.magic != MAGIC {
        return Err(MapsFileError::NotMapsFile {
            path: path.to_path_buf(),
        });
    }
    if got < std::mem::size_of::<Header>() {
        return Err(MapsFileError::Truncated {
            path: path.to_path_buf(),
            len,
            needed: std::mem::size_of::<Header>() as u64,
        });
    }
    if header.format_version != FORMAT_VERSION {
        return Err(MapsFileError::Version {
            path: path.to_path_buf(),
            found: header.format_version,
        });
    }
    if header.beamrad_version != version_bytes(env!("CARGO_PKG_VERSION")) {
        let v = &header.beamrad_version;
        let end = v.iter().position(|&b| b == 0).unwrap_or(v.len());
        return Err(MapsFileError::Build {
            path: path.to_path_buf(),
            found: String::from_utf8_lossy(&v[..end]).into_owned(),
        });
    }
    if header.sections > MAX_SECTIONS || header.text_len > MAX_TEXT {
        return Err(corrupt("its header's section count or text length".into()));
    }
    let table_len = header.sections as u64 * std::mem::size_of::<Entry>() as u64;
    let table_end = std::mem::size_of::<Header>() as u64 + table_len + header.text_len;
    if len < table_end {
        return Err(MapsFileError::Truncated {
            path: path.to_path_buf(),
            len,
            needed: table_end,
        });
    }
    let mut entries = vec![Entry::zeroed(); header.sections as usize];
    file.read_exact(bytemuck::cast_slice_mut(&mut entries))
        .map_err(io)?;
    let mut text = vec![0u8; header.text_len as usize];
    file.read_exact(&mut text).map_err(io)?;
    if header_checksum(&header, &entries, &text) != header.checksum {
        return Err(corrupt("its header fails its checksum".into()));
    }
    let needed = entries
        .iter()
        .map(|e| {
            e.count
                .checked_mul(e.elem_size as u64)
                .and_then(|b| b.checked_add(e.offset))
                .unwrap_or(u64::MAX)
        })
        .max()
        .unwrap_or(0)
        .max(table_end);
    if len < needed {
        return Err(MapsFileError::Truncated {
            path: path.to_path_buf(),
            len,
            needed,
        });
    }
    let text = String::from_utf8_lossy(&text).into_owned();
    let (settings, made_from) = text.split_once('\0').unwrap_or((&text, ""));
    if header.scene_hash != scene_hash(scene) {
        return Err(MapsFileError::OtherScene {
            path: path.to_path_buf(),
            made_from: made_from.into(),
        });
    }
    if header.settings_hash != settings_hash(scene) {
        return Err(MapsFileError::OtherSettings {
            path: path.to_path_buf(),
            differences: differences(settings, &fingerprint::settings_text(scene), "this render"),
        });
    }
    if entries.iter().any(|e| e.offset < table_end) {
        return Err(corrupt("a section overlaps the header".into()));
    }
    Ok(Opened {
        file,
        path: path.to_path_buf(),
        entries,
    })
}

/// `read_exact` that reports how much it got instead of failing at the end of the file.
fn read_up_to(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match file.read(&mut buf[got..])? {
            0 => break,
            n => got += n,
        }
    }
    Ok(got)
}

impl Opened {
    fn corrupt(&self, what: String) -> MapsFileError {
        MapsFileError::Corrupt {
            path: self.path.clone(),
            what,
        }
    }

    fn has(&self, id: u32) -> bool {
        self.entries.iter().any(|e| e.id == id)
    }

    /// Section `id` as an array of `T`, read into its final memory and checked against its
    /// checksum on the way.
    fn section<T: Pod>(&mut self, id: u32) -> Result<Vec<T>, MapsFileError> {
        let name = section_name(id);
        let e = *self
            .entries
            .iter()
            .find(|e| e.id == id)
            .ok_or_else(|| self.corrupt(format!("{name} are missing")))?;
        if e.elem_size as usize != std::mem::size_of::<T>() {
            return Err(self.corrupt(format!(
                "{name} have {}-byte elements, not {}",
                e.elem_size,
                std::mem::size_of::<T>()
            )));
        }
        let what = "an array of the maps file";
        let mut items: Vec<T> =
            bytemuck::allocation::try_zeroed_vec(e.count as usize).map_err(|_| {
                MapsFileError::OutOfMemory {
                    path: self.path.clone(),
                    source: AllocError {
                        what,
                        bytes: e.count.saturating_mul(e.elem_size as u64),
                    },
                }
            })?;
        let io = |source| MapsFileError::Io {
            path: self.path.clone(),
            source,
        };
        let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut items);
        let file = &self.file;
        let hashes = bytes
            .par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(i, chunk)| {
                use std::os::unix::fs::FileExt as _;
                file.read_exact_at(chunk, e.offset + (i * CHUNK) as u64)?;
                Ok(xxh3_64(chunk))
            })
            .collect::<std::io::Result<Vec<u64>>>()
            .map_err(io)?;
        if combine(&hashes) != e.checksum {
            return Err(self.corrupt(format!("{name} fail their checksum")));
        }
        Ok(items)
    }

    fn map(&mut self, ids: MapIds, paths_emitted: u64) -> Result<PhotonMap, MapsFileError> {
        let b = ids.base;
        let nodes: Vec<Node> = self.section(b)?;
        let points: Vec<Vec3> = self.section(b + 1)?;
        let order: Vec<u32> = self.section(b + 2)?;
        let directions: Vec<Vec3> = self.section(b + 3)?;
        let powers: Vec<Rgb> = self.section(b + 4)?;
        let depths: Vec<u8> = self.section(b + 5)?;
        let media: Vec<u16> = self.section(b + 6)?;
        let caustic: Vec<u8> = self.section(b + 7)?;
        let n = nodes.len();
        let tree = KdTree::from_parts(nodes, points, order)
            .map_err(|e| self.corrupt(format!("the {} photons: {e}", ids.name)))?;
        if [directions.len(), powers.len(), depths.len(), media.len()] != [n; 4]
            || !(caustic.is_empty() || caustic.len() == n)
            || caustic.iter().any(|&c| c > 1)
        {
            return Err(self.corrupt(format!(
                "the {} photons' arrays have different lengths",
                ids.name
            )));
        }
        Ok(PhotonMap {
            tree,
            directions,
            powers,
            depths,
            media,
            caustic: caustic.into_iter().map(|c| c == 1).collect(),
            paths_emitted,
        })
    }
}

/// Loads the prepared data of `scene` from `path` (see the module doc for what is checked),
/// rebuilding what the file does not hold; `device` builds the Embree BVH when the scene's
/// backend is Embree.
pub fn read(path: &Path, scene: &Scene, device: &Device) -> Result<Loaded, MapsFileError> {
    let mut f = open(path, scene)?;
    let meta: Vec<Meta> = f.section(Id::Meta as u32)?;
    let [meta] = meta[..] else {
        return Err(f.corrupt("the metadata is not one record".into()));
    };
    let maps = if meta.flags & HAS_MAPS != 0 {
        let volume = f.map(VOLUME, meta.volume_paths)?;
        let surface = f.map(SURFACE, meta.surface_paths)?;
        let discs = if meta.flags & HAS_DISCS != 0 {
            let radii: Vec<f32> = f.section(Id::Radii as u32)?;
            if radii.len() != volume.len() || radii.iter().any(|r| !(r.is_finite() && *r >= 0.0)) {
                return Err(f.corrupt("the photon radii do not fit the volume photons".into()));
            }
            Some(load_discs(
                &mut f,
                &meta,
                &volume,
                radii,
                scene.integrator.backend,
                device,
            )?)
        } else {
            None
        };
        Some(PhotonMaps::complete(scene, volume, surface, discs))
    } else {
        None
    };
    let cache = if meta.flags & HAS_CACHE != 0 {
        let records: Vec<Record> = f.section(Id::CacheRecords as u32)?;
        Some(IrradianceCache::from_parts(meta.cache_a, records).map_err(|e| f.corrupt(e))?)
    } else {
        None
    };
    if f.has(Id::BbhWide as u32) != (meta.flags & HAS_BBH != 0) {
        return Err(f.corrupt("the metadata and the sections disagree".into()));
    }
    let bytes = f.file.metadata().map_or(0, |m| m.len());
    Ok(Loaded { maps, cache, bytes })
}

fn load_discs(
    f: &mut Opened,
    meta: &Meta,
    volume: &PhotonMap,
    radii: Vec<f32>,
    backend: Backend,
    device: &Device,
) -> Result<PhotonDiscs, MapsFileError> {
    let bbh = if meta.flags & HAS_BBH != 0 {
        let wide: Vec<Wide> = f.section(Id::BbhWide as u32)?;
        let quads: Vec<LeafQuad> = f.section(Id::BbhQuads as u32)?;
        let root: Vec<Wide> = f.section(Id::BbhRoot as u32)?;
        let [root] = root[..] else {
            return Err(f.corrupt("the disc hierarchy's root is not one node".into()));
        };
        Some(
            Bbh::from_parts(wide, quads, root, meta.bbh_extent, volume.len())
                .map_err(|e| f.corrupt(e))?,
        )
    } else {
        None
    };
    let path = f.path.clone();
    PhotonDiscs::with_index(volume, radii, bbh, backend, device).map_err(|e| match e {
        PhotonError::Embree(source) => MapsFileError::Embree { path, source },
        PhotonError::OutOfMemory(source) => MapsFileError::OutOfMemory { path, source },
        PhotonError::Cancelled => MapsFileError::Corrupt {
            path,
            what: "cancelled".into(),
        },
    })
}
