//! Speckle removal in a disparity map.
//!
//! # Problem
//!
//! Small isolated blobs of wrong disparities (mismatches in textureless or repetitive
//! areas) survive the left–right check of [`crate::sgm`]; they are much smaller than real
//! surfaces.
//!
//! # Method
//!
//! As OpenCV's `filterSpeckles` (Hirschmüller 2008, PAMI 30(2), §3.4 "peak filtering"):
//! segment the valid pixels into 4-connected regions whose neighbouring disparities differ by
//! at most `max_diff`, and invalidate every region of at most `max_size` pixels. One linear
//! pass with an explicit stack.
//!
//! # Conventions and failure modes
//!
//! Non-finite values are "no estimate" and are never part of a region. Returns the number of
//! pixels removed; `max_size == 0` removes nothing.

/// Invalidates (sets to NaN) the speckles of a row-major `width × height` disparity map
/// (module docs); returns the number of pixels removed, whose indices are pushed to `removed`.
pub fn remove_speckles(
    disp: &mut [f32],
    width: usize,
    max_size: usize,
    max_diff: f32,
    removed: &mut Vec<usize>,
) -> usize {
    if max_size == 0 || width == 0 {
        return 0;
    }
    let height = disp.len() / width;
    let mut label = vec![0u32; disp.len()]; // 0: unvisited
    let mut stack = Vec::new();
    let mut region = Vec::new();
    let mut next = 1u32;
    let mut count = 0;
    for start in 0..disp.len() {
        if label[start] != 0 || !disp[start].is_finite() {
            continue;
        }
        label[start] = next;
        stack.push(start);
        region.clear();
        while let Some(p) = stack.pop() {
            region.push(p);
            let (x, y) = (p % width, p / width);
            let d = disp[p];
            let mut visit = |q: usize| {
                if label[q] == 0 && disp[q].is_finite() && (disp[q] - d).abs() <= max_diff {
                    label[q] = next;
                    stack.push(q);
                }
            };
            if x > 0 {
                visit(p - 1);
            }
            if x + 1 < width {
                visit(p + 1);
            }
            if y > 0 {
                visit(p - width);
            }
            if y + 1 < height {
                visit(p + width);
            }
        }
        if region.len() <= max_size {
            for &p in &region {
                disp[p] = f32::NAN;
            }
            count += region.len();
            removed.extend_from_slice(&region);
        }
        next += 1;
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn removes_small_blobs_only() {
        let (w, h) = (12, 8);
        let mut d = vec![5.0f32; w * h];
        // A 2 × 2 blob at disparity 20 and a single outlier.
        for (x, y) in [(3, 3), (4, 3), (3, 4), (4, 4)] {
            d[y * w + x] = 20.0;
        }
        d[6 * w + 9] = 40.0;
        d[0] = f32::NAN;
        let mut removed = Vec::new();
        let n = remove_speckles(&mut d, w, 4, 1.0, &mut removed);
        assert_eq!(n, 5);
        assert_eq!(removed.len(), 5);
        assert!(d[3 * w + 3].is_nan() && d[6 * w + 9].is_nan());
        assert_eq!(d[1], 5.0);
        // The background (90 px) stays.
        assert_eq!(d.iter().filter(|v| **v == 5.0).count(), w * h - 6);
        // Nothing is removed with max_size 0.
        let mut e = vec![1.0f32; 6];
        assert_eq!(remove_speckles(&mut e, 3, 0, 1.0, &mut removed), 0);
    }
}
