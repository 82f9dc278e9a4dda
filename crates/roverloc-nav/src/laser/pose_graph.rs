//! Planar (SE(2)) pose-graph optimisation: Levenberg–Marquardt on a sparse Cholesky, with a
//! robust kernel on the edges that may be wrong (loop closures).
//!
//! Problem: poses `X_i = T_map_i = (t_i, θ_i)` that best agree with measured relative poses
//! `Z_ij ≈ X_i⁻¹ X_j` of information `Ω_ij` (the constraints of a graph SLAM back end, Grisetti
//! et al. 2010, "A tutorial on graph-based SLAM"; the `g2o` SE(2) edge).
//!
//! Method: the edge error and its Jacobians, with `d = t_j − t_i`:
//!
//! ```text
//! e_t = R_zᵀ (R_iᵀ d − t_z),           e_θ = wrap(θ_j − θ_i − θ_z)
//! ∂e_t/∂t_i = −R_zᵀ R_iᵀ,  ∂e_t/∂θ_i = R_zᵀ (∂R_iᵀ/∂θ) d,  ∂e_t/∂t_j = R_zᵀ R_iᵀ
//! ∂e_θ/∂θ_i = −1,          ∂e_θ/∂θ_j = 1
//! ```
//!
//! minimising `Σ ρ(eᵀ Ω e)` by iteratively reweighted Gauss–Newton with Levenberg damping
//! (ρ = Huber on the edges flagged robust, weight `min(1, δ / √(eᵀΩe))`). The normal
//! equations `(H + λ diag H) Δ = −g` are 3n × 3n and as sparse as the graph; their upper
//! triangle goes to faer's sparse `LLᵀ` (hand-writing a sparse Cholesky would be the only
//! alternative: none of the planar graph crates on crates.io is maintained). Node 0 is the
//! gauge: it is held fixed by leaving it out of the unknowns. A step that raises the cost is
//! undone and λ raised.
//!
//! Conventions: [`Pose2`] `T_map_node`; the information matrices are over the edge error
//! (e_x, e_y, e_θ) in the frame of `Z` (m⁻², rad⁻²).
//!
//! Failure modes: an edge naming a node that does not exist is an error; a graph whose nodes
//! are not all connected to node 0 leaves the unconnected part where it started (the damping
//! keeps the system definite); non-finite measurements are rejected up front.

use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};
use nalgebra::{Matrix3, Vector3};

use super::{Pose2, wrap_angle};

/// One relative-pose constraint `Z_ij ≈ X_i⁻¹ X_j`.
#[derive(Debug, Clone, PartialEq)]
pub struct Edge {
    /// From node i.
    pub i: usize,
    /// To node j.
    pub j: usize,
    /// The measured `T_i_j`.
    pub z: Pose2,
    /// Information (inverse covariance) of the error, symmetric positive definite.
    pub information: Matrix3<f64>,
    /// Whether the Huber kernel applies (loop closures: possibly wrong).
    pub robust: bool,
}

/// Options of the optimiser.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseGraphOptions {
    /// Most LM iterations.
    pub max_iterations: usize,
    /// Huber threshold on `√(eᵀΩe)` of the robust edges.
    pub huber_delta: f64,
    /// Initial Levenberg damping (relative to diag H).
    pub initial_lambda: f64,
    /// Stop when the relative cost decrease of an accepted step is below this.
    pub relative_tolerance: f64,
}

impl Default for PoseGraphOptions {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            huber_delta: 3.0,
            initial_lambda: 1e-4,
            relative_tolerance: 1e-9,
        }
    }
}

/// What an optimisation did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PoseGraphSummary {
    /// Robust cost at the start.
    pub initial_cost: f64,
    /// Robust cost at the end.
    pub final_cost: f64,
    /// Iterations run.
    pub iterations: usize,
}

/// An error of the graph's definition.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseGraphError {
    /// An edge names a missing node.
    #[error("edge {edge}: node {node} does not exist ({nodes} nodes)")]
    MissingNode {
        /// The edge's index.
        edge: usize,
        /// The missing node.
        node: usize,
        /// Nodes in the graph.
        nodes: usize,
    },
    /// An edge's measurement or information is not finite, or it joins a node to itself.
    #[error("edge {0}: not finite, or a self-loop")]
    BadEdge(usize),
}

/// The error of `edge` at the poses, and its Jacobians w.r.t. node i and node j.
pub fn edge_error(
    edge: &Edge,
    xi: &Pose2,
    xj: &Pose2,
) -> (Vector3<f64>, Matrix3<f64>, Matrix3<f64>) {
    let (si, ci) = xi.theta.sin_cos();
    let (sz, cz) = edge.z.theta.sin_cos();
    let d = [xj.x - xi.x, xj.y - xi.y];
    // R_iᵀ d and its derivative by θ_i.
    let rd = [ci * d[0] + si * d[1], -si * d[0] + ci * d[1]];
    let drd = [-si * d[0] + ci * d[1], -ci * d[0] - si * d[1]];
    let u = [rd[0] - edge.z.x, rd[1] - edge.z.y];
    // R_zᵀ applied.
    let rz = |v: [f64; 2]| [cz * v[0] + sz * v[1], -sz * v[0] + cz * v[1]];
    let et = rz(u);
    let e = Vector3::new(et[0], et[1], wrap_angle(xj.theta - xi.theta - edge.z.theta));
    // R_zᵀ R_iᵀ = R(θ_i + θ_z)ᵀ.
    let (s, c) = (xi.theta + edge.z.theta).sin_cos();
    let dth = rz(drd);
    let a = Matrix3::new(-c, -s, dth[0], s, -c, dth[1], 0.0, 0.0, -1.0);
    let b = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
    (e, a, b)
}

fn robust_weight(edge: &Edge, chi2: f64, delta: f64) -> f64 {
    if edge.robust && chi2 > delta * delta {
        delta / chi2.sqrt()
    } else {
        1.0
    }
}

fn robust_cost(edge: &Edge, chi2: f64, delta: f64) -> f64 {
    if edge.robust && chi2 > delta * delta {
        2.0 * delta * chi2.sqrt() - delta * delta
    } else {
        chi2
    }
}

/// The robust cost of the graph at `poses`.
pub fn graph_cost(poses: &[Pose2], edges: &[Edge], opts: &PoseGraphOptions) -> f64 {
    edges
        .iter()
        .map(|e| {
            let (r, _, _) = edge_error(e, &poses[e.i], &poses[e.j]);
            robust_cost(e, (r.transpose() * e.information * r)[0], opts.huber_delta)
        })
        .sum()
}

/// Optimises `poses` in place (node 0 fixed).
///
/// # Errors
/// An edge naming a missing node, a self-loop or a non-finite edge.
pub fn optimize(
    poses: &mut [Pose2],
    edges: &[Edge],
    opts: &PoseGraphOptions,
) -> Result<PoseGraphSummary, PoseGraphError> {
    let n = poses.len();
    for (k, e) in edges.iter().enumerate() {
        for node in [e.i, e.j] {
            if node >= n {
                return Err(PoseGraphError::MissingNode {
                    edge: k,
                    node,
                    nodes: n,
                });
            }
        }
        let finite = [e.z.x, e.z.y, e.z.theta].iter().all(|v| v.is_finite())
            && e.information.iter().all(|v| v.is_finite());
        if e.i == e.j || !finite {
            return Err(PoseGraphError::BadEdge(k));
        }
    }
    let mut cost = graph_cost(poses, edges, opts);
    let initial_cost = cost;
    if n < 2 || edges.is_empty() {
        return Ok(PoseGraphSummary {
            initial_cost,
            final_cost: cost,
            iterations: 0,
        });
    }
    // Unknowns: nodes 1..n, 3 each; node k's block starts at 3 (k − 1).
    let m = 3 * (n - 1);
    let mut lambda = opts.initial_lambda;
    let mut iterations = 0;
    let mut triplets: Vec<Triplet<usize, usize, f64>> = Vec::with_capacity(edges.len() * 27 + m);
    for _ in 0..opts.max_iterations {
        iterations += 1;
        triplets.clear();
        let mut g = vec![0.0; m];
        let mut diag = vec![0.0; m];
        for e in edges {
            let (r, a, b) = edge_error(e, &poses[e.i], &poses[e.j]);
            let chi2 = (r.transpose() * e.information * r)[0];
            let w = robust_weight(e, chi2, opts.huber_delta);
            let om = e.information * w;
            let blocks = [(e.i, a), (e.j, b)];
            for &(p, jp) in &blocks {
                if p == 0 {
                    continue;
                }
                let gp = jp.transpose() * om * r;
                for k in 0..3 {
                    g[3 * (p - 1) + k] += gp[k];
                }
                for &(q, jq) in &blocks {
                    if q == 0 || q < p {
                        continue;
                    }
                    let hpq = jp.transpose() * om * jq;
                    for (rr, cc) in (0..3).flat_map(|rr| (0..3).map(move |cc| (rr, cc))) {
                        let (row, col) = (3 * (p - 1) + rr, 3 * (q - 1) + cc);
                        if row <= col {
                            triplets.push(Triplet::new(row, col, hpq[(rr, cc)]));
                            if row == col {
                                diag[row] += hpq[(rr, cc)];
                            }
                        }
                    }
                }
            }
        }
        let mut improved = false;
        while lambda < 1e12 {
            let mut t = triplets.clone();
            for (k, d) in diag.iter().enumerate() {
                t.push(Triplet::new(k, k, lambda * d.max(1e-9) + 1e-12));
            }
            let Ok(h) = SparseColMat::<usize, f64>::try_new_from_triplets(m, m, &t) else {
                lambda *= 10.0;
                continue;
            };
            let Ok(llt) = h.sp_cholesky(Side::Upper) else {
                lambda *= 10.0;
                continue;
            };
            let mut rhs = Mat::from_fn(m, 1, |r, _| -g[r]);
            faer::linalg::solvers::Solve::solve_in_place(&llt, rhs.as_mut());
            let candidate: Vec<Pose2> = poses
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    if k == 0 {
                        *p
                    } else {
                        let o = 3 * (k - 1);
                        Pose2::new(
                            p.x + rhs[(o, 0)],
                            p.y + rhs[(o + 1, 0)],
                            wrap_angle(p.theta + rhs[(o + 2, 0)]),
                        )
                    }
                })
                .collect();
            let new_cost = graph_cost(&candidate, edges, opts);
            if new_cost.is_finite() && new_cost <= cost {
                poses.copy_from_slice(&candidate);
                let decrease = (cost - new_cost) / cost.max(f64::MIN_POSITIVE);
                cost = new_cost;
                lambda = (lambda / 3.0).max(1e-12);
                improved = decrease > opts.relative_tolerance;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    Ok(PoseGraphSummary {
        initial_cost,
        final_cost: cost,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(st: f64, sr: f64) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(
            1.0 / (st * st),
            1.0 / (st * st),
            1.0 / (sr * sr),
        ))
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let e = Edge {
            i: 0,
            j: 1,
            z: Pose2::new(0.7, -0.2, 0.4),
            information: Matrix3::identity(),
            robust: false,
        };
        let xi = Pose2::new(1.0, 2.0, 0.3);
        let xj = Pose2::new(1.5, 2.9, 1.1);
        let (_, a, b) = edge_error(&e, &xi, &xj);
        let h = 1e-6;
        for k in 0..3 {
            let bump = |p: &Pose2, s: f64| {
                let mut q = *p;
                match k {
                    0 => q.x += s,
                    1 => q.y += s,
                    _ => q.theta += s,
                }
                q
            };
            let di = (edge_error(&e, &bump(&xi, h), &xj).0 - edge_error(&e, &bump(&xi, -h), &xj).0)
                / (2.0 * h);
            let dj = (edge_error(&e, &xi, &bump(&xj, h)).0 - edge_error(&e, &xi, &bump(&xj, -h)).0)
                / (2.0 * h);
            for r in 0..3 {
                assert!(
                    (di[r] - a[(r, k)]).abs() < 1e-7,
                    "A[{r},{k}] {} vs {}",
                    a[(r, k)],
                    di[r]
                );
                assert!(
                    (dj[r] - b[(r, k)]).abs() < 1e-7,
                    "B[{r},{k}] {} vs {}",
                    b[(r, k)],
                    dj[r]
                );
            }
        }
        // Zero error at the exact relative pose.
        let xj = xi.compose(&e.z);
        assert!(edge_error(&e, &xi, &xj).0.norm() < 1e-12);
    }

    /// A square loop driven with biased odometry: one true loop closure pulls the end back;
    /// a wrong closure pulls far less through the Huber kernel than as a plain edge.
    #[test]
    fn a_loop_closure_removes_odometry_drift_and_huber_bounds_a_wrong_one() {
        let n = 40;
        let truth: Vec<Pose2> = (0..n)
            .map(|k| {
                let a = k as f64 / n as f64 * std::f64::consts::TAU;
                Pose2::new(
                    5.0 * a.cos(),
                    5.0 * a.sin(),
                    a + std::f64::consts::FRAC_PI_2,
                )
            })
            .collect();
        let mut edges = Vec::new();
        let mut drifted = vec![truth[0]];
        for k in 1..n {
            let d = truth[k - 1].between(&truth[k]);
            let biased = Pose2::new(d.x * 1.02, d.y, d.theta + 0.01);
            drifted.push(drifted[k - 1].compose(&biased));
            edges.push(Edge {
                i: k - 1,
                j: k,
                z: biased,
                information: info(0.05, 0.02),
                robust: false,
            });
        }
        let err = |p: &[Pose2]| {
            p.iter()
                .zip(&truth)
                .map(|(a, b)| (a.x - b.x).hypot(a.y - b.y))
                .fold(0.0, f64::max)
        };
        let before = err(&drifted);
        assert!(before > 1.0, "{before}");
        // The true closure n−1 → 0.
        edges.push(Edge {
            i: n - 1,
            j: 0,
            z: truth[n - 1].between(&truth[0]),
            information: info(0.01, 0.005),
            robust: true,
        });
        let mut poses = drifted.clone();
        let s = optimize(&mut poses, &edges, &PoseGraphOptions::default()).unwrap();
        assert!(s.final_cost < s.initial_cost);
        let after = err(&poses);
        assert!(after < 0.25 * before, "{before} → {after} {s:?}");
        assert_eq!(poses[0], drifted[0], "node 0 is the gauge");
        // A wrong closure (node 10 said to be 0.5 m from node 30, which is 10 m away): the
        // Huber kernel bounds its pull, so it bends the loop far less than as a plain edge.
        let wrong = |robust| Edge {
            i: 10,
            j: 30,
            z: Pose2::new(0.5, 0.0, 0.0),
            information: info(0.01, 0.005),
            robust,
        };
        let bent = |robust| {
            let mut e = edges.clone();
            e.push(wrong(robust));
            let mut p = drifted.clone();
            optimize(&mut p, &e, &PoseGraphOptions::default()).unwrap();
            err(&p)
        };
        let (plain, huber) = (bent(false), bent(true));
        assert!(huber < 0.5 * plain, "Huber {huber} vs plain {plain}");
    }

    #[test]
    fn bad_graphs_are_errors() {
        let mut p = vec![Pose2::default(); 2];
        let e = |i, j, z: Pose2| Edge {
            i,
            j,
            z,
            information: Matrix3::identity(),
            robust: false,
        };
        assert!(matches!(
            optimize(
                &mut p,
                &[e(0, 2, Pose2::default())],
                &PoseGraphOptions::default()
            ),
            Err(PoseGraphError::MissingNode { node: 2, .. })
        ));
        assert!(matches!(
            optimize(
                &mut p,
                &[e(1, 1, Pose2::default())],
                &PoseGraphOptions::default()
            ),
            Err(PoseGraphError::BadEdge(0))
        ));
        assert!(matches!(
            optimize(
                &mut p,
                &[e(0, 1, Pose2::new(f64::NAN, 0.0, 0.0))],
                &PoseGraphOptions::default()
            ),
            Err(PoseGraphError::BadEdge(0))
        ));
        // No edges, one node: nothing to do.
        let s = optimize(&mut p[..1], &[], &PoseGraphOptions::default()).unwrap();
        assert_eq!(s.iterations, 0);
    }
}
