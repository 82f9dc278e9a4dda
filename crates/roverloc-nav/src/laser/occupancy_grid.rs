//! Multi-resolution log-odds occupancy grids with bilinear map access and its gradient
//! (hector mapping, Kohlbrecher et al. 2011 §IV-A/C; `../shared/docs/ALGORITHMS.md` §4.4).
//!
//! Problem: a map that a scan can be matched against by Gauss–Newton, i.e. a continuous,
//! differentiable occupancy value M(p) ∈ [0, 1] over the plane.
//!
//! Method: each level is a grid of log-odds `l = ln(p / (1 − p))` (0 = unknown). A scan taken
//! from `p_map_laser` updates a level by ray tracing (Bresenham) from the sensor cell to each
//! endpoint: the endpoint cell gets `l_occ`, the cells before it `l_free`, each cell at most
//! once per scan and an endpoint never also freed by another beam of the same scan (hector's
//! mark indices), log-odds clamped to `[l_min, l_max]`. The map value is the occupancy
//! probability at the cell centres, bilinearly interpolated between the four surrounding
//! centres, which gives the gradient in closed form:
//!
//! ```text
//! u = (x − x0)/res − ½,  v = (y − y0)/res − ½,  i = ⌊u⌋, j = ⌊v⌋, a = u − i, b = v − j
//! M   = (1−b)[(1−a)M₀₀ + a M₁₀] + b[(1−a)M₀₁ + a M₁₁]
//! ∂M/∂x = [(1−b)(M₁₀ − M₀₀) + b(M₁₁ − M₀₁)] / res
//! ∂M/∂y = [(1−a)(M₀₁ − M₀₀) + a(M₁₁ − M₁₀)] / res
//! ```
//!
//! Levels: level 0 is the finest; each further level halves the resolution, and every level is
//! updated from the scan by its own ray tracing (as hector does). Grids grow on demand (by
//! whole blocks, keeping the cell alignment), so the map extent need not be known in advance.
//!
//! Conventions: the map frame is the log's planar frame (x, y in metres); `origin` is the
//! lower-left corner of cell (0, 0); cell (i, j) is column i along x, row j along y.
//!
//! Failure modes: points outside the grid read as unknown with a zero gradient (they pull on
//! nothing); non-finite points are ignored by the update; a grid never grows past
//! [`GridOptions::max_cells`] (points beyond are ignored and counted).

/// Options of the map.
#[derive(Debug, Clone, PartialEq)]
pub struct GridOptions {
    /// Cell size of the finest level, m.
    pub resolution: f64,
    /// Number of levels (each halves the resolution).
    pub levels: usize,
    /// Log-odds added to an endpoint cell (hector: p = 0.9).
    pub l_occ: f32,
    /// Log-odds added to a traversed cell (hector: p = 0.4).
    pub l_free: f32,
    /// Lower clamp of the log-odds.
    pub l_min: f32,
    /// Upper clamp of the log-odds.
    pub l_max: f32,
    /// Largest number of cells of one level (memory guard).
    pub max_cells: usize,
}

impl Default for GridOptions {
    fn default() -> Self {
        Self {
            resolution: 0.05,
            levels: 3,
            l_occ: (0.9f32 / 0.1).ln(),
            l_free: (0.4f32 / 0.6).ln(),
            l_min: -5.0,
            l_max: 5.0,
            max_cells: 64 << 20,
        }
    }
}

/// Cells added on each side when a grid grows (a multiple of this block, keeps growth rare).
const GROW_BLOCK: i64 = 64;

/// One log-odds occupancy grid.
#[derive(Debug, Clone)]
pub struct OccupancyGrid {
    resolution: f64,
    origin: [f64; 2],
    width: usize,
    height: usize,
    log_odds: Vec<f32>,
    /// Cached occupancy probability of each cell (0.5 unknown).
    prob: Vec<f32>,
    /// Mark of the last scan that touched a cell: `2k` freed, `2k + 1` occupied by scan k.
    mark: Vec<u32>,
    scan_index: u32,
    /// Points ignored because the grid could not grow to hold them.
    pub ignored_points: usize,
}

impl OccupancyGrid {
    /// An empty (unknown) grid of `width × height` cells with its lower-left corner at `origin`.
    pub fn new(resolution: f64, origin: [f64; 2], width: usize, height: usize) -> Self {
        let n = width * height;
        Self {
            resolution,
            origin,
            width,
            height,
            log_odds: vec![0.0; n],
            prob: vec![0.5; n],
            mark: vec![0; n],
            scan_index: 0,
            ignored_points: 0,
        }
    }

    /// Cell size, m.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// Lower-left corner of cell (0, 0), m.
    pub fn origin(&self) -> [f64; 2] {
        self.origin
    }

    /// Size in cells (width along x, height along y).
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Occupancy probability of cell (i, j) (0.5 unknown, also outside).
    pub fn probability(&self, i: i64, j: i64) -> f32 {
        if i < 0 || j < 0 || i >= self.width as i64 || j >= self.height as i64 {
            0.5
        } else {
            self.prob[j as usize * self.width + i as usize]
        }
    }

    /// Log-odds of cell (i, j) (0 unknown, also outside).
    pub fn log_odds(&self, i: i64, j: i64) -> f32 {
        if i < 0 || j < 0 || i >= self.width as i64 || j >= self.height as i64 {
            0.0
        } else {
            self.log_odds[j as usize * self.width + i as usize]
        }
    }

    /// The cell holding world point `p`.
    pub fn cell_of(&self, p: [f64; 2]) -> (i64, i64) {
        (
            ((p[0] - self.origin[0]) / self.resolution).floor() as i64,
            ((p[1] - self.origin[1]) / self.resolution).floor() as i64,
        )
    }

    /// Map value M(p) and its gradient (∂M/∂x, ∂M/∂y) in 1/m, bilinear between cell centres.
    /// Outside the grid: (0.5, [0, 0]) — unknown, no pull.
    #[inline]
    pub fn value_and_gradient(&self, p: [f64; 2]) -> (f64, [f64; 2]) {
        let u = (p[0] - self.origin[0]) / self.resolution - 0.5;
        let v = (p[1] - self.origin[1]) / self.resolution - 0.5;
        if !(u >= 0.0 && v >= 0.0) {
            return (0.5, [0.0, 0.0]);
        }
        let (i, j) = (u as usize, v as usize);
        if i + 1 >= self.width || j + 1 >= self.height {
            return (0.5, [0.0, 0.0]);
        }
        let a = u - i as f64;
        let b = v - j as f64;
        let k = j * self.width + i;
        let m00 = self.prob[k] as f64;
        let m10 = self.prob[k + 1] as f64;
        let m01 = self.prob[k + self.width] as f64;
        let m11 = self.prob[k + self.width + 1] as f64;
        let value = (1.0 - b) * ((1.0 - a) * m00 + a * m10) + b * ((1.0 - a) * m01 + a * m11);
        let du = (1.0 - b) * (m10 - m00) + b * (m11 - m01);
        let dv = (1.0 - a) * (m01 - m00) + a * (m11 - m10);
        (value, [du / self.resolution, dv / self.resolution])
    }

    /// Grows the grid (by whole blocks, same cell alignment) so that cells `lo..=hi` exist.
    /// Returns false when that would exceed `max_cells`.
    fn ensure(&mut self, lo: (i64, i64), hi: (i64, i64), max_cells: usize) -> bool {
        let (w, h) = (self.width as i64, self.height as i64);
        if lo.0 >= 0 && lo.1 >= 0 && hi.0 < w && hi.1 < h {
            return true;
        }
        let grow = |need: i64| {
            if need > 0 {
                (need + GROW_BLOCK - 1) / GROW_BLOCK * GROW_BLOCK
            } else {
                0
            }
        };
        let (left, bottom) = (grow(-lo.0), grow(-lo.1));
        let (right, top) = (grow(hi.0 - (w - 1)), grow(hi.1 - (h - 1)));
        let (nw, nh) = (w + left + right, h + bottom + top);
        if (nw as u128) * (nh as u128) > max_cells as u128 {
            return false;
        }
        let (nw, nh) = (nw as usize, nh as usize);
        let mut log_odds = vec![0.0f32; nw * nh];
        let mut prob = vec![0.5f32; nw * nh];
        let mut mark = vec![0u32; nw * nh];
        for j in 0..self.height {
            let src = j * self.width;
            let dst = (j + bottom as usize) * nw + left as usize;
            log_odds[dst..dst + self.width].copy_from_slice(&self.log_odds[src..src + self.width]);
            prob[dst..dst + self.width].copy_from_slice(&self.prob[src..src + self.width]);
            mark[dst..dst + self.width].copy_from_slice(&self.mark[src..src + self.width]);
        }
        self.origin[0] -= left as f64 * self.resolution;
        self.origin[1] -= bottom as f64 * self.resolution;
        (self.width, self.height) = (nw, nh);
        (self.log_odds, self.prob, self.mark) = (log_odds, prob, mark);
        true
    }

    #[inline]
    fn add(&mut self, k: usize, l: f32, opts: &GridOptions) {
        let v = (self.log_odds[k] + l).clamp(opts.l_min, opts.l_max);
        self.log_odds[k] = v;
        self.prob[k] = 1.0 / (1.0 + (-v).exp());
    }

    /// Integrates one scan: `sensor` = laser origin in the map, `endpoints` in the map (m).
    pub fn update(&mut self, sensor: [f64; 2], endpoints: &[[f64; 2]], opts: &GridOptions) {
        if !(sensor[0].is_finite() && sensor[1].is_finite()) {
            return;
        }
        let finite: Vec<[f64; 2]> = endpoints
            .iter()
            .copied()
            .filter(|p| p[0].is_finite() && p[1].is_finite())
            .collect();
        let s = self.cell_of(sensor);
        let (lo, hi) = finite.iter().fold((s, s), |(lo, hi), p| {
            let c = self.cell_of(*p);
            (
                (lo.0.min(c.0), lo.1.min(c.1)),
                (hi.0.max(c.0), hi.1.max(c.1)),
            )
        });
        let grown = self.ensure(lo, hi, opts.max_cells);
        // Cells after any growth (the origin may have moved); without growth, what fits.
        let (w, h) = (self.width as i64, self.height as i64);
        let inside = |c: &(i64, i64)| c.0 >= 0 && c.1 >= 0 && c.0 < w && c.1 < h;
        let s = self.cell_of(sensor);
        let cells: Vec<(i64, i64)> = finite
            .iter()
            .map(|p| self.cell_of(*p))
            .filter(inside)
            .collect();
        if !grown {
            self.ignored_points += finite.len() - cells.len();
        }
        if !inside(&s) {
            return;
        }
        self.scan_index = self.scan_index.wrapping_add(1);
        if self.scan_index >= u32::MAX / 2 {
            self.mark.iter_mut().for_each(|m| *m = 0);
            self.scan_index = 1;
        }
        let free_mark = 2 * self.scan_index;
        let occ_mark = free_mark + 1;
        for &(i, j) in &cells {
            let k = j as usize * self.width + i as usize;
            if self.mark[k] != occ_mark {
                self.mark[k] = occ_mark;
                self.add(k, opts.l_occ, opts);
            }
        }
        for &c in &cells {
            self.trace_free(s, c, free_mark, opts);
        }
    }

    /// Frees the cells from `a` up to (not including) `b` (Bresenham), skipping cells already
    /// marked by this scan.
    fn trace_free(&mut self, a: (i64, i64), b: (i64, i64), free_mark: u32, opts: &GridOptions) {
        let (dx, dy) = ((b.0 - a.0).abs(), -(b.1 - a.1).abs());
        let (sx, sy) = (
            if a.0 < b.0 { 1 } else { -1 },
            if a.1 < b.1 { 1 } else { -1 },
        );
        let (mut x, mut y) = a;
        let mut err = dx + dy;
        let w = self.width;
        while (x, y) != b {
            let k = y as usize * w + x as usize;
            if self.mark[k] < free_mark {
                self.mark[k] = free_mark;
                self.add(k, opts.l_free, opts);
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }
}

/// The map pyramid: level 0 finest, level k at `resolution · 2^k`.
#[derive(Debug, Clone)]
pub struct MultiResolutionGrid {
    /// The levels, finest first.
    pub levels: Vec<OccupancyGrid>,
    /// The options the levels are updated with.
    pub options: GridOptions,
}

impl MultiResolutionGrid {
    /// Empty levels around `center` (each initially 128 × 128 cells; they grow on demand).
    pub fn new(options: GridOptions, center: [f64; 2]) -> Self {
        let levels = (0..options.levels.max(1))
            .map(|k| {
                let res = options.resolution * (1u64 << k) as f64;
                let n = 128usize;
                let half = n as f64 * res / 2.0;
                // Align the corners to multiples of the cell size.
                let o = [
                    ((center[0] - half) / res).floor() * res,
                    ((center[1] - half) / res).floor() * res,
                ];
                OccupancyGrid::new(res, o, n, n)
            })
            .collect();
        Self { levels, options }
    }

    /// Integrates one scan into every level.
    pub fn update(&mut self, sensor: [f64; 2], endpoints: &[[f64; 2]]) {
        let opts = self.options.clone();
        for g in &mut self.levels {
            g.update(sensor, endpoints, &opts);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_value_and_gradient_match_finite_differences() {
        let opts = GridOptions::default();
        let mut g = OccupancyGrid::new(0.1, [-1.0, -1.0], 20, 20);
        // A wall at x = 0.55 seen from the left.
        let pts: Vec<[f64; 2]> = (0..15).map(|k| [0.55, -0.7 + 0.1 * k as f64]).collect();
        for _ in 0..3 {
            g.update([-0.8, 0.0], &pts, &opts);
        }
        let p = [0.47, 0.13];
        let (m, grad) = g.value_and_gradient(p);
        let h = 1e-6;
        let fx = (g.value_and_gradient([p[0] + h, p[1]]).0
            - g.value_and_gradient([p[0] - h, p[1]]).0)
            / (2.0 * h);
        let fy = (g.value_and_gradient([p[0], p[1] + h]).0
            - g.value_and_gradient([p[0], p[1] - h]).0)
            / (2.0 * h);
        assert!(
            (grad[0] - fx).abs() < 1e-6 && (grad[1] - fy).abs() < 1e-6,
            "{grad:?} vs {fx} {fy}"
        );
        assert!(grad[0] > 1.0, "occupancy rises towards the wall: {grad:?}");
        assert!(m > 0.0 && m < 1.0);
        // At a cell centre the value is the cell's probability exactly.
        let c = g.cell_of([0.55, 0.05]);
        let centre = [
            -1.0 + (c.0 as f64 + 0.5) * 0.1,
            -1.0 + (c.1 as f64 + 0.5) * 0.1,
        ];
        assert!((g.value_and_gradient(centre).0 - g.probability(c.0, c.1) as f64).abs() < 1e-6);
        assert!(g.probability(c.0, c.1) > 0.99);
        // Free space between sensor and wall, unknown behind it.
        let f = g.cell_of([0.0, 0.0]);
        assert!(g.probability(f.0, f.1) < 0.3);
        let b = g.cell_of([0.85, 0.0]);
        assert_eq!(g.probability(b.0, b.1), 0.5);
        assert_eq!(g.value_and_gradient([50.0, 0.0]), (0.5, [0.0, 0.0]));
        assert_eq!(g.value_and_gradient([f64::NAN, 0.0]), (0.5, [0.0, 0.0]));
    }

    #[test]
    fn an_endpoint_is_never_freed_by_another_beam_of_the_same_scan() {
        let opts = GridOptions::default();
        let mut g = OccupancyGrid::new(0.1, [-2.0, -2.0], 40, 40);
        // Beam 1 ends at (1.05, 0.05); beam 2 passes through that cell to (1.95, 0.05).
        g.update([0.05, 0.05], &[[1.05, 0.05], [1.95, 0.05]], &opts);
        let c = g.cell_of([1.05, 0.05]);
        assert!((g.log_odds(c.0, c.1) - opts.l_occ).abs() < 1e-6);
        let f = g.cell_of([0.55, 0.05]);
        assert!(
            (g.log_odds(f.0, f.1) - opts.l_free).abs() < 1e-6,
            "freed once"
        );
        // Clamping.
        for _ in 0..100 {
            g.update([0.05, 0.05], &[[1.05, 0.05]], &opts);
        }
        assert_eq!(g.log_odds(c.0, c.1), opts.l_max);
        assert_eq!(g.log_odds(f.0, f.1), opts.l_min);
    }

    #[test]
    fn grids_grow_keeping_content_and_alignment() {
        let opts = GridOptions::default();
        let mut g = OccupancyGrid::new(0.1, [0.0, 0.0], 10, 10);
        g.update([0.55, 0.55], &[[0.85, 0.55]], &opts);
        let before = g.probability(8, 5);
        assert!(before > 0.8);
        g.update([0.55, 0.55], &[[-3.05, 7.95]], &opts);
        let (w, h) = g.size();
        assert!(w > 10 && h > 10);
        let o = g.origin();
        assert!((o[0] / 0.1 - (o[0] / 0.1).round()).abs() < 1e-9);
        let c = g.cell_of([0.85, 0.55]);
        assert_eq!(g.probability(c.0, c.1), before);
        let e = g.cell_of([-3.05, 7.95]);
        assert!(g.probability(e.0, e.1) > 0.8);
        // Growth past the cap is refused; the points are counted, nothing panics.
        let small = GridOptions {
            max_cells: 200 * 200,
            ..GridOptions::default()
        };
        g.update(
            [0.55, 0.55],
            &[[1e6, 0.0], [f64::INFINITY, 0.0], [0.95, 0.55]],
            &small,
        );
        assert_eq!(g.ignored_points, 1);
        let multi = MultiResolutionGrid::new(opts, [0.0, 0.0]);
        assert_eq!(multi.levels.len(), 3);
        assert!((multi.levels[2].resolution() - 0.2).abs() < 1e-12);
    }
}
