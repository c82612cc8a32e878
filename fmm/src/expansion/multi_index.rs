//! Tables of multi-indices of order ≤ p in graded order, with the index arithmetic every operator
//! needs: idx(k), idx(k − e_i), idx(a + b), and the monomials y^k/k!.

/// Marker for "no such index".
pub const NONE: u32 = u32::MAX;

/// One step of the recurrences over k (|k| ≥ 1), with i = `dir`:
/// value\[k\] = f(value\[k − e_i\]) + (k_i − 1)·g(value\[k − 2e_i\]). A missing k − 2e_i points at entry 0
/// with a zero coefficient, so the inner loops need no branch.
#[derive(Clone, Copy, Debug, Default)]
pub struct Step {
    /// Direction i.
    pub dir: u32,
    /// idx(k − e_i).
    pub j1: u32,
    /// idx(k − 2e_i), or 0 when k_i < 2.
    pub j2: u32,
    /// k_i.
    pub kd: f64,
    /// k_i − 1, or 0 when k_i < 2.
    pub km1: f64,
    /// 1 / k_i.
    pub inv_kd: f64,
}

/// A maximal run of consecutive multi-indices whose recurrence [`Step`]s share the direction and
/// step through consecutive idx(k − e_i) (and consecutive idx(k − 2e_i), or have none): in graded
/// order the indices of degree d with k_x ≥ 1 map onto all of degree d − 1 in order, and so on per
/// direction, so a degree is covered by three runs (x, y, z). The recurrences then run as contiguous,
/// vectorisable loops instead of gathers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Run {
    /// First index k of the run.
    pub start: u32,
    /// Number of indices.
    pub len: u32,
    /// Direction i.
    pub dir: u32,
    /// idx(k − e_i) of the first index.
    pub j1: u32,
    /// idx(k − 2e_i) of the first index; indices without k − 2e_i (zero coefficient) read a
    /// stand-in of lower degree.
    pub j2: u32,
}

/// Number of multi-indices with |k| ≤ p: (p+1)(p+2)(p+3)/6.
pub const fn n_coefficients(p: usize) -> usize {
    (p + 1) * (p + 2) * (p + 3) / 6
}

/// Precomputed multi-index tables for expansions of order ≤ p.
#[derive(Clone, Debug)]
pub struct MultiIndexTable {
    order: usize,
    /// The multi-indices in graded order.
    indices: Vec<[u8; 3]>,
    /// For |k| ≥ 1: the direction i used by the recurrences (a component with k_i ≥ 1).
    dir: Vec<u8>,
    /// idx(k − e_dir).
    down1: Vec<u32>,
    /// idx(k − 2 e_dir) or NONE.
    down2: Vec<u32>,
    /// The recurrence of `down`, packed for the derivative-tensor and monomial inner loops.
    steps: Vec<Step>,
    /// k_i − 1 of each step (0 without k − 2e_i), contiguous for the run loops.
    km1: Vec<f64>,
    /// 1/k_i of each step (0 at k = 0), contiguous for the run loops.
    inv_kd: Vec<f64>,
    /// The steps of indices 1.. as [`Run`]s in index order.
    runs: Vec<Run>,
    /// `runs_to_degree[d]`: the number of runs covering the indices of degree ≤ d.
    runs_to_degree: Vec<usize>,
    /// idx(k + e_d) for d = 0..3, or NONE when |k| = p.
    up: Vec<[u32; 3]>,
    /// Flattened idx(a + b): for each a, the b's with |b| ≤ p − |a| (a prefix), starting at `sum_offset[a]`.
    sum_idx: Vec<u32>,
    sum_offset: Vec<usize>,
    /// The harmonic subset: indices with k_x ≤ 1, in graded order ((d + 1)² of degree ≤ d).
    harmonic: Vec<u32>,
    /// For each harmonic a (by position): idx(a + b) for the harmonic b with |b| ≤ p − |a| (a
    /// prefix of the harmonic list), flattened, starting at `harmonic_sum_offset[a]`.
    harmonic_sum_idx: Vec<u32>,
    harmonic_sum_offset: Vec<usize>,
    /// (k, idx(k − 2e_x + 2e_y), idx(k − 2e_x + 2e_z)) for every k with k_x ≥ 2, in order of
    /// decreasing k_x: the fold of a multipole onto the harmonic subset (and, reversed, the
    /// completion of a harmonic local).
    trace_steps: Vec<[u32; 3]>,
}

impl MultiIndexTable {
    /// Builds the tables for order p.
    pub fn new(p: usize) -> Self {
        let n = n_coefficients(p);
        let mut indices = Vec::with_capacity(n);
        for deg in 0..=p {
            for k1 in (0..=deg).rev() {
                for k2 in (0..=deg - k1).rev() {
                    indices.push([k1 as u8, k2 as u8, (deg - k1 - k2) as u8]);
                }
            }
        }
        let lookup = |k: [usize; 3]| -> u32 { index_of(k).map_or(NONE, |i| if i < n { i as u32 } else { NONE }) };
        let mut dir = vec![0u8; n];
        let mut down1 = vec![NONE; n];
        let mut down2 = vec![NONE; n];
        let mut up = vec![[NONE; 3]; n];
        for (i, k) in indices.iter().enumerate() {
            let k = [k[0] as usize, k[1] as usize, k[2] as usize];
            if let Some(d) = (0..3).find(|&d| k[d] > 0) {
                dir[i] = d as u8;
                let mut k1 = k;
                k1[d] -= 1;
                down1[i] = lookup(k1);
                if k1[d] > 0 {
                    k1[d] -= 1;
                    down2[i] = lookup(k1);
                }
            }
            for d in 0..3 {
                let mut kp = k;
                kp[d] += 1;
                up[i][d] = lookup(kp);
            }
        }
        let steps: Vec<Step> = (0..n)
            .map(|i| {
                let d = dir[i] as usize;
                let kd = indices[i][d] as f64;
                let (j2, c2) = if down2[i] == NONE {
                    (0, 0.0)
                } else {
                    (down2[i], kd - 1.0)
                };
                Step {
                    dir: d as u32,
                    j1: down1[i].min(n as u32 - 1),
                    j2,
                    kd,
                    km1: c2,
                    inv_kd: if kd > 0.0 { 1.0 / kd } else { 0.0 },
                }
            })
            .collect();
        let steps: Vec<Step> = steps;
        let runs = runs_of(&steps, |i| {
            let d = (0..=p).find(|&d| i < n_coefficients(d)).unwrap_or(p);
            if d == 0 { 0 } else { n_coefficients(d - 1) }
        });
        let runs_to_degree = (0..=p)
            .map(|d| {
                runs.iter()
                    .take_while(|r| (r.start as usize) < n_coefficients(d))
                    .count()
            })
            .collect();
        let km1 = steps.iter().map(|s| s.km1).collect();
        let inv_kd = steps.iter().map(|s| s.inv_kd).collect();
        let mut sum_idx = Vec::new();
        let mut sum_offset = Vec::with_capacity(n);
        for a in &indices {
            sum_offset.push(sum_idx.len());
            let deg_a = (a[0] + a[1] + a[2]) as usize;
            for b in &indices[..n_coefficients(p - deg_a)] {
                sum_idx.push(lookup([
                    (a[0] + b[0]) as usize,
                    (a[1] + b[1]) as usize,
                    (a[2] + b[2]) as usize,
                ]));
            }
        }
        let harmonic: Vec<u32> = (0..n as u32).filter(|&i| indices[i as usize][0] <= 1).collect();
        let harmonic_degree = |i: usize| {
            let k = indices[harmonic[i] as usize];
            (k[0] + k[1] + k[2]) as usize
        };
        let mut harmonic_sum_idx = Vec::new();
        let mut harmonic_sum_offset = Vec::with_capacity(harmonic.len());
        for (i, &a) in harmonic.iter().enumerate() {
            harmonic_sum_offset.push(harmonic_sum_idx.len());
            let a = indices[a as usize];
            let keep = (p - harmonic_degree(i) + 1).pow(2);
            for &b in &harmonic[..keep] {
                let b = indices[b as usize];
                harmonic_sum_idx.push(lookup([
                    (a[0] + b[0]) as usize,
                    (a[1] + b[1]) as usize,
                    (a[2] + b[2]) as usize,
                ]));
            }
        }
        let mut trace_steps: Vec<[u32; 3]> = (0..n)
            .filter(|&i| indices[i][0] >= 2)
            .map(|i| {
                let k = indices[i].map(usize::from);
                let y = lookup([k[0] - 2, k[1] + 2, k[2]]);
                let z = lookup([k[0] - 2, k[1], k[2] + 2]);
                [i as u32, y, z]
            })
            .collect();
        trace_steps.sort_by_key(|t| (std::cmp::Reverse(indices[t[0] as usize][0]), t[0]));
        Self {
            order: p,
            indices,
            dir,
            down1,
            down2,
            steps,
            km1,
            inv_kd,
            runs,
            runs_to_degree,
            up,
            sum_idx,
            sum_offset,
            harmonic,
            harmonic_sum_idx,
            harmonic_sum_offset,
            trace_steps,
        }
    }

    /// Number of harmonic coefficients (k_x ≤ 1) of degree ≤ p: (p + 1)².
    pub fn harmonic_len(&self) -> usize {
        self.harmonic.len()
    }

    /// The full index of each harmonic coefficient, in graded order.
    pub fn harmonic_indices(&self) -> &[u32] {
        &self.harmonic
    }

    /// For harmonic position `a`: idx(a + b) (full) for the harmonic b with |b| ≤ p − |a|, in
    /// harmonic order of b.
    #[inline]
    pub fn harmonic_sums(&self, a: usize) -> &[u32] {
        let start = self.harmonic_sum_offset[a];
        let end = self
            .harmonic_sum_offset
            .get(a + 1)
            .copied()
            .unwrap_or(self.harmonic_sum_idx.len());
        &self.harmonic_sum_idx[start..end]
    }

    /// (k, idx(k − 2e_x + 2e_y), idx(k − 2e_x + 2e_z)) for k_x ≥ 2, by decreasing k_x.
    pub fn trace_steps(&self) -> &[[u32; 3]] {
        &self.trace_steps
    }

    /// The order p.
    pub fn order(&self) -> usize {
        self.order
    }

    /// Number of coefficients, n_coefficients(p).
    pub fn len(&self) -> usize {
        self.indices.len()
    }

    /// Always false (order 0 has one coefficient).
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    /// The multi-index at position `i`.
    pub fn multi_index(&self, i: usize) -> [usize; 3] {
        let k = self.indices[i];
        [k[0] as usize, k[1] as usize, k[2] as usize]
    }

    /// |k| of the multi-index at position `i`.
    pub fn degree(&self, i: usize) -> usize {
        let k = self.indices[i];
        (k[0] + k[1] + k[2]) as usize
    }

    /// Position of multi-index k, if |k| ≤ p.
    pub fn index(&self, k: [usize; 3]) -> Option<usize> {
        index_of(k).filter(|&i| i < self.len())
    }

    /// idx(a + b) for every b with |b| ≤ p − |a|, in graded order of b.
    #[inline]
    pub fn sums(&self, a: usize) -> &[u32] {
        let start = self.sum_offset[a];
        let len = n_coefficients(self.order - self.degree(a));
        &self.sum_idx[start..start + len]
    }

    /// idx(k + e_d) for d = 0, 1, 2 (NONE beyond order p).
    #[inline]
    pub fn up(&self, i: usize) -> [u32; 3] {
        self.up[i]
    }

    /// Recurrence data for |k| ≥ 1: (direction i, idx(k − e_i), idx(k − 2e_i) or NONE, k_i).
    #[inline]
    pub fn down(&self, i: usize) -> (usize, usize, u32, usize) {
        let d = self.dir[i] as usize;
        (d, self.down1[i] as usize, self.down2[i], self.indices[i][d] as usize)
    }

    /// The packed recurrence steps, one per coefficient (entry 0 unused).
    #[inline]
    pub fn steps(&self) -> &[Step] {
        &self.steps
    }

    /// The recurrence runs covering the indices 1..n_coefficients(`degree`) (`degree` ≤ p).
    #[inline]
    pub fn runs(&self, degree: usize) -> &[Run] {
        &self.runs[..self.runs_to_degree[degree]]
    }

    /// k_i − 1 per index (0 where there is no k − 2e_i), aligned with the indices.
    #[inline]
    pub fn km1(&self) -> &[f64] {
        &self.km1
    }

    /// Writes y^k / k! for every |k| ≤ `degree` into `out` (a prefix of the table's order).
    ///
    /// Recurrence: y^k/k! = (y_i / k_i) · y^(k−e_i)/(k−e_i)!, run by run.
    pub fn scaled_monomials_into(&self, y: [f64; 3], degree: usize, out: &mut [f64]) {
        out[0] = 1.0;
        for r in self.runs(degree) {
            let (start, len) = (r.start as usize, r.len as usize);
            let (done, rest) = out.split_at_mut(start);
            let from = &done[r.j1 as usize..r.j1 as usize + len];
            let yi = y[r.dir as usize];
            for ((o, &f), &w) in rest[..len].iter_mut().zip(from).zip(&self.inv_kd[start..start + len]) {
                *o = f * yi * w;
            }
        }
    }
}

/// Groups steps 1.. into maximal [`Run`]s (see there). An index without k − 2e_i (k_i − 1 = 0)
/// takes the run's next j2 as a stand-in: its coefficient is zero, and the stand-in lies below the
/// run's degree, where the recurrences' inputs are finite.
fn runs_of(steps: &[Step], degree_start: impl Fn(usize) -> usize) -> Vec<Run> {
    struct Open {
        run: Run,
        j2: Option<u32>,
    }
    let close = |o: Open| Run {
        j2: o.j2.unwrap_or(o.run.j1),
        ..o.run
    };
    let mut runs = Vec::new();
    let mut open: Option<Open> = None;
    for (i, s) in steps.iter().enumerate().skip(1) {
        let own_j2 = (s.km1 > 0.0).then_some(s.j2);
        if let Some(o) = open.as_mut() {
            let offset = i as u32 - o.run.start;
            let limit = degree_start(o.run.start as usize) as u32;
            let j2 = match (o.j2, own_j2) {
                (Some(b), Some(j)) => (b + offset == j).then_some(Some(b)),
                (None, Some(j)) => j.checked_sub(offset).map(Some),
                (b, None) => Some(b),
            };
            let fits = |b: Option<u32>| b.is_none_or(|b| b + offset < limit);
            if let Some(j2) = j2.filter(|&b| fits(b))
                && o.run.dir == s.dir
                && o.run.j1 + offset == s.j1
                && degree_start(i) == limit as usize
            {
                o.run.len += 1;
                o.j2 = j2;
                continue;
            }
        }
        if let Some(o) = open.take() {
            runs.push(close(o));
        }
        open = Some(Open {
            run: Run {
                start: i as u32,
                len: 1,
                dir: s.dir,
                j1: s.j1,
                j2: NONE,
            },
            j2: own_j2,
        });
    }
    runs.extend(open.map(close));
    runs
}

/// Position of k in graded order: offset of its degree plus its rank within the degree.
fn index_of(k: [usize; 3]) -> Option<usize> {
    let deg = k[0] + k[1] + k[2];
    let before_degree = n_coefficients(deg) - (deg + 1) * (deg + 2) / 2;
    // Within a degree, k1 runs from deg down to 0 and, for each, k2 from deg − k1 down to 0.
    let k1 = k[0];
    let rows_before: usize = (k1 + 1..=deg).map(|j| deg - j + 1).sum();
    Some(before_degree + rows_before + (deg - k1 - k[1]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_round_trip_and_graded_order() {
        let t = MultiIndexTable::new(9);
        assert_eq!(t.len(), n_coefficients(9));
        for i in 0..t.len() {
            assert_eq!(t.index(t.multi_index(i)), Some(i));
            if i > 0 {
                assert!(t.degree(i) >= t.degree(i - 1));
            }
        }
        assert_eq!(t.index([10, 0, 0]), None);
    }

    #[test]
    fn sums_and_up_are_consistent() {
        let t = MultiIndexTable::new(7);
        for a in 0..t.len() {
            let ka = t.multi_index(a);
            for (b, &s) in t.sums(a).iter().enumerate() {
                let kb = t.multi_index(b);
                let ks = t.multi_index(s as usize);
                assert_eq!(ks, [ka[0] + kb[0], ka[1] + kb[1], ka[2] + kb[2]]);
            }
            for d in 0..3 {
                let u = t.up(a)[d];
                if t.degree(a) < 7 {
                    let mut k = ka;
                    k[d] += 1;
                    assert_eq!(t.multi_index(u as usize), k);
                } else {
                    assert_eq!(u, NONE);
                }
            }
        }
    }

    #[test]
    fn runs_cover_every_step_contiguously() {
        for p in [0usize, 1, 2, 5, 12] {
            let t = MultiIndexTable::new(p);
            let mut next = 1u32;
            for r in t.runs(p) {
                assert_eq!(r.start, next, "runs are in index order without gaps");
                let degree_start = n_coefficients(t.degree(r.start as usize) - 1) as u32;
                for o in 0..r.len {
                    let s = t.steps()[(r.start + o) as usize];
                    assert_eq!((s.dir, s.j1), (r.dir, r.j1 + o));
                    if s.km1 > 0.0 {
                        assert_eq!(s.j2, r.j2 + o);
                    }
                    // Stand-ins lie below the run's degree.
                    assert!(r.j2 + o < degree_start);
                }
                next += r.len;
            }
            assert_eq!(next as usize, t.len());
            // Three runs (x, y, z) per degree ≥ 2; degree 1 has one per direction too.
            assert_eq!(t.runs(p).len(), 3 * p, "p = {p}");
        }
    }

    #[test]
    fn monomials_match_direct_powers() {
        let t = MultiIndexTable::new(8);
        let y = [0.3, -1.7, 2.2];
        let mut m = vec![0.0; t.len()];
        t.scaled_monomials_into(y, 8, &mut m);
        let fact = |n: usize| (1..=n).product::<usize>() as f64;
        for i in 0..t.len() {
            let k = t.multi_index(i);
            let direct = (0..3).map(|d| y[d].powi(k[d] as i32) / fact(k[d])).product::<f64>();
            // A product of at most 8 factors, each rounded once: a few ulps.
            assert!((m[i] - direct).abs() <= 1e-14 * direct.abs().max(1e-300), "k = {k:?}");
        }
    }
}
