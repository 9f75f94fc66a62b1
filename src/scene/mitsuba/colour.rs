//! What a material's colour is once read: a constant or a texture of the reader's list, and
//! what a `<texture>` becomes. Data only, below the reader (`plugin.rs`) that keeps the list
//! and the readers (`texture.rs`) that fill it.

use glam::DVec3;

/// What a `<texture>` becomes.
#[derive(Clone, Debug, PartialEq)]
pub(super) enum TextureSpec {
    Bitmap {
        file: String,
        filter: &'static str,
        wrap: &'static str,
        raw: bool,
        to_uv: [f64; 6],
    },
    Checkerboard {
        color0: DVec3,
        color1: DVec3,
        to_uv: [f64; 6],
    },
}

/// A material's colour: a constant, or the texture of that index in the reader's list.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Colour {
    Rgb(DVec3),
    Texture(usize),
}
