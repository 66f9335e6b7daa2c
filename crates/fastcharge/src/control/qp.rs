//! Dense convex QP min ½ xᵀHx + gᵀx s.t. A x ≤ b, solved by clarabel (interior point).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};

/// A dense QP; H symmetric positive semidefinite (n × n, row-major), A (m × n, row-major).
#[derive(Clone, Debug, Default)]
pub struct DenseQp {
    pub n: usize,
    pub h: Vec<f64>,
    pub g: Vec<f64>,
    pub a: Vec<f64>,
    pub b: Vec<f64>,
}

/// Solution and solver report.
#[derive(Clone, Debug)]
pub struct QpSolution {
    pub x: Vec<f64>,
    pub iterations: u32,
    pub solved: bool,
    pub status: String,
}

impl DenseQp {
    pub fn new(n: usize) -> Self {
        Self {
            n,
            h: vec![0.0; n * n],
            g: vec![0.0; n],
            a: Vec::new(),
            b: Vec::new(),
        }
    }

    /// Adds the row a·x ≤ b.
    pub fn push_row(&mut self, row: &[f64], b: f64) {
        debug_assert_eq!(row.len(), self.n);
        self.a.extend_from_slice(row);
        self.b.push(b);
    }

    /// Adds lo ≤ x_j ≤ hi.
    pub fn push_bounds(&mut self, j: usize, lo: f64, hi: f64) {
        let mut r = vec![0.0; self.n];
        r[j] = 1.0;
        self.push_row(&r, hi);
        r[j] = -1.0;
        self.push_row(&r, -lo);
    }

    pub fn rows(&self) -> usize {
        self.b.len()
    }

    fn csc(rows: usize, cols: usize, dense: &[f64], upper_only: bool) -> CscMatrix<f64> {
        let mut colptr = Vec::with_capacity(cols + 1);
        let mut rowval = Vec::new();
        let mut nzval = Vec::new();
        colptr.push(0);
        for c in 0..cols {
            let rmax = if upper_only { (c + 1).min(rows) } else { rows };
            for r in 0..rmax {
                let v = dense[r * cols + c];
                if v != 0.0 {
                    rowval.push(r);
                    nzval.push(v);
                }
            }
            colptr.push(rowval.len());
        }
        CscMatrix::new(rows, cols, colptr, rowval, nzval)
    }

    /// Solves with clarabel; `solved` is false for anything but (almost) solved.
    pub fn solve(&self) -> Result<QpSolution, String> {
        let n = self.n;
        let m = self.rows();
        let p = Self::csc(n, n, &self.h, true);
        let a = Self::csc(m, n, &self.a, false);
        let settings = DefaultSettings::<f64> {
            verbose: false,
            max_iter: 100,
            ..Default::default()
        };
        let cones = [NonnegativeConeT(m)];
        let mut s = DefaultSolver::new(&p, &self.g, &a, &self.b, &cones, settings)
            .map_err(|e| format!("QP setup: {e:?}"))?;
        s.solve();
        let st = s.solution.status;
        let solved = matches!(st, SolverStatus::Solved | SolverStatus::AlmostSolved)
            && s.solution.x.iter().all(|v| v.is_finite());
        Ok(QpSolution {
            x: s.solution.x.clone(),
            iterations: s.solution.iterations,
            solved,
            status: format!("{st:?}"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min (x0 − 1)² + (x1 − 2)² s.t. x0 + x1 ≤ 2, x ≥ 0: optimum (0.5, 1.5).
    #[test]
    fn known_optimum() {
        let mut q = DenseQp::new(2);
        q.h = vec![2.0, 0.0, 0.0, 2.0];
        q.g = vec![-2.0, -4.0];
        q.push_row(&[1.0, 1.0], 2.0);
        q.push_bounds(0, 0.0, 10.0);
        q.push_bounds(1, 0.0, 10.0);
        let s = q.solve().unwrap();
        assert!(s.solved, "{}", s.status);
        assert!(
            (s.x[0] - 0.5).abs() < 1e-6 && (s.x[1] - 1.5).abs() < 1e-6,
            "{:?}",
            s.x
        );
    }
}
