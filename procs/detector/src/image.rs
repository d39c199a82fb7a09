//! A borrowed view of an 8-bit grey image with an explicit row pitch.

use thiserror::Error;

use crate::sobel::Region;

/// An 8-bit grey image borrowed from its owner: `height` rows of `width` pixels, each row
/// starting `stride` bytes after the previous one. Pixel `(x, y)` is `pixels[y·stride + x]`;
/// `(0, 0)` is the centre of the top-left pixel, x to the right, y down.
#[derive(Debug, Clone, Copy)]
pub struct GreyImage<'a> {
    pixels: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

/// Why a byte slice cannot be viewed as a [`GreyImage`].
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ImageError {
    /// The image has no pixels.
    #[error("image is empty: {width}×{height} pixels")]
    Empty {
        /// Width given, in pixels.
        width: usize,
        /// Height given, in pixels.
        height: usize,
    },
    /// The row pitch is shorter than a row.
    #[error("stride of {stride} bytes is shorter than a row of {width} pixels")]
    StrideTooSmall {
        /// Row pitch given, in bytes.
        stride: usize,
        /// Width given, in pixels.
        width: usize,
    },
    /// The buffer does not hold the last row.
    #[error("{width}×{height} image with stride {stride} needs {needed} bytes, buffer has {len}")]
    BufferTooShort {
        /// Width given, in pixels.
        width: usize,
        /// Height given, in pixels.
        height: usize,
        /// Row pitch given, in bytes.
        stride: usize,
        /// Bytes needed: `(height − 1)·stride + width`.
        needed: usize,
        /// Bytes in the buffer.
        len: usize,
    },
}

impl<'a> GreyImage<'a> {
    /// Views `pixels` as a `width`×`height` image whose rows start `stride` bytes apart.
    pub fn new(
        pixels: &'a [u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, ImageError> {
        if width == 0 || height == 0 {
            return Err(ImageError::Empty { width, height });
        }
        if stride < width {
            return Err(ImageError::StrideTooSmall { stride, width });
        }
        let needed = (height - 1)
            .checked_mul(stride)
            .and_then(|n| n.checked_add(width))
            .unwrap_or(usize::MAX);
        if pixels.len() < needed {
            return Err(ImageError::BufferTooShort {
                width,
                height,
                stride,
                needed,
                len: pixels.len(),
            });
        }
        Ok(Self {
            pixels,
            width,
            height,
            stride,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Row pitch in bytes.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// The pixels of `region`, which must lie inside the image, as an image of their own
    /// (no copy: the same rows, with the same pitch).
    pub(crate) fn crop(&self, region: Region) -> GreyImage<'a> {
        let start = region.y0 * self.stride + region.x0;
        GreyImage {
            pixels: &self.pixels[start..],
            width: region.width,
            height: region.height,
            stride: self.stride,
        }
    }

    /// Row `y` (its `width` pixels). `y` must be below the height.
    pub(crate) fn row(&self, y: usize) -> &'a [u8] {
        &self.pixels[y * self.stride..y * self.stride + self.width]
    }

    /// Whether the four neighbours of `(x, y)` are all inside the image, so that
    /// [`Self::bilinear_inside`] interpolates there.
    pub(crate) fn interpolable(&self, x: f32, y: f32) -> bool {
        // Written to also refuse NaN.
        if !(x >= 0.0 && y >= 0.0) {
            return false;
        }
        let (x0, y0) = (x as usize, y as usize);
        x0 + 1 < self.width && y0 + 1 < self.height
    }

    /// Intensity at `(x, y)` interpolated bilinearly, for a point whose four neighbours are
    /// inside the image ([`Self::interpolable`]; out-of-range points are clamped to the
    /// border, never read outside the buffer).
    pub(crate) fn bilinear_inside(&self, x: f32, y: f32) -> f32 {
        let x0 = (x.max(0.0) as usize).min(self.width.saturating_sub(2));
        let y0 = (y.max(0.0) as usize).min(self.height.saturating_sub(2));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let i = y0 * self.stride + x0;
        let p = self.pixels;
        let top = f32::from(p[i]) + fx * (f32::from(p[i + 1]) - f32::from(p[i]));
        let j = i + self.stride;
        let bottom = f32::from(p[j]) + fx * (f32::from(p[j + 1]) - f32::from(p[j]));
        top + fy * (bottom - top)
    }
}

/// Writes into `out` the image made of every `step`-th row and column of `image`, starting
/// with the first (the rows and columns "of odd place" of section IV-C, counted from one;
/// applied L times with step 2 it equals one pass with step 2^L). Returns its width and
/// height; pixel `(i, j)` of the result is pixel `(step·i, step·j)` of `image`.
pub(crate) fn subsample(image: &GreyImage<'_>, step: usize, out: &mut [u8]) -> (usize, usize) {
    let width = image.width().div_ceil(step);
    let height = image.height().div_ceil(step);
    for (j, out_row) in out.chunks_exact_mut(width).take(height).enumerate() {
        let row = image.row(j * step);
        for (o, &p) in out_row.iter_mut().zip(row.iter().step_by(step)) {
            *o = p;
        }
    }
    (width, height)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_crop_sees_the_pixels_of_its_region_with_the_images_pitch() {
        let (w, h, stride) = (7usize, 5usize, 9usize);
        let pixels: Vec<u8> = (0..h * stride).map(|i| i as u8).collect();
        let image = GreyImage::new(&pixels, w, h, stride).unwrap();
        let region = Region {
            x0: 2,
            y0: 1,
            width: 4,
            height: 3,
        };
        let sut = image.crop(region);
        assert_eq!((sut.width(), sut.height(), sut.stride()), (4, 3, stride));
        for y in 0..3 {
            assert_eq!(sut.row(y), &image.row(y + 1)[2..6]);
        }
    }

    #[test]
    fn buffer_shorter_than_last_row_is_refused() {
        let pixels = [0u8; 10];
        let sut = GreyImage::new(&pixels, 4, 3, 4);
        assert_eq!(
            sut.unwrap_err(),
            ImageError::BufferTooShort {
                width: 4,
                height: 3,
                stride: 4,
                needed: 12,
                len: 10
            }
        );
        assert!(GreyImage::new(&pixels, 4, 3, 3).is_err());
        assert!(GreyImage::new(&pixels, 0, 3, 3).is_err());
        // The last row needs only `width` bytes, not a whole stride.
        assert!(GreyImage::new(&pixels, 2, 3, 4).is_ok());
    }

    #[test]
    fn bilinear_reproduces_a_linear_ramp_exactly() {
        // I(x, y) = 3x + 5y is reproduced exactly by bilinear interpolation.
        let (w, h) = (6, 5);
        let pixels: Vec<u8> = (0..w * h)
            .map(|i| (3 * (i % w) + 5 * (i / w)) as u8)
            .collect();
        let sut = GreyImage::new(&pixels, w, h, w).unwrap();
        assert!(sut.interpolable(2.25, 1.5));
        let v = sut.bilinear_inside(2.25, 1.5);
        assert!((v - (3.0 * 2.25 + 5.0 * 1.5)).abs() < 1e-5);
        assert!(!sut.interpolable(5.0, 1.0));
        assert!(!sut.interpolable(-0.1, 1.0));
        assert!(!sut.interpolable(f32::NAN, 1.0));
    }

    #[test]
    fn subsample_keeps_even_indices() {
        let (w, h) = (5, 3);
        let pixels: Vec<u8> = (0..(w * h) as u8).collect();
        let image = GreyImage::new(&pixels, w, h, w).unwrap();
        let mut out = [0u8; 6];
        let (sw, sh) = subsample(&image, 2, &mut out);
        assert_eq!((sw, sh), (3, 2));
        assert_eq!(out, [0, 2, 4, 10, 12, 14]);
    }
}
