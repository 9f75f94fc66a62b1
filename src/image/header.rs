//! Where an image's pixels lie in the full image they are part of, and the text stored with
//! them: OpenEXR's data window inside its display window, and string attributes. A tile of a
//! render is an image whose data window is the tile's crop of the full frame.

use super::Crop;

/// The windows and string attributes of an image file. A whole image has its data window at
/// the origin and the same size as its display window.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ImageHeader {
    /// Column of the first pixel in the full image (OpenEXR's data window; negative in some
    /// foreign files).
    pub x: i32,
    /// Row of the first pixel in the full image.
    pub y: i32,
    /// Width of the pixels stored.
    pub width: u32,
    /// Height of the pixels stored.
    pub height: u32,
    /// Origin of the full image (OpenEXR's display window); beamrad writes 0.
    pub full_x: i32,
    /// Origin row of the full image; beamrad writes 0.
    pub full_y: i32,
    /// Width of the full image.
    pub full_width: u32,
    /// Height of the full image.
    pub full_height: u32,
    /// String attributes as (name, value), e.g. `("beamrad:render_id", "…")`.
    pub attributes: Vec<(String, String)>,
}

impl ImageHeader {
    /// The header of the pixels `window` of a `full_width` x `full_height` image, without
    /// attributes.
    pub fn of_window(window: Crop, full_width: u32, full_height: u32) -> ImageHeader {
        // A crop's corners are below 2^31 for any image OpenImageIO can write (its sizes are
        // `int`), so the casts only saturate on windows that fail `crop()` anyway.
        ImageHeader {
            x: i32::try_from(window.x0).unwrap_or(i32::MAX),
            y: i32::try_from(window.y0).unwrap_or(i32::MAX),
            width: window.width(),
            height: window.height(),
            full_x: 0,
            full_y: 0,
            full_width,
            full_height,
            attributes: Vec::new(),
        }
    }

    /// The data window as a crop of the full image, when the display window is at the origin
    /// and holds the data window; `None` for any other layout (which beamrad never writes).
    pub fn crop(&self) -> Option<Crop> {
        if self.full_x != 0 || self.full_y != 0 {
            return None;
        }
        let x0 = u32::try_from(self.x).ok()?;
        let y0 = u32::try_from(self.y).ok()?;
        let crop = Crop {
            x0,
            y0,
            x1: x0.checked_add(self.width)?,
            y1: y0.checked_add(self.height)?,
        };
        crop.fits(self.full_width, self.full_height).then_some(crop)
    }

    /// The value of the string attribute `name`.
    pub fn attribute(&self, name: &str) -> Option<&str> {
        self.attributes
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_is_the_data_window_only_inside_a_display_window_at_the_origin() {
        let c = Crop {
            x0: 3,
            y0: 4,
            x1: 10,
            y1: 6,
        };
        let mut h = ImageHeader::of_window(c, 10, 8);
        assert_eq!(h.crop(), Some(c));
        h.full_x = -1;
        assert_eq!(h.crop(), None);
        h.full_x = 0;
        h.x = -2;
        assert_eq!(h.crop(), None);
        h.x = 4;
        assert_eq!(h.crop(), None, "reaches past the full width");
    }
}
