//! The SPMe Jacobian's shape and an O(n) solver for it.
//!
//! The Jacobian is "banded (bandwidth 2) plus low rank": tridiagonal particle blocks and a
//! pentadiagonal electrolyte block, plus a few dense rows and columns: the bulk stoichiometry
//! that sets D_s couples every node of a particle (rank 1 each), the core temperature enters
//! every Arrhenius factor (one dense column) and the heat source depends on every state (one
//! dense row). A dense LU would cost O(n³); written by hand here because neither nalgebra nor
//! faer ships a banded LU, and the Woodbury form below keeps a Newton solve O(n·k) — this is
//! what makes a 1 s step take microseconds.

/// Half bandwidth of the banded part.
pub const BW: usize = 2;
const W: usize = 2 * BW + 1;

/// J = B + Σ_k u_k v_kᵀ with B banded (offsets −2..=2) and k small.
#[derive(Clone, Debug)]
pub struct BandedLowRank {
    pub n: usize,
    /// band[i][BW + (j − i)] = B[i][j].
    pub band: Vec<[f64; W]>,
    /// Low-rank factors (u_k, v_k), each of length n.
    pub low_rank: Vec<(Vec<f64>, Vec<f64>)>,
    /// Start indices of diagonal blocks the band does not couple (plus n at the end); lets a
    /// solve with a right-hand side inside one block touch only that block.
    pub blocks: Vec<usize>,
}

impl BandedLowRank {
    pub fn zeros(n: usize, rank: usize) -> Self {
        Self {
            n,
            band: vec![[0.0; W]; n],
            low_rank: (0..rank).map(|_| (vec![0.0; n], vec![0.0; n])).collect(),
            blocks: vec![0, n],
        }
    }

    pub fn clear(&mut self) {
        for r in &mut self.band {
            *r = [0.0; W];
        }
        for (u, v) in &mut self.low_rank {
            u.iter_mut().for_each(|a| *a = 0.0);
            v.iter_mut().for_each(|a| *a = 0.0);
        }
    }

    /// Adds `value` at (i, j) of the banded part; |i − j| must be ≤ BW.
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, value: f64) {
        debug_assert!(i.abs_diff(j) <= BW, "({i},{j}) outside the band");
        self.band[i][(BW + j) - i] += value;
    }

    /// y = J x.
    pub fn matvec(&self, x: &[f64], y: &mut [f64]) {
        let n = self.n;
        for i in 0..n {
            let mut s = 0.0;
            let lo = i.saturating_sub(BW);
            let hi = (i + BW).min(n - 1);
            for j in lo..=hi {
                s += self.band[i][BW + j - i] * x[j];
            }
            y[i] = s;
        }
        for (u, v) in &self.low_rank {
            let d: f64 = v.iter().zip(x).map(|(a, b)| a * b).sum();
            if d != 0.0 {
                for i in 0..n {
                    y[i] += u[i] * d;
                }
            }
        }
    }

    /// Y = J X for X, Y row-major n × m (all columns in one pass).
    pub fn matmat_rows(&self, x: &[f64], y: &mut [f64], m: usize) {
        let n = self.n;
        y.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..n {
            let lo = i.saturating_sub(BW);
            let hi = (i + BW).min(n - 1);
            let (yi, xs) = (&mut y[i * m..(i + 1) * m], x);
            for j in lo..=hi {
                let a = self.band[i][BW + j - i];
                if a != 0.0 {
                    for (o, v) in yi.iter_mut().zip(&xs[j * m..(j + 1) * m]) {
                        *o += a * v;
                    }
                }
            }
        }
        let mut t = vec![0.0; m];
        for (u, v) in &self.low_rank {
            t.iter_mut().for_each(|a| *a = 0.0);
            for j in 0..n {
                if v[j] != 0.0 {
                    for (o, xv) in t.iter_mut().zip(&x[j * m..(j + 1) * m]) {
                        *o += v[j] * xv;
                    }
                }
            }
            for i in 0..n {
                if u[i] != 0.0 {
                    for (o, tv) in y[i * m..(i + 1) * m].iter_mut().zip(&t) {
                        *o += u[i] * tv;
                    }
                }
            }
        }
    }

    /// The dense matrix (tests, small problems).
    pub fn to_dense(&self) -> Vec<Vec<f64>> {
        let n = self.n;
        let mut a = vec![vec![0.0; n]; n];
        for i in 0..n {
            let lo = i.saturating_sub(BW);
            let hi = (i + BW).min(n - 1);
            for j in lo..=hi {
                a[i][j] += self.band[i][BW + j - i];
            }
        }
        for (u, v) in &self.low_rank {
            for i in 0..n {
                if u[i] != 0.0 {
                    for j in 0..n {
                        a[i][j] += u[i] * v[j];
                    }
                }
            }
        }
        a
    }
}

/// Factorisation of M = I − c·J for a [`BandedLowRank`] J (Woodbury identity around a banded
/// LU without pivoting; I − cB is diagonally dominant for the diffusion operators here).
#[derive(Clone, Debug, Default)]
pub struct ShiftedFactor {
    n: usize,
    /// LU of I − cB in band storage (L unit lower, stored below the diagonal).
    lu: Vec<[f64; W]>,
    /// Z_k = (I − cB)⁻¹ (c u_k).
    z: Vec<Vec<f64>>,
    v: Vec<Vec<f64>>,
    /// LU (with partial pivoting) of the capacitance matrix I − Vᵀ Z.
    cap: Vec<f64>,
    piv: Vec<usize>,
}

/// The shifted matrix is singular to working precision.
#[derive(Debug, Clone, Copy)]
pub struct Singular;

impl ShiftedFactor {
    /// Factorises I − c·J.
    pub fn factor(&mut self, j: &BandedLowRank, c: f64) -> Result<(), Singular> {
        let n = j.n;
        self.n = n;
        self.lu.clear();
        self.lu.extend(j.band.iter().map(|r| {
            let mut row = [0.0; W];
            for k in 0..W {
                row[k] = -c * r[k];
            }
            row[BW] += 1.0;
            row
        }));
        // banded Doolittle LU
        for k in 0..n {
            let piv = self.lu[k][BW];
            if !(piv.abs() > 1e-300) || !piv.is_finite() {
                return Err(Singular);
            }
            let imax = (k + BW).min(n - 1);
            for i in k + 1..=imax {
                let l = self.lu[i][BW + k - i] / piv;
                self.lu[i][BW + k - i] = l;
                if l != 0.0 {
                    let jmax = (k + BW).min(n - 1);
                    for jj in k + 1..=jmax {
                        let ukj = self.lu[k][BW + jj - k];
                        self.lu[i][BW + jj - i] -= l * ukj;
                    }
                }
            }
        }
        for r in &mut self.lu {
            r[BW] = 1.0 / r[BW];
        }
        let r = j.low_rank.len();
        self.z.resize(r, Vec::new());
        self.v.resize(r, Vec::new());
        for (k, (u, v)) in j.low_rank.iter().enumerate() {
            let z = &mut self.z[k];
            z.clear();
            z.extend(u.iter().map(|a| c * a));
            // solve only over the blocks that hold u's support (the band is block diagonal)
            let first = u.iter().position(|a| *a != 0.0).unwrap_or(0);
            let last = u.iter().rposition(|a| *a != 0.0).unwrap_or(0);
            let lo = j
                .blocks
                .iter()
                .rev()
                .find(|&&b| b <= first)
                .copied()
                .unwrap_or(0);
            let hi = j
                .blocks
                .iter()
                .find(|&&b| b > last)
                .copied()
                .unwrap_or(n)
                .min(n);
            if lo < hi {
                band_solve(&self.lu[lo..hi], &mut z[lo..hi]);
            }
            self.v[k].clear();
            self.v[k].extend_from_slice(v);
        }
        // capacitance matrix C = I − Vᵀ Z
        self.cap.clear();
        self.cap.resize(r * r, 0.0);
        for a in 0..r {
            for b in 0..r {
                let d: f64 = self.v[a].iter().zip(&self.z[b]).map(|(x, y)| x * y).sum();
                self.cap[a * r + b] = if a == b { 1.0 } else { 0.0 } - d;
            }
        }
        self.piv.clear();
        self.piv.extend(0..r);
        dense_lu(&mut self.cap, &mut self.piv, r)
    }

    /// Solves M x = b in place.
    pub fn solve(&self, b: &mut [f64]) {
        band_solve(&self.lu, b);
        let r = self.z.len();
        if r == 0 {
            return;
        }
        let mut t = [0.0f64; 8];
        let t = &mut t[..r];
        for a in 0..r {
            t[a] = self.v[a].iter().zip(b.iter()).map(|(x, y)| x * y).sum();
        }
        dense_solve(&self.cap, &self.piv, r, t);
        for a in 0..r {
            let s = t[a];
            if s != 0.0 {
                for (bi, zi) in b.iter_mut().zip(&self.z[a]) {
                    *bi += s * zi;
                }
            }
        }
    }
}

/// Forward and back substitution with the banded LU (the diagonal holds 1/U_ii after
/// factorisation, so the recurrence has no division).
/// Solves M X = B for m right-hand sides at once, B row-major n × m (row i holds the i-th
/// entry of every column): the inner loops run over columns, so they vectorise instead of
/// waiting on the recurrence of a single substitution.
impl ShiftedFactor {
    pub fn solve_rows(&self, b: &mut [f64], m: usize) {
        let n = self.n;
        debug_assert_eq!(b.len(), n * m);
        let lu = &self.lu;
        // forward substitution
        for i in 1..n {
            let (done, rest) = b.split_at_mut(i * m);
            let bi = &mut rest[..m];
            for (d, l) in [(2usize, lu[i][0]), (1, lu[i][1])] {
                if d <= i && l != 0.0 {
                    let bj = &done[(i - d) * m..(i - d + 1) * m];
                    for (x, y) in bi.iter_mut().zip(bj) {
                        *x -= l * y;
                    }
                }
            }
        }
        // back substitution
        for i in (0..n).rev() {
            let (head, tail) = b.split_at_mut((i + 1) * m);
            let bi = &mut head[i * m..];
            for (d, uu) in [(1usize, lu[i][3]), (2, lu[i][4])] {
                if i + d < n && uu != 0.0 {
                    let bj = &tail[(d - 1) * m..d * m];
                    for (x, y) in bi.iter_mut().zip(bj) {
                        *x -= uu * y;
                    }
                }
            }
            let inv = lu[i][BW];
            bi.iter_mut().for_each(|x| *x *= inv);
        }
        // Woodbury correction: X += Z C⁻¹ Vᵀ X
        let r = self.z.len();
        if r == 0 {
            return;
        }
        let mut t = vec![0.0; r * m];
        for a in 0..r {
            let ta = &mut t[a * m..(a + 1) * m];
            for i in 0..n {
                let v = self.v[a][i];
                if v != 0.0 {
                    for (x, y) in ta.iter_mut().zip(&b[i * m..(i + 1) * m]) {
                        *x += v * y;
                    }
                }
            }
        }
        let mut col = [0.0f64; 8];
        for c in 0..m {
            for a in 0..r {
                col[a] = t[a * m + c];
            }
            dense_solve(&self.cap, &self.piv, r, &mut col[..r]);
            for a in 0..r {
                t[a * m + c] = col[a];
            }
        }
        for i in 0..n {
            let bi = &mut b[i * m..(i + 1) * m];
            for a in 0..r {
                let z = self.z[a][i];
                if z != 0.0 {
                    for (x, y) in bi.iter_mut().zip(&t[a * m..(a + 1) * m]) {
                        *x += z * y;
                    }
                }
            }
        }
    }
}

fn band_solve(lu: &[[f64; W]], b: &mut [f64]) {
    let n = lu.len();
    if n == 0 {
        return;
    }
    if n > 1 {
        b[1] -= lu[1][1] * b[0];
    }
    for i in 2..n {
        let r = &lu[i];
        b[i] -= r[0] * b[i - 2] + r[1] * b[i - 1];
    }
    b[n - 1] *= lu[n - 1][BW];
    if n > 1 {
        b[n - 2] = (b[n - 2] - lu[n - 2][3] * b[n - 1]) * lu[n - 2][BW];
    }
    for i in (0..n.saturating_sub(2)).rev() {
        let r = &lu[i];
        b[i] = (b[i] - r[3] * b[i + 1] - r[4] * b[i + 2]) * r[BW];
    }
}

fn dense_lu(a: &mut [f64], piv: &mut [usize], n: usize) -> Result<(), Singular> {
    for k in 0..n {
        let mut p = k;
        for i in k + 1..n {
            if a[i * n + k].abs() > a[p * n + k].abs() {
                p = i;
            }
        }
        if !(a[p * n + k].abs() > 1e-300) {
            return Err(Singular);
        }
        if p != k {
            for j in 0..n {
                a.swap(k * n + j, p * n + j);
            }
            piv.swap(k, p);
        }
        for i in k + 1..n {
            let l = a[i * n + k] / a[k * n + k];
            a[i * n + k] = l;
            for j in k + 1..n {
                a[i * n + j] -= l * a[k * n + j];
            }
        }
    }
    Ok(())
}

fn dense_solve(a: &[f64], piv: &[usize], n: usize, b: &mut [f64]) {
    let mut x = [0.0f64; 8];
    for i in 0..n {
        x[i] = b[piv[i]];
    }
    for i in 0..n {
        for j in 0..i {
            x[i] -= a[i * n + j] * x[j];
        }
    }
    for i in (0..n).rev() {
        for j in i + 1..n {
            x[i] -= a[i * n + j] * x[j];
        }
        x[i] /= a[i * n + i];
    }
    b[..n].copy_from_slice(&x[..n]);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn woodbury_solve_matches_dense_residual() {
        let n = 17;
        let mut j = BandedLowRank::zeros(n, 3);
        for i in 0..n {
            for d in 0..W {
                let col = i as isize + d as isize - BW as isize;
                if col >= 0 && (col as usize) < n {
                    j.band[i][d] =
                        ((i * 7 + d * 3) % 5) as f64 - 2.0 - if d == BW { 6.0 } else { 0.0 };
                }
            }
        }
        for (k, (u, v)) in j.low_rank.iter_mut().enumerate() {
            for i in 0..n {
                u[i] = ((i + k) % 3) as f64 * 0.3;
                v[i] = ((i * (k + 2)) % 4) as f64 * 0.2 - 0.3;
            }
        }
        let c = 0.7;
        let mut f = ShiftedFactor::default();
        f.factor(&j, c).unwrap();
        let b: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
        let mut x = b.clone();
        f.solve(&mut x);
        // several right-hand sides at once give the same answer
        let m = 3;
        let mut rows = vec![0.0; n * m];
        for i in 0..n {
            for c in 0..m {
                rows[i * m + c] = b[i] * (c as f64 + 1.0);
            }
        }
        f.solve_rows(&mut rows, m);
        for i in 0..n {
            for c in 0..m {
                assert!(
                    (rows[i * m + c] - x[i] * (c as f64 + 1.0)).abs() < 1e-12 * (1.0 + x[i].abs())
                );
            }
        }
        let a = j.to_dense();
        for i in 0..n {
            let mut s = x[i];
            for jj in 0..n {
                s -= c * a[i][jj] * x[jj];
            }
            assert!((s - b[i]).abs() < 1e-10, "row {i}: {s} vs {}", b[i]);
        }
    }
}
