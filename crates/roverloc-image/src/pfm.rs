//! PFM (portable float map) disparity files, as Middlebury v3 and the stereo benchmark use.
//!
//! # Format
//!
//! A text header `Pf\n<width> <height>\n<scale>\n` (`Pf` = one channel; a negative scale
//! means little-endian samples, its magnitude is ignored here), then `width · height` `f32`
//! samples, rows **bottom to top**. Non-finite values (`inf`) are "no estimate".
//! [`encode_pfm`] writes little-endian with scale `-1`; [`decode_pfm`] reads both
//! endiannesses. Colour `PF` files are refused.
//!
//! # Failure modes
//!
//! [`ImageError::Codec`] names the file and what is wrong with the header or the length.

use std::path::Path;

use crate::image::{GrayF32, Image, ImageError};
use crate::io::write_bytes_atomic;

/// The PFM bytes of an image (module docs).
pub fn encode_pfm(img: &GrayF32) -> Vec<u8> {
    let (w, h) = img.size();
    let mut out = format!("Pf\n{w} {h}\n-1\n").into_bytes();
    out.reserve(4 * w as usize * h as usize);
    for y in (0..h).rev() {
        for &v in img.row(y) {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// Decodes PFM bytes (module docs); `path` only names the source in errors.
///
/// # Errors
/// [`ImageError::Codec`] for a bad header or a wrong length, [`ImageError::Empty`].
pub fn decode_pfm(bytes: &[u8], path: &Path) -> Result<GrayF32, ImageError> {
    let bad = |what: String| ImageError::Codec {
        path: path.to_path_buf(),
        what,
    };
    // Three whitespace-separated header lines.
    let mut fields = Vec::new();
    let mut pos = 0;
    while fields.len() < 4 {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err(bad("truncated PFM header".into()));
        }
        fields.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
    }
    pos += 1; // the single whitespace byte after the scale
    match fields[0].as_str() {
        "Pf" => {}
        "PF" => return Err(bad("colour PFM (PF); a one-channel Pf map is needed".into())),
        m => return Err(bad(format!("not a PFM file (magic {m:?})"))),
    }
    let dim = |s: &str, name: &str| {
        s.parse::<u32>()
            .map_err(|_| bad(format!("PFM header: {name} {s:?} is not a number")))
    };
    let (w, h) = (dim(&fields[1], "width")?, dim(&fields[2], "height")?);
    let scale: f32 = fields[3]
        .parse()
        .map_err(|_| bad(format!("PFM header: scale {:?} is not a number", fields[3])))?;
    if scale == 0.0 || !scale.is_finite() {
        return Err(bad(format!("PFM header: scale {scale} must be non-zero")));
    }
    let n = w as usize * h as usize;
    let data = bytes.get(pos.min(bytes.len())..).unwrap_or(&[]);
    if data.len() != 4 * n {
        return Err(bad(format!(
            "PFM of {w} × {h} needs {} data bytes, found {}",
            4 * n,
            data.len()
        )));
    }
    let little = scale < 0.0;
    let mut img = Image::filled(w, h, 0f32)?;
    for (k, c) in data.chunks_exact(4).enumerate() {
        let b = [c[0], c[1], c[2], c[3]];
        let v = if little {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        };
        let (x, y) = ((k % w as usize) as u32, h - 1 - (k / w as usize) as u32);
        img.set(x, y, v);
    }
    Ok(img)
}

/// Writes a PFM file atomically (temporary file, then rename).
///
/// # Errors
/// [`ImageError::Io`].
pub fn write_pfm(path: impl AsRef<Path>, img: &GrayF32) -> Result<(), ImageError> {
    write_bytes_atomic(path.as_ref(), &encode_pfm(img))
}

/// Reads a PFM file.
///
/// # Errors
/// [`ImageError::Io`], [`ImageError::Codec`].
pub fn read_pfm(path: impl AsRef<Path>) -> Result<GrayF32, ImageError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| ImageError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    decode_pfm(&bytes, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_bytes_and_round_trip() {
        // 2 × 2: top row [1, inf], bottom row [2.5, -0].
        let img = Image::from_vec(2, 2, vec![1.0, f32::INFINITY, 2.5, -0.0]).unwrap();
        let bytes = encode_pfm(&img);
        let mut golden = b"Pf\n2 2\n-1\n".to_vec();
        for v in [2.5f32, -0.0, 1.0, f32::INFINITY] {
            golden.extend_from_slice(&v.to_le_bytes());
        }
        assert_eq!(bytes, golden);
        let p = Path::new("mem.pfm");
        let back = decode_pfm(&bytes, p).unwrap();
        assert_eq!(back.size(), (2, 2));
        assert_eq!(back.get(0, 0), 1.0);
        assert!(back.get(1, 0).is_infinite());
        assert_eq!(back.get(0, 1), 2.5);
        // Big-endian files read the same.
        let mut be = b"Pf\n2 2\n1.0\n".to_vec();
        for v in [2.5f32, -0.0, 1.0, f32::INFINITY] {
            be.extend_from_slice(&v.to_be_bytes());
        }
        assert_eq!(decode_pfm(&be, p).unwrap().data()[..3], back.data()[..3]);
        // File round trip, atomically written.
        let dir = std::env::temp_dir().join(format!("roverloc-pfm-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("d.pfm");
        write_pfm(&f, &img).unwrap();
        assert_eq!(read_pfm(&f).unwrap().data()[..1], [1.0]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_files_are_named_errors() {
        let p = Path::new("x.pfm");
        let e = decode_pfm(b"P5\n2 2\n255\n", p).unwrap_err().to_string();
        assert!(e.contains("x.pfm") && e.contains("not a PFM"), "{e}");
        let e = decode_pfm(b"Pf\n2 2\n-1\n\0\0", p).unwrap_err().to_string();
        assert!(e.contains("needs 16 data bytes"), "{e}");
        assert!(decode_pfm(b"Pf\n2", p).is_err());
        assert!(decode_pfm(b"PF\n1 1\n-1\n", p).is_err());
        assert!(matches!(
            decode_pfm(b"Pf\n0 3\n-1\n", p),
            Err(ImageError::Empty { .. })
        ));
    }
}
