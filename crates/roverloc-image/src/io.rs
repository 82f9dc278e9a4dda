//! Reading and writing grey images: PNG (8/16-bit), TIFF (8/16-bit, 32-bit float) and JPEG.
//!
//! Reading goes through the `image` crate's decoders (format from the file's magic bytes, not
//! its extension); colour images are converted to luma (ITU-R BT.709 weights, as `image` does),
//! and every format becomes a [`GrayF32`] in `[0, 1]` of full scale together with the
//! [`BitDepth`] it had, so that a caller can write results back at the same depth.
//! Writing encodes PNG at 8 or 16 bits through a temporary file in the same directory that is
//! renamed over the target, so a failed write never leaves a half-written image.
//!
//! Failure modes: [`ImageError::Io`] (missing file, permissions), [`ImageError::Codec`]
//! (unknown format, corrupt data, unsupported colour type), [`ImageError::Empty`] (a 0 × 0
//! image) — each naming the file.

use std::io::Write;
use std::path::Path;

use image::{DynamicImage, ImageEncoder, ImageReader};

use crate::image::{GrayF32, GrayU8, GrayU16, Image, ImageError};

/// Sample depth of an image file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BitDepth {
    /// 8-bit integers.
    U8,
    /// 16-bit integers.
    U16,
    /// 32-bit floats (TIFF).
    F32,
}

/// Reads a grey image (colour is converted to luma) as `f32` in `[0, 1]` of full scale, with
/// the file's bit depth. Float TIFFs are returned as stored.
///
/// # Errors
/// See the module docs.
pub fn read_gray(path: impl AsRef<Path>) -> Result<(GrayF32, BitDepth), ImageError> {
    let path = path.as_ref();
    let codec = |what: String| ImageError::Codec {
        path: path.to_path_buf(),
        what,
    };
    let reader = ImageReader::open(path)
        .map_err(|source| ImageError::Io {
            path: path.to_path_buf(),
            source,
        })?
        .with_guessed_format()
        .map_err(|source| ImageError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    if reader.format().is_none() {
        return Err(codec("unknown image format".into()));
    }
    let img = reader.decode().map_err(|e| codec(e.to_string()))?;
    let (w, h) = (img.width(), img.height());
    let out = match img {
        DynamicImage::ImageLuma8(b) => {
            (Image::from_vec(w, h, b.into_raw())?.to_f32(), BitDepth::U8)
        }
        DynamicImage::ImageLuma16(b) => {
            (Image::from_vec(w, h, b.into_raw())?.to_f32(), BitDepth::U16)
        }
        DynamicImage::ImageRgb8(_) | DynamicImage::ImageRgba8(_) | DynamicImage::ImageLumaA8(_) => {
            (
                Image::from_vec(w, h, img.to_luma8().into_raw())?.to_f32(),
                BitDepth::U8,
            )
        }
        DynamicImage::ImageRgb16(_)
        | DynamicImage::ImageRgba16(_)
        | DynamicImage::ImageLumaA16(_) => (
            Image::from_vec(w, h, img.to_luma16().into_raw())?.to_f32(),
            BitDepth::U16,
        ),
        DynamicImage::ImageRgb32F(_) | DynamicImage::ImageRgba32F(_) => {
            let rgb = img.to_rgb32f();
            let data = rgb
                .pixels()
                .map(|p| 0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2])
                .collect();
            (Image::from_vec(w, h, data)?, BitDepth::F32)
        }
        other => {
            return Err(codec(format!(
                "unsupported colour type {:?}",
                other.color()
            )));
        }
    };
    if w == 0 || h == 0 {
        return Err(ImageError::Empty {
            width: w,
            height: h,
        });
    }
    Ok(out)
}

/// Writes an 8-bit grey PNG atomically (temporary file, then rename).
///
/// # Errors
/// [`ImageError::Io`], [`ImageError::Codec`].
pub fn write_png_u8(path: impl AsRef<Path>, img: &GrayU8) -> Result<(), ImageError> {
    write_png(
        path.as_ref(),
        img.width(),
        img.height(),
        img.data(),
        image::ExtendedColorType::L8,
    )
}

/// Writes a 16-bit grey PNG atomically (the encoder takes native-endian samples and stores
/// them big-endian, as PNG wants).
///
/// # Errors
/// [`ImageError::Io`], [`ImageError::Codec`].
pub fn write_png_u16(path: impl AsRef<Path>, img: &GrayU16) -> Result<(), ImageError> {
    let bytes: Vec<u8> = img.data().iter().flat_map(|v| v.to_ne_bytes()).collect();
    write_png(
        path.as_ref(),
        img.width(),
        img.height(),
        &bytes,
        image::ExtendedColorType::L16,
    )
}

/// Writes an 8-bit RGB PNG atomically (`rgb` holds `3 · width · height` bytes).
///
/// # Errors
/// [`ImageError::BufferSize`], [`ImageError::Io`], [`ImageError::Codec`].
pub fn write_png_rgb8(
    path: impl AsRef<Path>,
    width: u32,
    height: u32,
    rgb: &[u8],
) -> Result<(), ImageError> {
    if rgb.len() != 3 * width as usize * height as usize {
        return Err(ImageError::BufferSize {
            width,
            height,
            got: rgb.len(),
        });
    }
    write_png(
        path.as_ref(),
        width,
        height,
        rgb,
        image::ExtendedColorType::Rgb8,
    )
}

fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    bytes: &[u8],
    color: image::ExtendedColorType,
) -> Result<(), ImageError> {
    let mut buf = Vec::new();
    image::codecs::png::PngEncoder::new(&mut buf)
        .write_image(bytes, width, height, color)
        .map_err(|e| ImageError::Codec {
            path: path.to_path_buf(),
            what: e.to_string(),
        })?;
    write_bytes_atomic(path, &buf)
}

/// Writes `buf` to `path` through a temporary file in the same directory and a rename.
pub(crate) fn write_bytes_atomic(path: &Path, buf: &[u8]) -> Result<(), ImageError> {
    let io = |source| ImageError::Io {
        path: path.to_path_buf(),
        source,
    };
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path.file_name().ok_or_else(|| ImageError::Codec {
        path: path.to_path_buf(),
        what: "not a file path".into(),
    })?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = std::fs::File::create(&tmp)
        .and_then(|mut f| f.write_all(buf).and_then(|()| f.sync_all()))
        .and_then(|()| std::fs::rename(&tmp, path));
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(e));
    }
    Ok(())
}

/// 8-bit image of a float image scaled by `(v − lo) / (hi − lo)` to full range (for viewing
/// gradients, disparities and the like); a constant image becomes black.
pub fn to_u8_stretched(img: &GrayF32) -> GrayU8 {
    let Some((lo, hi)) = img.min_max() else {
        return img.map(|_| 0);
    };
    let s = if hi > lo { 1.0 / (hi - lo) } else { 0.0 };
    img.map(|v| {
        if v.is_finite() {
            ((v - lo) * s * 255.0).round().clamp(0.0, 255.0) as u8
        } else {
            0
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("roverloc-image-io-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join(name)
    }

    #[test]
    fn png_round_trips_at_8_and_16_bits() {
        let a = GrayU8::from_fn(7, 5, |x, y| (x * 30 + y) as u8).unwrap();
        let p = tmp("a.png");
        write_png_u8(&p, &a).unwrap();
        let (f, d) = read_gray(&p).unwrap();
        assert_eq!(d, BitDepth::U8);
        assert_eq!(f.to_u8(), a);
        let b = GrayU16::from_fn(7, 5, |x, y| (x * 9000 + y * 3) as u16).unwrap();
        let p = tmp("b.png");
        write_png_u16(&p, &b).unwrap();
        let (f, d) = read_gray(&p).unwrap();
        assert_eq!(d, BitDepth::U16);
        assert_eq!(f.to_u16(), b);
    }

    #[test]
    fn bad_files_name_the_file() {
        let p = tmp("missing.png");
        let e = read_gray(&p).unwrap_err();
        assert!(matches!(e, ImageError::Io { .. }));
        assert!(e.to_string().contains("missing.png"));
        let p = tmp("garbage.png");
        std::fs::write(&p, b"this is not an image").unwrap();
        let e = read_gray(&p).unwrap_err();
        assert!(matches!(e, ImageError::Codec { .. }), "{e}");
        assert!(e.to_string().contains("garbage.png"));
        let p = tmp("truncated.png");
        let mut buf = Vec::new();
        image::codecs::png::PngEncoder::new(&mut buf)
            .write_image(&[0u8; 64], 8, 8, image::ExtendedColorType::L8)
            .unwrap();
        std::fs::write(&p, &buf[..buf.len() / 2]).unwrap();
        assert!(matches!(read_gray(&p), Err(ImageError::Codec { .. })));
    }

    #[test]
    fn failed_write_leaves_nothing() {
        let a = GrayU8::filled(3, 3, 7).unwrap();
        let p = tmp("no-such-dir").join("x.png");
        assert!(write_png_u8(&p, &a).is_err());
        assert!(!p.exists());
    }
}
