//! Census transform and the Hamming matching cost of a rectified pair.
//!
//! # Problem
//!
//! A per-pixel, per-disparity matching cost for dense stereo that is robust to the gain,
//! offset and vignetting differences between two cameras and to the non-Lambertian lunar
//! regolith.
//!
//! # Method
//!
//! Zabih & Woodfill 1994, "Non-parametric local transforms for computing visual
//! correspondence" (ECCV): each pixel gets a bit string, one bit per neighbour of a 9 × 7
//! window, set when the neighbour is darker than the centre ([`census_9x7`]; 62 bits in a
//! `u64`, borders replicated). The cost of disparity `d` at left pixel `(x, y)` is the Hamming
//! distance between the left string at `x` and the right string at `x − d`
//! ([`hamming_costs`]); Hirschmüller & Scharstein 2009 (PAMI 31(9), "Evaluation of stereo
//! matching costs on images with radiometric differences") found census the best single
//! cost for SGM. [`crate::sgm`] computes the costs of a pixel on the fly from a
//! right-census row stored reversed ([`reversed_rows`]), so the `d`-th cost reads the
//! `d`-th element of a contiguous slice and the loop vectorises.
//!
//! # Conventions and failure modes
//!
//! Disparity `d = x_left − x_right ≥ 0` in pixels. Disparities whose right pixel falls off
//! the image (`d > x`) get [`CENSUS_MAX_COST`]. The caller checks sizes.

use rayon::prelude::*;

use crate::image::GrayU8;

/// Census window width (pixels).
pub const CENSUS_W: usize = 9;
/// Census window height (pixels).
pub const CENSUS_H: usize = 7;
/// Number of bits in a census string (the window less its centre), also the largest cost.
pub const CENSUS_MAX_COST: u8 = (CENSUS_W * CENSUS_H - 1) as u8;

/// A kernel run by [`with_simd`]: its `run` must be `#[inline(always)]` (and so must what
/// it calls) to be compiled for the instruction set chosen at run time.
pub(crate) trait Kernel {
    /// The result.
    type Output;
    /// Runs the kernel.
    fn run(self) -> Self::Output;
}

/// Runs a kernel with the best instruction set of this CPU enabled (AVX2 where present,
/// through `pulp`'s safe dispatch), so its loops are vectorised for it.
#[inline(always)]
pub(crate) fn with_simd<K: Kernel>(k: K) -> K::Output {
    struct Op<K>(K);
    impl<K: Kernel> pulp::WithSimd for Op<K> {
        type Output = K::Output;
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, _simd: S) -> K::Output {
            self.0.run()
        }
    }
    pulp::Arch::new().dispatch(Op(k))
}

struct CensusRow<'a> {
    pad: &'a [u8],
    pw: usize,
    y: usize,
    bits: &'a mut [u64],
}

impl Kernel for CensusRow<'_> {
    type Output = ();
    #[inline(always)]
    fn run(self) {
        census_row(self.pad, self.pw, self.y, self.bits.len(), self.bits);
    }
}

#[inline(always)]
fn census_row(pad: &[u8], pw: usize, y: usize, w: usize, bits: &mut [u64]) {
    let (rx, ry) = (CENSUS_W / 2, CENSUS_H / 2);
    let centre = &pad[(y + ry) * pw + rx..(y + ry) * pw + rx + w];
    for dy in 0..CENSUS_H {
        for dx in 0..CENSUS_W {
            if dy == ry && dx == rx {
                continue;
            }
            let nb = &pad[(y + dy) * pw + dx..(y + dy) * pw + dx + w];
            for ((b, &n), &c) in bits.iter_mut().zip(nb).zip(centre) {
                *b = (*b << 1) | u64::from(n < c);
            }
        }
    }
}

/// The 9 × 7 census transform of an image, row-major, one `u64` per pixel.
pub fn census_9x7(img: &GrayU8) -> Vec<u64> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let (rx, ry) = (CENSUS_W / 2, CENSUS_H / 2);
    let pw = w + 2 * rx;
    // Replicated-border padded copy, so every window access is in bounds.
    let mut pad = vec![0u8; pw * (h + 2 * ry)];
    for (py, prow) in pad.chunks_exact_mut(pw).enumerate() {
        let y = py.saturating_sub(ry).min(h - 1);
        let row = img.row(y as u32);
        for (px, v) in prow.iter_mut().enumerate() {
            *v = row[px.saturating_sub(rx).min(w - 1)];
        }
    }
    let mut out = vec![0u64; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, bits)| {
        with_simd(CensusRow {
            pad: &pad,
            pw,
            y,
            bits,
        })
    });
    out
}

/// `d_max` rounded up to a multiple of 16: the disparity stride of the SGM buffers.
pub fn padded_disparities(d_max: usize) -> usize {
    d_max.div_ceil(16) * 16
}

/// Each row of a `width`-wide census image reversed and followed by `pad` zeros: row `y`
/// of the result has `width + pad` entries, entry `i < width` is pixel `width − 1 − i`.
pub fn reversed_rows(census: &[u64], width: usize, pad: usize) -> Vec<u64> {
    let mut out = vec![0u64; census.len() / width * (width + pad)];
    for (o, r) in out
        .chunks_exact_mut(width + pad)
        .zip(census.chunks_exact(width))
    {
        for (a, b) in o[..width].iter_mut().zip(r.iter().rev()) {
            *a = *b;
        }
    }
    out
}

/// The costs `out[d]`, `d < out.len()`, of left pixel `x` with census `l`, given its
/// right-census row reversed (`rrev`, from [`reversed_rows`], at least
/// `width + out.len()` long): Hamming distances for `d < valid`, [`CENSUS_MAX_COST`] beyond
/// (`valid ≤ x + 1` keeps the right pixel in the image).
#[inline(always)]
pub fn hamming_costs(l: u64, rrev: &[u64], width: usize, x: usize, valid: usize, out: &mut [u8]) {
    let n = out.len();
    let r = &rrev[width - 1 - x..width - 1 - x + n];
    for (o, &v) in out.iter_mut().zip(r) {
        *o = (l ^ v).count_ones() as u8;
    }
    for o in &mut out[valid.min(n)..] {
        *o = CENSUS_MAX_COST;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::Image;

    #[test]
    fn census_bits_and_costs() {
        // A horizontal ramp: every neighbour to the left is darker, to the right brighter.
        let img = Image::from_fn(20, 10, |x, _| (x * 10) as u8).unwrap();
        let c = census_9x7(&img);
        let mid = c[5 * 20 + 10];
        // 4 darker columns × 7 rows set.
        assert_eq!(mid.count_ones(), 28);
        // A shifted copy of a textured image matches at its shift with cost 0.
        let img = Image::from_fn(20, 10, |x, y| {
            ((x * x * 7 + y * 31 + x * y * 3) % 251) as u8
        })
        .unwrap();
        let c = census_9x7(&img);
        let shifted = Image::from_fn(20, 10, |x, y| img.get((x + 3).min(19), y)).unwrap();
        let cr = census_9x7(&shifted);
        let dp = padded_disparities(8);
        assert_eq!(dp, 16);
        let rrev = reversed_rows(&cr, 20, dp);
        let row = &rrev[5 * (20 + dp)..6 * (20 + dp)];
        let mut cost = vec![0u8; dp];
        hamming_costs(c[5 * 20 + 10], row, 20, 10, 8, &mut cost);
        assert_eq!(cost[3], 0);
        assert!(cost[2] > 0 && cost[4] > 0);
        assert_eq!(
            cost[5],
            (c[5 * 20 + 10] ^ cr[5 * 20 + 5]).count_ones() as u8
        );
        // Beyond the valid range (the search range or the image edge): the maximum.
        assert_eq!(cost[12], CENSUS_MAX_COST);
        hamming_costs(c[5 * 20 + 1], row, 20, 1, 2, &mut cost);
        assert_eq!(cost[2], CENSUS_MAX_COST);
        assert_eq!(cost[1], (c[5 * 20 + 1] ^ cr[5 * 20]).count_ones() as u8);
    }
}
