//! Undirected communication graphs and their Laplacians (paper §II).
//!
//! `L = D − W` for symmetric non-negative edge weights `W`; the graph must be
//! connected, so `0 = λ1 < λ2 ≤ … ≤ λN`. The synthesis needs only `λ2` and `λN`
//! (paper Theorem 1); the simulation needs the neighbour lists (`O(N + E)` per step).

use crate::error::{Error, Result};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// The family a graph was built from (recorded for reports and closed forms).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GraphKind {
    /// Every pair connected (unit weights).
    Complete,
    /// Cycle 1–2–…–N–1.
    Ring,
    /// Path 1–2–…–N.
    Path,
    /// Agent 1 connected to every other agent.
    Star,
    /// An explicit edge list.
    Edges,
}

/// An undirected weighted graph on agents `0..n` (1-based in files and output).
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    n: usize,
    kind: GraphKind,
    /// CSR adjacency: neighbours of `i` are `adj[start[i]..start[i+1]]`.
    start: Vec<usize>,
    adj: Vec<(usize, f64)>,
    degree: Vec<f64>,
    unit_weights: bool,
}

impl Graph {
    /// Builds a graph from an undirected edge list `(i, j, weight)`, 0-based.
    /// Duplicate edges are an error; self-loops are an error.
    pub fn from_weighted_edges(n: usize, edges: &[(usize, usize, f64)]) -> Result<Self> {
        Self::build(n, edges, GraphKind::Edges)
    }

    /// Builds a graph from an unweighted edge list, 0-based.
    pub fn from_edges(n: usize, edges: &[(usize, usize)]) -> Result<Self> {
        let e: Vec<_> = edges.iter().map(|&(i, j)| (i, j, 1.0)).collect();
        Self::build(n, &e, GraphKind::Edges)
    }

    /// The complete graph, `L = N·I − 11ᵀ`.
    pub fn complete(n: usize) -> Result<Self> {
        let mut e = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                e.push((i, j, 1.0));
            }
        }
        Self::build(n, &e, GraphKind::Complete)
    }

    /// The ring (cycle) graph; `n ≥ 3`.
    pub fn ring(n: usize) -> Result<Self> {
        if n < 3 {
            return Err(Error::Graph(format!(
                "a ring needs at least 3 agents (got {n})"
            )));
        }
        let e: Vec<_> = (0..n).map(|i| (i, (i + 1) % n, 1.0)).collect();
        Self::build(n, &e, GraphKind::Ring)
    }

    /// The path graph.
    pub fn path(n: usize) -> Result<Self> {
        let e: Vec<_> = (0..n.saturating_sub(1)).map(|i| (i, i + 1, 1.0)).collect();
        Self::build(n, &e, GraphKind::Path)
    }

    /// The star graph centred at agent 1.
    pub fn star(n: usize) -> Result<Self> {
        let e: Vec<_> = (1..n).map(|i| (0, i, 1.0)).collect();
        Self::build(n, &e, GraphKind::Star)
    }

    fn build(n: usize, edges: &[(usize, usize, f64)], kind: GraphKind) -> Result<Self> {
        if n < 2 {
            return Err(Error::Graph(format!(
                "a formation needs at least 2 agents (got {n})"
            )));
        }
        let mut lists: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
        let mut unit = true;
        for (k, &(i, j, w)) in edges.iter().enumerate() {
            if i >= n || j >= n {
                return Err(Error::Graph(format!(
                    "edge {} ({}, {}) names an agent outside 1..{n}",
                    k + 1,
                    i + 1,
                    j + 1
                )));
            }
            if i == j {
                return Err(Error::Graph(format!(
                    "edge {} is a self-loop at agent {}",
                    k + 1,
                    i + 1
                )));
            }
            if !(w.is_finite() && w > 0.0) {
                return Err(Error::Graph(format!(
                    "edge {} ({}, {}) has weight {w}; weights must be finite and > 0",
                    k + 1,
                    i + 1,
                    j + 1
                )));
            }
            if lists[i].iter().any(|&(m, _)| m == j) {
                return Err(Error::Graph(format!(
                    "edge {} ({}, {}) is listed twice",
                    k + 1,
                    i + 1,
                    j + 1
                )));
            }
            unit &= w == 1.0;
            lists[i].push((j, w));
            lists[j].push((i, w));
        }
        let mut start = Vec::with_capacity(n + 1);
        let mut adj = Vec::with_capacity(2 * edges.len());
        let mut degree = Vec::with_capacity(n);
        start.push(0);
        for mut l in lists {
            l.sort_by_key(|&(j, _)| j);
            degree.push(l.iter().map(|&(_, w)| w).sum());
            adj.extend(l);
            start.push(adj.len());
        }
        let g = Graph {
            n,
            kind,
            start,
            adj,
            degree,
            unit_weights: unit,
        };
        if let Some(comp) = g.unreached_agent() {
            return Err(Error::Graph(format!(
                "the graph is disconnected (λ2 = 0): agent {} cannot be reached from agent 1; \
                 formation control needs a connected graph",
                comp + 1
            )));
        }
        Ok(g)
    }

    /// Multiplies every edge weight by `w` (e.g. `3/N` normalizes a complete graph).
    pub fn scaled(mut self, w: f64) -> Result<Self> {
        if !(w.is_finite() && w > 0.0) {
            return Err(Error::Graph(format!("weight scale must be > 0 (got {w})")));
        }
        for a in &mut self.adj {
            a.1 *= w;
        }
        for d in &mut self.degree {
            *d *= w;
        }
        self.unit_weights &= w == 1.0;
        Ok(self)
    }

    /// Number of agents `N`.
    pub fn n(&self) -> usize {
        self.n
    }
    /// The family the graph was built from.
    pub fn kind(&self) -> GraphKind {
        self.kind
    }
    /// Number of undirected edges.
    pub fn n_edges(&self) -> usize {
        self.adj.len() / 2
    }
    /// Neighbours of agent `i` with their weights.
    pub fn neighbors(&self, i: usize) -> &[(usize, f64)] {
        &self.adj[self.start[i]..self.start[i + 1]]
    }
    /// Weighted degree `L_ii`.
    pub fn degree(&self, i: usize) -> f64 {
        self.degree[i]
    }
    /// Whether every pair of agents is adjacent (required by the closed-loop estimator).
    pub fn is_complete(&self) -> bool {
        (0..self.n).all(|i| self.neighbors(i).len() == self.n - 1)
    }

    /// `Some(w)` when the graph is complete with one common edge weight `w`:
    /// then `Σ_j L_ij v_j = w·(N·v_i − Σ_j v_j)`, an `O(N)` product.
    pub fn uniform_complete_weight(&self) -> Option<f64> {
        if !self.is_complete() {
            return None;
        }
        let w = self.adj[0].1;
        self.adj.iter().all(|&(_, x)| x == w).then_some(w)
    }

    fn unreached_agent(&self) -> Option<usize> {
        let mut seen = vec![false; self.n];
        let mut stack = vec![0];
        seen[0] = true;
        while let Some(i) = stack.pop() {
            for &(j, _) in self.neighbors(i) {
                if !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        seen.iter().position(|s| !s)
    }

    /// The dense Laplacian `L` (for small graphs, tests and checks).
    pub fn laplacian(&self) -> DMatrix<f64> {
        let mut l = DMatrix::zeros(self.n, self.n);
        for i in 0..self.n {
            l[(i, i)] = self.degree[i];
            for &(j, w) in self.neighbors(i) {
                l[(i, j)] -= w;
            }
        }
        l
    }

    /// `(λ2, λN)` of the Laplacian: closed forms for the unweighted families,
    /// a dense symmetric eigendecomposition otherwise.
    pub fn lambda2_lambda_n(&self) -> Result<(f64, f64)> {
        use std::f64::consts::PI;
        let n = self.n as f64;
        if self.unit_weights {
            match self.kind {
                GraphKind::Complete => return Ok((n, n)),
                GraphKind::Star => return Ok((1.0, n)),
                GraphKind::Path => {
                    return Ok((
                        2.0 - 2.0 * (PI / n).cos(),
                        2.0 - 2.0 * (PI * (n - 1.0) / n).cos(),
                    ))
                }
                GraphKind::Ring => {
                    let half = (self.n / 2) as f64;
                    return Ok((
                        2.0 - 2.0 * (2.0 * PI / n).cos(),
                        2.0 - 2.0 * (2.0 * PI * half / n).cos(),
                    ));
                }
                GraphKind::Edges => {}
            }
        }
        if self.n > 4000 {
            return Err(Error::Graph(format!(
                "λ2/λN of a general graph with {} agents needs a dense eigendecomposition; \
                 at most 4000 agents are supported for explicit edge lists",
                self.n
            )));
        }
        let eig = self.laplacian().symmetric_eigenvalues();
        let mut ev: Vec<f64> = eig.iter().copied().collect();
        ev.sort_by(|a, b| a.total_cmp(b));
        Ok((ev[1], ev[self.n - 1]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dense(g: &Graph) -> (f64, f64) {
        let mut ev: Vec<f64> = g
            .laplacian()
            .symmetric_eigenvalues()
            .iter()
            .copied()
            .collect();
        ev.sort_by(|a, b| a.total_cmp(b));
        (ev[1], ev[g.n() - 1])
    }

    #[test]
    fn closed_forms_match_dense_eigenvalues() {
        for n in [3, 4, 5, 8, 13] {
            for g in [
                Graph::complete(n).unwrap(),
                Graph::ring(n).unwrap(),
                Graph::path(n).unwrap(),
                Graph::star(n).unwrap(),
            ] {
                let (a, b) = g.lambda2_lambda_n().unwrap();
                let (c, d) = dense(&g);
                assert!(
                    (a - c).abs() < 1e-12 && (b - d).abs() < 1e-12,
                    "{:?} n={n}",
                    g.kind()
                );
            }
        }
    }

    #[test]
    fn paper_laplacian() {
        let g = Graph::complete(3).unwrap();
        let l = g.laplacian();
        let want = DMatrix::from_row_slice(3, 3, &[2., -1., -1., -1., 2., -1., -1., -1., 2.]);
        assert_eq!(l, want);
        assert_eq!(g.lambda2_lambda_n().unwrap(), (3.0, 3.0));
        assert!(g.is_complete());
        assert!(!Graph::ring(4).unwrap().is_complete());
    }

    #[test]
    fn disconnected_and_bad_edges_are_errors() {
        let e = Graph::from_edges(4, &[(0, 1), (2, 3)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("disconnected") && e.contains("agent 3"), "{e}");
        let e = Graph::from_edges(3, &[(0, 1), (1, 5)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("outside"), "{e}");
        let e = Graph::from_edges(3, &[(0, 1), (1, 1)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("self-loop"), "{e}");
        let e = Graph::from_edges(3, &[(0, 1), (1, 0), (1, 2)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("twice"), "{e}");
        assert!(Graph::complete(1).is_err());
    }

    #[test]
    fn weighted_graph_uses_dense_eigenvalues() {
        let g = Graph::complete(5).unwrap().scaled(0.6).unwrap();
        let (a, b) = g.lambda2_lambda_n().unwrap();
        assert!((a - 3.0).abs() < 1e-12 && (b - 3.0).abs() < 1e-12);
    }
}
