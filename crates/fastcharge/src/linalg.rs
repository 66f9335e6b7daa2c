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
/// Entries per band row.
pub const W: usize = 2 * BW + 1;

/// Adds `value` at (i, j) of a band (rows of `W` entries); |i − j| must be ≤ BW.
#[inline]
pub fn band_add(band: &mut [[f64; W]], i: usize, j: usize, value: f64) {
    debug_assert!(i.abs_diff(j) <= BW, "({i},{j}) outside the band");
    band[i][(BW + j) - i] += value;
}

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
    /// Where known from the structure, the index ranges [lo, hi) outside which u_k and v_k are
    /// zero (spares the factorisation a search for them).
    pub supports: Vec<Option<[(usize, usize); 2]>>,
}

impl BandedLowRank {
    pub fn zeros(n: usize, rank: usize) -> Self {
        Self {
            n,
            band: vec![[0.0; W]; n],
            low_rank: (0..rank).map(|_| (vec![0.0; n], vec![0.0; n])).collect(),
            blocks: vec![0, n],
            supports: vec![None; rank],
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
        band_add(&mut self.band, i, j, value);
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
///
/// Only the low-rank terms with a nonzero u and v enter, and each keeps the index range its
/// z and v are nonzero on: a particle's rank-1 term lives in its own block and the
/// temperature column's v is one entry, so the capacitance matrix and the correction of a
/// solve touch a few entries instead of r² full-length dot products.
#[derive(Clone, Debug, Default)]
pub struct ShiftedFactor {
    n: usize,
    /// LU of I − cB in band storage (L unit lower, stored below the diagonal).
    lu: Vec<[f64; W]>,
    /// Z_k = (I − cB)⁻¹ (c u_k) for the active terms.
    z: Vec<Vec<f64>>,
    v: Vec<Vec<f64>>,
    /// Index ranges holding z_k's and v_k's nonzeros.
    z_range: Vec<(usize, usize)>,
    v_range: Vec<(usize, usize)>,
    /// LU (with partial pivoting) of the capacitance matrix I − Vᵀ Z.
    cap: Vec<f64>,
    piv: Vec<usize>,
}

/// Index range [first, last + 1) of the nonzeros of `a` within `hint` (None when all are
/// zero).
fn support(a: &[f64], hint: Option<(usize, usize)>) -> Option<(usize, usize)> {
    // all-zero terms are common (a constant D_s, no heat row when isothermal): a branch-free
    // pass that vectorises tells them apart before the searches from either end
    let (lo, hi) = hint.unwrap_or((0, a.len()));
    if !a[lo..hi].iter().fold(false, |any, x| any | (*x != 0.0)) {
        return None;
    }
    if hint.is_some() {
        return Some((lo, hi));
    }
    let first = a.iter().position(|x| *x != 0.0)?;
    let last = a.iter().rposition(|x| *x != 0.0)?;
    Some((first, last + 1))
}

/// The shifted matrix is singular to working precision.
#[derive(Debug, Clone, Copy)]
pub struct Singular;

impl ShiftedFactor {
    /// Factorises I − c·J.
    pub fn factor(&mut self, j: &BandedLowRank, c: f64) -> Result<(), Singular> {
        let n = j.n;
        self.n = n;
        // banded Doolittle LU of I − cB, row by row (left-looking: each row takes the updates
        // of the two rows above it, whose pivots and U entries ride in registers). Stored: L
        // below the diagonal, 1/U_ii on it and U's off-diagonals divided by U_ii, so the back
        // substitution's recurrence is one multiply and one subtract per row.
        self.lu.clear();
        self.lu.resize(n, [0.0; W]);
        // (1/U_kk, U_k,k+1, U_k,k+2) of rows i − 2 and i − 1
        let mut prev2 = (0.0, 0.0, 0.0);
        let mut prev1 = (0.0, 0.0, 0.0);
        for (i, (row, out)) in j.band.iter().zip(self.lu.iter_mut()).enumerate() {
            let mut a = [0.0; W];
            for k in 0..W {
                a[k] = -c * row[k];
            }
            a[BW] += 1.0;
            let l0 = if i >= 2 { a[0] * prev2.0 } else { 0.0 };
            a[1] -= l0 * prev2.1;
            a[2] -= l0 * prev2.2;
            let l1 = if i >= 1 { a[1] * prev1.0 } else { 0.0 };
            a[2] -= l1 * prev1.1;
            a[3] -= l1 * prev1.2;
            let piv = a[BW];
            if !(piv.abs() > 1e-300) || !piv.is_finite() {
                return Err(Singular);
            }
            let inv = 1.0 / piv;
            *out = [l0, l1, inv, a[3] * inv, a[4] * inv];
            prev2 = prev1;
            prev1 = (inv, a[3], a[4]);
        }
        self.z_range.clear();
        self.v_range.clear();
        for (k, (u, v)) in j.low_rank.iter().enumerate() {
            let hint = j.supports.get(k).copied().flatten();
            let (Some((first, last)), Some(vr)) = (
                support(u, hint.map(|h| h[0])),
                support(v, hint.map(|h| h[1])),
            ) else {
                continue;
            };
            // z = (I − cB)⁻¹ c u is nonzero only on the band's blocks that hold u's support
            let lo = j.blocks.iter().rev().find(|&&b| b <= first).copied();
            let hi = j.blocks.iter().find(|&&b| b >= last).copied();
            let (lo, hi) = (lo.unwrap_or(0), hi.unwrap_or(n).min(n));
            // the buffers are kept between factorisations (no allocation on the hot path)
            let k = self.z_range.len();
            if self.z.len() == k {
                self.z.push(Vec::new());
                self.v.push(Vec::new());
            }
            // z and v are read only inside their ranges, so only those entries are written
            let z = &mut self.z[k];
            z.resize(n, 0.0);
            for i in lo..hi {
                z[i] = c * u[i];
            }
            // the band does not couple its blocks: solve only those that hold a nonzero of u
            // (a side reaction's term touches the negative particle's surface row and its own
            // state, not the blocks between)
            for w in j.blocks.windows(2) {
                let (b0, b1) = (w[0].max(lo), w[1].min(hi));
                if b0 < b1 && z[b0..b1].iter().any(|x| *x != 0.0) {
                    band_solve(&self.lu[b0..b1], &mut z[b0..b1]);
                }
            }
            let vk = &mut self.v[k];
            vk.resize(n, 0.0);
            vk[vr.0..vr.1].copy_from_slice(&v[vr.0..vr.1]);
            self.z_range.push((lo, hi));
            self.v_range.push(vr);
        }
        // capacitance matrix C = I − Vᵀ Z, each product over the overlap of the supports
        let r = self.z_range.len();
        self.cap.clear();
        self.cap.resize(r * r, 0.0);
        for a in 0..r {
            for b in 0..r {
                let lo = self.v_range[a].0.max(self.z_range[b].0);
                let hi = self.v_range[a].1.min(self.z_range[b].1);
                let d: f64 = if lo < hi {
                    self.v[a][lo..hi]
                        .iter()
                        .zip(&self.z[b][lo..hi])
                        .map(|(x, y)| x * y)
                        .sum()
                } else {
                    0.0
                };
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
        let r = self.z_range.len();
        if r == 0 {
            return;
        }
        let mut t = [0.0f64; 8];
        let t = &mut t[..r];
        for a in 0..r {
            let (lo, hi) = self.v_range[a];
            t[a] = self.v[a][lo..hi]
                .iter()
                .zip(&b[lo..hi])
                .map(|(x, y)| x * y)
                .sum();
        }
        dense_solve(&self.cap, &self.piv, r, t);
        for a in 0..r {
            let s = t[a];
            let (lo, hi) = self.z_range[a];
            if s != 0.0 {
                for (bi, zi) in b[lo..hi].iter_mut().zip(&self.z[a][lo..hi]) {
                    *bi += s * zi;
                }
            }
        }
    }
}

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
        // back substitution (U's off-diagonals are stored divided by its diagonal)
        for i in (0..n).rev() {
            let (head, tail) = b.split_at_mut((i + 1) * m);
            let bi = &mut head[i * m..];
            let inv = lu[i][BW];
            bi.iter_mut().for_each(|x| *x *= inv);
            for (d, uu) in [(1usize, lu[i][3]), (2, lu[i][4])] {
                if i + d < n && uu != 0.0 {
                    let bj = &tail[(d - 1) * m..d * m];
                    for (x, y) in bi.iter_mut().zip(bj) {
                        *x -= uu * y;
                    }
                }
            }
        }
        // Woodbury correction: X += Z C⁻¹ Vᵀ X
        let r = self.z_range.len();
        if r == 0 {
            return;
        }
        let mut t = vec![0.0; r * m];
        for a in 0..r {
            let ta = &mut t[a * m..(a + 1) * m];
            let (lo, hi) = self.v_range[a];
            for i in lo..hi {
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
        for a in 0..r {
            let (lo, hi) = self.z_range[a];
            for i in lo..hi {
                let z = self.z[a][i];
                if z != 0.0 {
                    let bi = &mut b[i * m..(i + 1) * m];
                    for (x, y) in bi.iter_mut().zip(&t[a * m..(a + 1) * m]) {
                        *x += z * y;
                    }
                }
            }
        }
    }
}

/// Forward and back substitution with the banded LU. The diagonal holds 1/U_ii and U's
/// off-diagonals are divided by U_ii, and each row subtracts its older neighbour first, so the
/// loop-carried chain of a row is one multiply and one subtract (the recurrence, not the
/// arithmetic, bounds this loop).
fn band_solve(lu: &[[f64; W]], b: &mut [f64]) {
    let n = lu.len().min(b.len());
    if n == 0 {
        return;
    }
    // the two previous results ride in registers, not through a store and a reload
    let (mut x2, mut x1) = (0.0, b[0]);
    for i in 1..n {
        let r = &lu[i];
        let xi = (b[i] - r[0] * x2) - r[1] * x1;
        b[i] = xi;
        (x2, x1) = (x1, xi);
    }
    let (mut x2, mut x1) = (0.0, 0.0);
    for i in (0..n).rev() {
        let r = &lu[i];
        let xi = (b[i] * r[BW] - r[4] * x2) - r[3] * x1;
        b[i] = xi;
        (x2, x1) = (x1, xi);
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
