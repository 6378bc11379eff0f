//! One step of optimal-step non-rigid ICP (Amberg, Romdhani & Vetter 2007).
//!
//! Every template vertex `i` carries an affine map `Xᵢ` (4 × 3: `p = [vᵢᵀ 1] Xᵢ`). One step
//! minimises, for fixed correspondences,
//!
//! ```text
//!   α² Σ_edges |G (Xᵢ − Xⱼ)|²                  stiffness, G = diag(1, 1, 1, γ)
//! + Σᵢ wᵢ |[vᵢᵀ 1] Xᵢ − uᵢ|²                   data: template vertex → its target match
//! + Σⱼ ωⱼ |Σₖ bⱼₖ [vₖᵀ 1] Xₖ − tⱼ|²           data: target vertex → its match on the template
//! + β² Σ_landmarks |[vₗᵀ 1] Xₗ − tₗ|²          the pairs, heavily weighted
//! ```
//!
//! through its normal equations, a 4n × 4n symmetric positive definite system (the landmarks,
//! spanning a volume, fix the global affine null space of the stiffness) with three right-hand
//! sides. The second data term (the target's vertices pulling on the template faces they are
//! closest to) is not in Amberg's paper: it keeps thin target parts from being left uncovered
//! when the template is stubbier, and couples only vertices of one face, which are neighbours
//! in the stiffness graph anyway, so the sparsity pattern never changes. The pattern and its
//! symbolic Cholesky factorization are therefore built once; each step refills the values and
//! factors numerically, sequentially (`Par::Seq`) so the result does not depend on the
//! thread count.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{Argsort, Pair, SparseColMat, SymbolicSparseColMat};
use faer::{Conj, Mat, Par, Side};
use glam::DVec3;
use rustc_hash::FxHashMap;

use crate::error::{CvpError, Result};

/// Entries of the lower triangle of a 4 × 4 block, diagonal included.
const TRI: usize = 10;

fn tri(a: usize, b: usize) -> usize {
    debug_assert!(a >= b);
    a * (a + 1) / 2 + b
}

/// The fixed sparsity pattern of the normal equations over a template's edges, with its
/// symbolic factorization.
pub(crate) struct NicpSystem {
    n: usize,
    /// Edges `[lo, hi]`, lo < hi.
    edges: Vec<[u32; 2]>,
    edge_of: FxHashMap<(u32, u32), usize>,
    symbolic: SymbolicSparseColMat<usize>,
    argsort: Argsort<usize>,
    cholesky: SymbolicCholesky<usize>,
    /// The factor's values and the factorization's scratch, kept from step to step (the
    /// factorization overwrites both; at 200k vertices they are ~1 GB, allocated and paged in
    /// once instead of once per step).
    l_values: Vec<f64>,
    mem: MemBuffer,
}

/// The terms of one step besides the stiffness (see the module docs), in the template frame.
pub(crate) struct StepTerms<'a> {
    pub alpha2: f64,
    pub gamma2: f64,
    /// Per template vertex: weight and matched target point (weight 0: rejected).
    pub forward: &'a [(f64, DVec3)],
    /// Target points pulling on template faces: face, barycentrics, weight, point.
    pub backward: &'a [([u32; 3], [f64; 3], f64, DVec3)],
    /// Landmarks: template vertex, target point.
    pub landmarks: &'a [(u32, DVec3)],
    pub beta2: f64,
}

impl NicpSystem {
    /// The pattern over the edges of `faces` on `n` vertices. Errors (`CvpError::Mesh` on
    /// `mesh`) only when faer cannot build it (out of memory).
    pub fn new(n: usize, faces: &[[u32; 3]], mesh: &str) -> Result<Self> {
        let mut edge_of = FxHashMap::default();
        let mut edges = Vec::new();
        for f in faces {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                let key = (a.min(b), a.max(b));
                edge_of.entry(key).or_insert_with(|| {
                    edges.push([key.0, key.1]);
                    edges.len() - 1
                });
            }
        }
        let mut idx = Vec::with_capacity(n * TRI + edges.len() * 16);
        for i in 0..n {
            for a in 0..4 {
                for b in 0..=a {
                    idx.push(Pair::new(4 * i + a, 4 * i + b));
                }
            }
        }
        for &[lo, hi] in &edges {
            for a in 0..4 {
                for b in 0..4 {
                    idx.push(Pair::new(4 * hi as usize + a, 4 * lo as usize + b));
                }
            }
        }
        let fail =
            |what: &str, e: String| CvpError::mesh(mesh, "registration", format!("{what}: {e}"));
        let (symbolic, argsort) = SymbolicSparseColMat::try_new_from_indices(4 * n, 4 * n, &idx)
            .map_err(|e| fail("sparse pattern", format!("{e:?}")))?;
        let cholesky = factorize_symbolic_cholesky(
            symbolic.as_ref(),
            Side::Lower,
            Default::default(),
            // The unknowns come in dense 4 × 4 blocks per vertex: supernodes from the start
            // (faer's flop-ratio heuristic picked the simplicial path, 3× slower here).
            CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            },
        )
        .map_err(|e| fail("symbolic Cholesky", format!("{e:?}")))?;
        let par = Par::Seq;
        let mem = MemBuffer::new(
            cholesky
                .factorize_numeric_llt_scratch::<f64>(par, Default::default())
                .or(cholesky.solve_in_place_scratch::<f64>(3, par)),
        );
        Ok(NicpSystem {
            n,
            edges,
            edge_of,
            symbolic,
            argsort,
            l_values: vec![0.0; cholesky.len_val()],
            cholesky,
            mem,
        })
    }

    /// Solves one step for template positions `v` and returns the deformed positions.
    /// Errors (`CvpError::Mesh` on `mesh`) when the system is not positive definite (a
    /// template in pieces with a piece holding no landmark and no match).
    pub fn step(&mut self, v: &[DVec3], t: &StepTerms<'_>, mesh: &str) -> Result<Vec<DVec3>> {
        let n = self.n;
        let ne = self.edges.len();
        let mut val = vec![0.0; n * TRI + ne * 16];
        let mut rhs = Mat::<f64>::zeros(4 * n, 3);
        let hom = |i: usize| [v[i].x, v[i].y, v[i].z, 1.0];
        let diag_add = |val: &mut [f64], i: usize, w: f64, p: &[f64; 4], q: &[f64; 4]| {
            for a in 0..4 {
                for b in 0..=a {
                    val[i * TRI + tri(a, b)] += w * p[a] * q[b];
                }
            }
        };
        let g = [1.0, 1.0, 1.0, t.gamma2];
        for (e, &[lo, hi]) in self.edges.iter().enumerate() {
            for (a, &ga) in g.iter().enumerate() {
                let w = t.alpha2 * ga;
                val[lo as usize * TRI + tri(a, a)] += w;
                val[hi as usize * TRI + tri(a, a)] += w;
                val[n * TRI + e * 16 + 4 * a + a] -= w;
            }
        }
        let add_point = |val: &mut [f64], rhs: &mut Mat<f64>, i: usize, w: f64, u: DVec3| {
            let p = hom(i);
            diag_add(val, i, w, &p, &p);
            for a in 0..4 {
                for d in 0..3 {
                    rhs[(4 * i + a, d)] += w * p[a] * u[d];
                }
            }
        };
        for (i, &(w, u)) in t.forward.iter().enumerate() {
            if w > 0.0 {
                add_point(&mut val, &mut rhs, i, w, u);
            }
        }
        for &(l, u) in t.landmarks {
            add_point(&mut val, &mut rhs, l as usize, t.beta2, u);
        }
        for &(f, b, w, u) in t.backward {
            for k in 0..3 {
                let (vk, pk) = (f[k] as usize, hom(f[k] as usize));
                for a in 0..4 {
                    for d in 0..3 {
                        rhs[(4 * vk + a, d)] += w * b[k] * pk[a] * u[d];
                    }
                }
                for l in 0..3 {
                    let (vl, pl) = (f[l] as usize, hom(f[l] as usize));
                    let wkl = w * b[k] * b[l];
                    if vk == vl {
                        diag_add(&mut val, vk, wkl, &pk, &pl);
                    } else if vk > vl {
                        let e = self.edge_of[&(vl as u32, vk as u32)];
                        for a in 0..4 {
                            for c in 0..4 {
                                val[n * TRI + e * 16 + 4 * a + c] += wkl * pk[a] * pl[c];
                            }
                        }
                    }
                }
            }
        }
        let a = SparseColMat::new_from_argsort(self.symbolic.clone(), &self.argsort, &val)
            .map_err(|e| CvpError::mesh(mesh, "registration", format!("sparse matrix: {e:?}")))?;
        let par = Par::Seq;
        let llt = self
            .cholesky
            .factorize_numeric_llt(
                &mut self.l_values,
                a.as_ref(),
                Side::Lower,
                Default::default(),
                par,
                MemStack::new(&mut self.mem),
                Default::default(),
            )
            .map_err(|e| {
                CvpError::mesh(
                    mesh,
                    "registration",
                    format!("the step's system is not positive definite ({e:?}): a part of the surface is held by no landmark and no match"),
                )
            })?;
        llt.solve_in_place_with_conj(Conj::No, rhs.as_mut(), par, MemStack::new(&mut self.mem));
        let out: Vec<DVec3> = (0..n)
            .map(|i| {
                let p = hom(i);
                DVec3::from_array(
                    [0, 1, 2].map(|d| (0..4).map(|a| p[a] * rhs[(4 * i + a, d)]).sum::<f64>()),
                )
            })
            .collect();
        if out.iter().any(|p| !p.is_finite()) {
            return Err(CvpError::mesh(
                mesh,
                "registration",
                "a step gave non-finite positions",
            ));
        }
        Ok(out)
    }
}
