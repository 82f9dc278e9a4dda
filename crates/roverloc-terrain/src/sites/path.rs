//! Path cost from the rover's position to every reachable place: Dijkstra over a coarse
//! 8-connected traversability grid.
//!
//! Problem: a site the rover cannot reach, or can reach only by a long detour, is worth less
//! than a near one; straight-line distance does not see craters and rocks.
//!
//! Method: nodes are blocks of `f × f` DEM cells (`f = path_cell / cell`), sampled at the
//! block's centre cell; a node is passable where the rover-sized plane fit
//! ([`super::plane_fit`]) is within the driving slope and roughness limits. An edge between
//! neighbours costs its length times `1 + slope_weight·(s₁ + s₂)/(2·max_slope)` (metres of
//! "effort"); Dijkstra (binary heap, ties broken by node index, so the result is
//! deterministic) from the start node gives the cost to every node and the predecessor tree
//! for the paths. The start node is always entered (the rover is there) even when it fails
//! the limits, and nodes within [`PathOptions::known_radius_m`] of the start whose plane fit
//! is unknown (DEM holes: the mast cameras do not see the ground under and just around the
//! rover, which it is standing on or has just crossed) are passable as flat ground; nodes
//! there that fail the limits, or whose fit window leaves the DEM, stay blocked. Farther
//! unknown nodes are passable at [`PathOptions::unknown_cost_factor`] times the cost (a
//! site behind unmapped ground stays reachable, at a price), or block. Optimal on
//! the grid, not in the continuum (8-connected paths are up to 8 % longer than straight
//! lines).
//!
//! Failure modes: none; unreachable nodes get infinite cost.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::plane_fit::PlaneFit;
use crate::dem::Dem;

/// Traversability options.
#[derive(Debug, Clone, PartialEq)]
pub struct PathOptions {
    /// Grid node size, metres (rounded to whole DEM cells).
    pub path_cell_m: f64,
    /// Driving slope limit, radians.
    pub max_slope: f64,
    /// Driving roughness limit, metres.
    pub max_roughness: f64,
    /// Extra cost per unit of slope relative to the limit.
    pub slope_weight: f64,
    /// Radius around the start within which unknown (hole) nodes are passable at the cost of
    /// flat ground, metres (module doc; 0: none).
    pub known_radius_m: f64,
    /// Farther unknown nodes are passable with their edge cost multiplied by this
    /// (optimistic planning through unmapped ground, penalised); `None`: they block.
    pub unknown_cost_factor: Option<f64>,
}

impl Default for PathOptions {
    fn default() -> Self {
        Self {
            path_cell_m: 0.10,
            max_slope: 20f64.to_radians(),
            max_roughness: 0.05,
            slope_weight: 1.0,
            known_radius_m: 2.0,
            unknown_cost_factor: Some(3.0),
        }
    }
}

/// Costs from the start to every node.
#[derive(Debug, Clone, PartialEq)]
pub struct CostMap {
    /// DEM cells per node side.
    pub factor: usize,
    /// Node rows.
    pub rows: usize,
    /// Node columns.
    pub cols: usize,
    /// Cost (metres of effort), infinite if unreachable.
    pub cost: Vec<f64>,
    /// Predecessor node, `usize::MAX` for the start and unreached nodes.
    pub prev: Vec<usize>,
    /// Start node.
    pub start: usize,
}

#[derive(PartialEq)]
struct Item(f64, usize);
impl Eq for Item {}
impl Ord for Item {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then_with(|| o.1.cmp(&self.1))
    }
}
impl PartialOrd for Item {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// The cost map from the DEM cell `start` (row, column) (module doc).
pub fn cost_map(dem: &Dem, plane: &PlaneFit, start: (usize, usize), opts: &PathOptions) -> CostMap {
    let f = ((opts.path_cell_m / dem.cell()).round() as usize).max(1);
    let (rows, cols) = (dem.rows().div_ceil(f), dem.cols().div_ceil(f));
    let centre = |n: usize| {
        let (i, j) = (n / cols, n % cols);
        (
            (i * f + f / 2).min(dem.rows() - 1),
            (j * f + f / 2).min(dem.cols() - 1),
        )
    };
    let known2 = (opts.known_radius_m / dem.cell()).powi(2);
    // Per node: slope (NaN = blocked) and edge-cost multiplier.
    let node: Vec<(f64, f64)> = (0..rows * cols)
        .map(|n| {
            let (r, c) = centre(n);
            let (s, ro) = (
                plane.slope[r * dem.cols() + c],
                plane.roughness[r * dem.cols() + c],
            );
            // Unknown because of holes, not because the window leaves the DEM.
            let h = plane.half;
            let inside = r >= h && c >= h && r + h < dem.rows() && c + h < dem.cols();
            let near = inside
                && (r as f64 - start.0 as f64).powi(2) + (c as f64 - start.1 as f64).powi(2)
                    <= known2;
            let unknown = s.is_nan() || ro.is_nan();
            match (unknown, near, opts.unknown_cost_factor) {
                (true, true, _) => (0.0, 1.0),
                (true, false, Some(k)) if inside => (0.0, k),
                (true, _, _) => (f64::NAN, 1.0),
                _ if s as f64 > opts.max_slope || ro as f64 > opts.max_roughness => (f64::NAN, 1.0),
                _ => (s as f64, 1.0),
            }
        })
        .collect();
    let slope: Vec<f64> = node.iter().map(|n| n.0).collect();
    let s0 = (start.0 / f).min(rows - 1) * cols + (start.1 / f).min(cols - 1);
    let mut cost = vec![f64::INFINITY; rows * cols];
    let mut prev = vec![usize::MAX; rows * cols];
    let mut heap = BinaryHeap::new();
    cost[s0] = 0.0;
    heap.push(Item(0.0, s0));
    let step = f as f64 * dem.cell();
    let slope_of = |n: usize| if slope[n].is_nan() { 0.0 } else { slope[n] };
    while let Some(Item(d, u)) = heap.pop() {
        if d > cost[u] {
            continue;
        }
        let (i, j) = ((u / cols) as isize, (u % cols) as isize);
        for (di, dj) in [
            (-1, -1),
            (-1, 0),
            (-1, 1),
            (0, -1),
            (0, 1),
            (1, -1),
            (1, 0),
            (1, 1),
        ] {
            let (a, b) = (i + di, j + dj);
            if a < 0 || b < 0 || a >= rows as isize || b >= cols as isize {
                continue;
            }
            let v = a as usize * cols + b as usize;
            if slope[v].is_nan() {
                continue;
            }
            let len = if di != 0 && dj != 0 {
                step * std::f64::consts::SQRT_2
            } else {
                step
            };
            let w = len
                * (1.0 + opts.slope_weight * (slope_of(u) + slope[v]) / (2.0 * opts.max_slope))
                * 0.5
                * (node[u].1 + node[v].1);
            let nd = d + w;
            if nd < cost[v] {
                cost[v] = nd;
                prev[v] = u;
                heap.push(Item(nd, v));
            }
        }
    }
    CostMap {
        factor: f,
        rows,
        cols,
        cost,
        prev,
        start: s0,
    }
}

impl CostMap {
    /// Node of a DEM cell.
    pub fn node_of(&self, r: usize, c: usize) -> usize {
        (r / self.factor).min(self.rows - 1) * self.cols + (c / self.factor).min(self.cols - 1)
    }

    /// Cost to reach a DEM cell (its node).
    pub fn cost_at(&self, r: usize, c: usize) -> f64 {
        self.cost[self.node_of(r, c)]
    }

    /// The node path from the start to the node of DEM cell `(r, c)`, as DEM cell centres
    /// `(row, col)` of the nodes (empty if unreachable).
    pub fn path_to(&self, r: usize, c: usize, dem: &Dem) -> Vec<(usize, usize)> {
        let mut n = self.node_of(r, c);
        if !self.cost[n].is_finite() {
            return Vec::new();
        }
        let f = self.factor;
        let mut out = Vec::new();
        loop {
            let (i, j) = (n / self.cols, n % self.cols);
            out.push((
                (i * f + f / 2).min(dem.rows() - 1),
                (j * f + f / 2).min(dem.cols() - 1),
            ));
            if n == self.start || self.prev[n] == usize::MAX {
                break;
            }
            n = self.prev[n];
        }
        out.reverse();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::Georef;
    use crate::sites::plane_fit::plane_fit;

    #[test]
    fn detours_around_a_wall() {
        let g = Georef {
            north_edge: 4.0,
            west_edge: 0.0,
            cell: 0.1,
        };
        // A steep wall across the middle rows, open at the east end.
        let dem = Dem::from_fn(40, 40, g, |x, y| {
            Some(if (x - 2.0).abs() < 0.3 && y < 3.0 {
                1.0
            } else {
                0.0
            })
        })
        .unwrap();
        let plane = plane_fit(&dem, 1);
        let m = cost_map(
            &dem,
            &plane,
            (5, 5),
            &PathOptions {
                path_cell_m: 0.1,
                ..Default::default()
            },
        );
        let straight = 3.0; // from row 5 to row 35 at 0.1 m
        let c = m.cost_at(35, 5);
        assert!(c.is_finite() && c > 1.5 * straight, "{c}");
        let p = m.path_to(35, 5, &dem);
        assert_eq!(p.first(), Some(&(5, 5)));
        assert_eq!(p.last(), Some(&(35, 5)));
        assert!(p.iter().any(|&(_, c)| c >= 30));
        assert_eq!(m.cost_at(5, 5), 0.0);
    }

    #[test]
    fn the_unseen_ground_around_the_rover_is_passable_but_not_a_wall_there() {
        let g = Georef {
            north_edge: 6.0,
            west_edge: 0.0,
            cell: 0.1,
        };
        // Flat ground with a hole of radius 1.2 m around the rover at (3, 3), and a steep
        // ridge inside that radius to the east.
        let dem = Dem::from_fn(60, 60, g, |x, y| {
            let d = (x - 3.0).hypot(y - 3.0);
            if d < 1.2 { None } else { Some(0.0) }
        })
        .unwrap();
        let plane = plane_fit(&dem, 1);
        let start = (30, 30);
        let far = (5, 30);
        let blind = PathOptions {
            path_cell_m: 0.1,
            known_radius_m: 0.0,
            unknown_cost_factor: None,
            ..Default::default()
        };
        assert!(
            cost_map(&dem, &plane, start, &blind)
                .cost_at(far.0, far.1)
                .is_infinite()
        );
        let m = cost_map(
            &dem,
            &plane,
            start,
            &PathOptions {
                path_cell_m: 0.1,
                ..Default::default()
            },
        );
        let c = m.cost_at(far.0, far.1);
        assert!(c.is_finite() && c < 2.8, "{c}");
        // A wall within the radius still blocks: the known radius only lends unknown cells.
        let walled = Dem::from_fn(60, 60, g, |x, y| {
            let d = (x - 3.0).hypot(y - 3.0);
            if d < 0.5 {
                None
            } else if d < 1.5 {
                Some(2.0 * d)
            } else {
                Some(3.0)
            }
        })
        .unwrap();
        let wp = plane_fit(&walled, 1);
        let w = cost_map(
            &walled,
            &wp,
            start,
            &PathOptions {
                path_cell_m: 0.1,
                ..Default::default()
            },
        );
        assert!(w.cost_at(far.0, far.1).is_infinite());
    }
}
