//! Embedded rasters: PNG encoding (the `image` crate, best compression, adaptive filter),
//! integer box-filter reduction of large rasters, and base64 (RFC 4648, standard alphabet,
//! padded) for `data:` URIs.
//!
//! The encoder is deterministic: the same pixels give the same bytes.

use image::ExtendedColorType;
use image::ImageEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};

use crate::ReportError;

/// Encodes 8-bit pixels (`channels` 1 = grey, 3 = RGB, 4 = RGBA) as PNG.
pub fn encode_png(
    pixels: &[u8],
    cols: usize,
    rows: usize,
    channels: u8,
) -> Result<Vec<u8>, ReportError> {
    let color = match channels {
        1 => ExtendedColorType::L8,
        2 => ExtendedColorType::La8,
        3 => ExtendedColorType::Rgb8,
        4 => ExtendedColorType::Rgba8,
        _ => {
            return Err(ReportError::BadRaster(format!(
                "{channels} channels (1, 3 or 4 needed)"
            )));
        }
    };
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Best, FilterType::Adaptive)
        .write_image(pixels, cols as u32, rows as u32, color)
        .map_err(|e| ReportError::Png(e.to_string()))?;
    Ok(out)
}

/// The smallest integer factor that brings `rows` and `cols` to at most `max_side`.
pub fn reduction_factor(rows: usize, cols: usize, max_side: usize) -> usize {
    rows.max(cols).div_ceil(max_side.max(1)).max(1)
}

/// Box-filters an interleaved 8-bit raster by an integer `factor` (partial blocks at the
/// right and bottom edges average what they hold). Returns `(pixels, rows, cols)`.
pub fn reduce(
    pixels: &[u8],
    rows: usize,
    cols: usize,
    channels: usize,
    factor: usize,
) -> (Vec<u8>, usize, usize) {
    if factor <= 1 {
        return (pixels.to_vec(), rows, cols);
    }
    let (r2, c2) = (rows.div_ceil(factor), cols.div_ceil(factor));
    let mut out = vec![0u8; r2 * c2 * channels];
    for r in 0..r2 {
        for c in 0..c2 {
            for k in 0..channels {
                let (mut sum, mut n) = (0u32, 0u32);
                for rr in r * factor..((r + 1) * factor).min(rows) {
                    for cc in c * factor..((c + 1) * factor).min(cols) {
                        sum += u32::from(pixels[(rr * cols + cc) * channels + k]);
                        n += 1;
                    }
                }
                out[(r * c2 + c) * channels + k] = ((sum + n / 2) / n) as u8;
            }
        }
    }
    (out, r2, c2)
}

/// Base64 with the standard alphabet and `=` padding.
pub fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let v = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(ALPHABET[((v >> (18 - 6 * i)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// A `data:image/png;base64,…` URI.
pub fn data_uri(png: &[u8]) -> String {
    format!("data:image/png;base64,{}", base64(png))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (plain, coded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(plain.as_bytes()), coded, "{plain}");
        }
        assert_eq!(base64(&[0xff, 0xfe, 0x00]), "//4A");
    }

    #[test]
    fn png_round_trips() {
        let px: Vec<u8> = (0..6 * 4).map(|i| (i * 10) as u8).collect();
        let png = encode_png(&px, 6, 4, 1).unwrap();
        let back = image::load_from_memory(&png).unwrap().to_luma8();
        assert_eq!(back.dimensions(), (6, 4));
        assert_eq!(back.into_raw(), px);
        assert!(encode_png(&px, 6, 4, 5).is_err());
    }

    #[test]
    fn box_reduction_averages_blocks() {
        // 3 × 5 grey, factor 2 → 2 × 3; the edge blocks average what they hold.
        let px = [0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28];
        let (out, r, c) = reduce(&px, 3, 5, 1, 2);
        assert_eq!((r, c), (2, 3));
        assert_eq!(out, vec![6, 10, 13, 21, 25, 28]);
        assert_eq!(reduction_factor(500, 500, 800), 1);
        assert_eq!(reduction_factor(2000, 900, 800), 3);
    }
}
