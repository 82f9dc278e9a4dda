//! Cholesky solution of the reduced camera system `S x = b` (see `schur.rs`), dense or sparse
//! (or, as a third option, preconditioned CG from `pcg.rs` behind the same interface).
//!
//! - **Dense**: `S` is scattered into a column-major matrix and factored by faer's dense `LLᵀ`.
//!   Right for small systems (a few hundred unknowns: 49 BAL cameras are 441).
//! - **Sparse**: `S`'s upper triangle in compressed columns, with a pattern built once from the
//!   block structure; faer's supernodal sparse Cholesky with AMD ordering. The **symbolic
//!   factorisation is computed once** and reused by every numeric factorisation (the pattern of
//!   `S` never changes during a solve), as Ceres's SPARSE_SCHUR does (crates.md §2: numeric
//!   refactor 2.1 ms at 1 200 unknowns).
//!
//! faer runs sequentially here: the caller sets `faer::set_global_parallelism(Par::Seq)`
//! (crates.md §2: rayon inside the factorisation was 2× slower at BA sizes on 2 cores).
//!
//! Failure mode: `S` not positive definite (a gauge freedom with no damping, or a numerically
//! singular system) gives `None`.

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt as SparseLlt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Mat, Side};

use crate::layout::Layout;
use crate::pcg::{Pcg, PcgOptions};

/// Which factorisation of the reduced camera system to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LinearSolver {
    /// Dense below [`crate::SolverOptions::dense_max_unknowns`] camera-side unknowns, sparse above.
    #[default]
    Auto,
    /// Dense `LLᵀ`.
    Dense,
    /// Sparse `LLᵀ` with a reused symbolic factorisation.
    Sparse,
    /// Conjugate gradients with the block-Jacobi preconditioner (`pcg.rs`).
    Iterative,
}

/// A factored-and-solved reduced system, keeping whatever can be reused.
pub(crate) enum RcsSolver {
    Dense {
        n: usize,
        /// Scalar (row, col, position in S) for the upper triangle incl. diagonal.
        scatter: Vec<(u32, u32, u32)>,
    },
    Sparse {
        n: usize,
        col_ptr: Vec<usize>,
        row_idx: Vec<usize>,
        gather: Vec<usize>,
        values: Vec<f64>,
        symbolic: Option<SymbolicLlt<usize>>,
    },
    /// Not a factorisation: preconditioned CG (`pcg.rs`).
    Iterative(Pcg),
}

/// A numeric factorisation, for repeated solves (covariance recovery).
pub(crate) enum Factor {
    Dense(faer::linalg::solvers::Llt<f64>),
    Sparse(SparseLlt<usize, f64>),
}

impl Factor {
    /// Solves in place for the columns of `rhs` (n × k).
    pub(crate) fn solve_in_place(&self, rhs: &mut Mat<f64>) {
        match self {
            Factor::Dense(l) => l.solve_in_place(rhs.as_mut()),
            Factor::Sparse(l) => l.solve_in_place(rhs.as_mut()),
        }
    }
}

impl RcsSolver {
    pub(crate) fn new(layout: &Layout, sparse: bool) -> Self {
        let n = layout.n_cam_scalar;
        if !sparse {
            let mut scatter = Vec::new();
            for (bi, &(a, b)) in layout.blocks.iter().enumerate() {
                let (a, b) = (a as usize, b as usize);
                let (da, db) = (layout.var_dim[a], layout.var_dim[b]);
                let (oa, ob) = (layout.var_offset[a], layout.var_offset[b]);
                let off = layout.block_offset[bi];
                for i in 0..da {
                    for k in 0..db {
                        if a == b && k < i {
                            continue;
                        }
                        scatter.push(((oa + i) as u32, (ob + k) as u32, (off + i * db + k) as u32));
                    }
                }
            }
            return RcsSolver::Dense { n, scatter };
        }
        // Blocks are sorted by (b, a): walk block columns.
        let mut col_ptr = vec![0usize];
        let mut row_idx = Vec::new();
        let mut gather = Vec::new();
        let mut start = 0;
        for b in 0..layout.var_dim.len() {
            let mut end = start;
            while end < layout.blocks.len() && layout.blocks[end].1 as usize == b {
                end += 1;
            }
            let db = layout.var_dim[b];
            for k in 0..db {
                for bi in start..end {
                    let a = layout.blocks[bi].0 as usize;
                    let da = layout.var_dim[a];
                    let off = layout.block_offset[bi];
                    let rows = if a == b { k + 1 } else { da };
                    for i in 0..rows {
                        row_idx.push(layout.var_offset[a] + i);
                        gather.push(off + i * db + k);
                    }
                }
                col_ptr.push(row_idx.len());
            }
            start = end;
        }
        let values = vec![0.0; row_idx.len()];
        RcsSolver::Sparse {
            n,
            col_ptr,
            row_idx,
            gather,
            values,
            symbolic: None,
        }
    }

    /// The iterative solver (`pcg.rs`).
    pub(crate) fn iterative(layout: &Layout, options: PcgOptions) -> Self {
        RcsSolver::Iterative(Pcg::new(layout, options))
    }

    /// Factors `S` (block values `s`, layout order); `None` for the iterative solver, which
    /// has no factor.
    pub(crate) fn factor(&mut self, s: &[f64]) -> Option<Factor> {
        match self {
            RcsSolver::Iterative(_) => None,
            RcsSolver::Dense { n, scatter } => {
                let mut m = Mat::<f64>::zeros(*n, *n);
                for &(i, k, p) in scatter.iter() {
                    let v = s[p as usize];
                    m[(i as usize, k as usize)] = v;
                    m[(k as usize, i as usize)] = v;
                }
                if !m
                    .as_ref()
                    .col_iter()
                    .all(|c| c.iter().all(|v| v.is_finite()))
                {
                    return None;
                }
                m.llt(Side::Lower).ok().map(Factor::Dense)
            }
            RcsSolver::Sparse {
                n,
                col_ptr,
                row_idx,
                gather,
                values,
                symbolic,
            } => {
                for (v, &g) in values.iter_mut().zip(gather.iter()) {
                    *v = s[g];
                }
                if !values.iter().all(|v| v.is_finite()) {
                    return None;
                }
                let sym = SymbolicSparseColMatRef::new_checked(*n, *n, col_ptr, None, row_idx);
                if symbolic.is_none() {
                    *symbolic = Some(SymbolicLlt::try_new(sym, Side::Upper).ok()?);
                }
                let mat = SparseColMatRef::new(sym, values);
                SparseLlt::try_new_with_symbolic(symbolic.clone()?, mat, Side::Upper)
                    .ok()
                    .map(Factor::Sparse)
            }
        }
    }

    /// Solves `S x = rhs`.
    pub(crate) fn solve(&mut self, s: &[f64], rhs: &[f64]) -> Option<Vec<f64>> {
        if let RcsSolver::Iterative(pcg) = self {
            return pcg.solve(s, rhs);
        }
        let f = self.factor(s)?;
        let mut b = Mat::<f64>::from_fn(rhs.len(), 1, |i, _| rhs[i]);
        f.solve_in_place(&mut b);
        let x: Vec<f64> = (0..rhs.len()).map(|i| b[(i, 0)]).collect();
        x.iter().all(|v| v.is_finite()).then_some(x)
    }
}
