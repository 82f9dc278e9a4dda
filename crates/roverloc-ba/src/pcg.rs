//! Preconditioned conjugate gradients on the reduced camera system `S x = b` (`schur.rs`).
//!
//! Problem: for blocks of many cameras the Cholesky factor of `S` fills in and costs
//! `O(n³)`-ish time and memory, while a product `S v` costs one pass over `S`'s blocks. An
//! iterative solve trades exactness for that: each LM step needs only an approximate Newton
//! direction.
//!
//! Method: conjugate gradients (Hestenes & Stiefel 1952) on the symmetric positive definite `S`
//! with the block-Jacobi preconditioner `M = blockdiag(S_aa)` (Agarwal et al. 2010 "Bundle
//! adjustment in the large", §4: "Schur-Jacobi", Ceres's `ITERATIVE_SCHUR` +
//! `SCHUR_JACOBI`), each diagonal block inverted through its Cholesky factor. Iteration stops
//! when `|r| ≤ tolerance · |b|` or after `max_iterations`; the last iterate is returned either
//! way (an inexact step is still a descent direction for LM to accept or reject). The product
//! `S v` walks the stored upper blocks once, in a fixed order (deterministic).
//!
//! Failure modes: a diagonal block that is not positive definite, a breakdown (`pᵀSp ≤ 0`, `S`
//! not positive definite) or a non-finite value give `None`, which LM treats like a failed
//! factorisation (shrink the trust region).

use nalgebra::DMatrix;

use crate::layout::Layout;

/// Options of the iterative solver.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PcgOptions {
    /// Relative residual at which CG stops.
    pub tolerance: f64,
    /// Most CG iterations per solve.
    pub max_iterations: usize,
}

impl Default for PcgOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-6,
            max_iterations: 500,
        }
    }
}

/// The block structure of `S`, kept for repeated solves.
#[derive(Clone, Debug)]
pub(crate) struct Pcg {
    n: usize,
    /// `(row offset, rows, col offset, cols, position in S)` of every stored block (`a ≤ b`).
    blocks: Vec<(usize, usize, usize, usize, usize)>,
    /// `(offset, dimension, position in S)` of every diagonal block.
    diag: Vec<(usize, usize, usize)>,
    options: PcgOptions,
    /// CG iterations of the last solve.
    pub last_iterations: usize,
}

impl Pcg {
    pub(crate) fn new(layout: &Layout, options: PcgOptions) -> Self {
        let blocks = layout
            .blocks
            .iter()
            .zip(&layout.block_offset)
            .map(|(&(a, b), &off)| {
                let (a, b) = (a as usize, b as usize);
                (
                    layout.var_offset[a],
                    layout.var_dim[a],
                    layout.var_offset[b],
                    layout.var_dim[b],
                    off,
                )
            })
            .collect();
        let diag = (0..layout.var_dim.len())
            .map(|v| {
                (
                    layout.var_offset[v],
                    layout.var_dim[v],
                    layout.block_offset[layout.diag_block[v] as usize],
                )
            })
            .collect();
        Self {
            n: layout.n_cam_scalar,
            blocks,
            diag,
            options,
            last_iterations: 0,
        }
    }

    /// `y = S x` from the stored upper blocks (row-major `rows × cols` at their position).
    fn multiply(&self, s: &[f64], x: &[f64], y: &mut [f64]) {
        y.iter_mut().for_each(|v| *v = 0.0);
        for &(oa, da, ob, db, off) in &self.blocks {
            let blk = &s[off..off + da * db];
            if oa == ob {
                // Diagonal block: use its upper triangle, mirrored.
                for i in 0..da {
                    let mut acc = 0.0;
                    for k in 0..da {
                        let (r, c) = if i <= k { (i, k) } else { (k, i) };
                        acc += blk[r * da + c] * x[oa + k];
                    }
                    y[oa + i] += acc;
                }
            } else {
                for i in 0..da {
                    let row = &blk[i * db..(i + 1) * db];
                    let mut acc = 0.0;
                    for (k, &v) in row.iter().enumerate() {
                        acc += v * x[ob + k];
                        y[ob + k] += v * x[oa + i];
                    }
                    y[oa + i] += acc;
                }
            }
        }
    }

    /// Solves `S x ≈ rhs` (module docs); `None` on breakdown.
    pub(crate) fn solve(&mut self, s: &[f64], rhs: &[f64]) -> Option<Vec<f64>> {
        let n = self.n;
        // Inverses of the diagonal blocks (upper triangle mirrored), through their Cholesky
        // factors, once per solve; applying them then allocates nothing per iteration.
        let mut inverses = Vec::with_capacity(self.diag.len());
        for &(_, d, off) in &self.diag {
            let m = DMatrix::from_fn(d, d, |i, k| {
                let (r, c) = if i <= k { (i, k) } else { (k, i) };
                s[off + r * d + c]
            });
            inverses.push(m.cholesky()?.inverse());
        }
        let precondition = |r: &[f64], z: &mut [f64]| {
            for (&(o, d, _), inv) in self.diag.iter().zip(&inverses) {
                for i in 0..d {
                    z[o + i] = (0..d).map(|k| inv[(i, k)] * r[o + k]).sum();
                }
            }
        };
        let b_norm = rhs.iter().map(|v| v * v).sum::<f64>().sqrt();
        let mut x = vec![0.0; n];
        if b_norm == 0.0 {
            self.last_iterations = 0;
            return Some(x);
        }
        if !b_norm.is_finite() {
            return None;
        }
        let mut r = rhs.to_vec();
        let mut z = vec![0.0; n];
        precondition(&r, &mut z);
        let mut p = z.clone();
        let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
        let mut q = vec![0.0; n];
        let mut it = 0;
        while it < self.options.max_iterations {
            it += 1;
            self.multiply(s, &p, &mut q);
            let pq: f64 = p.iter().zip(&q).map(|(a, b)| a * b).sum();
            if !(pq > 0.0 && pq.is_finite()) {
                return None;
            }
            let alpha = rz / pq;
            for i in 0..n {
                x[i] += alpha * p[i];
                r[i] -= alpha * q[i];
            }
            let r_norm = r.iter().map(|v| v * v).sum::<f64>().sqrt();
            if r_norm <= self.options.tolerance * b_norm {
                break;
            }
            precondition(&r, &mut z);
            let rz_new: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
            let beta = rz_new / rz;
            rz = rz_new;
            for i in 0..n {
                p[i] = z[i] + beta * p[i];
            }
        }
        self.last_iterations = it;
        x.iter().all(|v| v.is_finite()).then_some(x)
    }
}
