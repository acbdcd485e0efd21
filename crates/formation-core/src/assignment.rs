//! Optimal assignment (Hungarian / Kuhn–Munkres, O(n²m)) for rectangular cost matrices.

/// Minimum-cost assignment of rows to columns for a `rows × cols` cost matrix given in
/// row-major order. Returns, for every row, the column it gets (`None` when there are
/// more rows than columns and this row is left out). Non-finite costs are treated as
/// "forbidden": such a pair is never returned.
pub fn assign(costs: &[f64], rows: usize, cols: usize) -> Vec<Option<usize>> {
    if rows == 0 || cols == 0 || costs.len() != rows * cols {
        return vec![None; rows];
    }
    // Forbidden pairs get a cost larger than any sum of allowed costs, then are dropped.
    let finite_max = costs
        .iter()
        .filter(|c| c.is_finite())
        .fold(0.0_f64, |m, &c| m.max(c.abs()));
    let big = (finite_max + 1.0) * (rows.max(cols) as f64 + 1.0) * 2.0;
    let transpose = rows > cols;
    let (n, m) = if transpose {
        (cols, rows)
    } else {
        (rows, cols)
    };
    let cost = |i: usize, j: usize| {
        let c = if transpose {
            costs[j * cols + i]
        } else {
            costs[i * cols + j]
        };
        if c.is_finite() { c } else { big }
    };
    // Shortest augmenting path formulation with potentials (1-based, e-maxx style).
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; m + 1];
    let mut p = vec![0usize; m + 1];
    let mut way = vec![0usize; m + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0;
        let mut minv = vec![f64::INFINITY; m + 1];
        let mut used = vec![false; m + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0;
            for j in 1..=m {
                if !used[j] {
                    let cur = cost(i0 - 1, j - 1) - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=m {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut result = vec![None; rows];
    for j in 1..=m {
        if p[j] != 0 {
            let (r, c) = if transpose {
                (j - 1, p[j] - 1)
            } else {
                (p[j] - 1, j - 1)
            };
            if costs[r * cols + c].is_finite() {
                result[r] = Some(c);
            }
        }
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute_force(costs: &[f64], n: usize) -> f64 {
        fn rec(costs: &[f64], n: usize, row: usize, used: &mut Vec<bool>) -> f64 {
            if row == n {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for c in 0..n {
                if !used[c] {
                    used[c] = true;
                    best = best.min(costs[row * n + c] + rec(costs, n, row + 1, used));
                    used[c] = false;
                }
            }
            best
        }
        rec(costs, n, 0, &mut vec![false; n])
    }

    #[test]
    fn matches_brute_force_on_small_matrices() {
        // Deterministic pseudo-random costs (an LCG: the crate owns no RNG).
        let mut state = 12345u64;
        for n in 1..=6 {
            for _ in 0..50 {
                let costs: Vec<f64> = (0..n * n)
                    .map(|_| {
                        state = state
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        (state >> 33) as f64 / (1u64 << 31) as f64
                    })
                    .collect();
                let a = assign(&costs, n, n);
                let total: f64 = a
                    .iter()
                    .enumerate()
                    .map(|(r, c)| costs[r * n + c.unwrap()])
                    .sum();
                assert!((total - brute_force(&costs, n)).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn rectangular_and_forbidden() {
        let costs = [1.0, 5.0, 9.0, 2.0, 8.0, 1.0];
        // 3 rows, 2 cols: row 1 (5,9) should be left out.
        assert_eq!(assign(&costs, 3, 2), vec![Some(0), None, Some(1)]);
        let f = [f64::INFINITY, 1.0, f64::INFINITY, f64::INFINITY];
        assert_eq!(assign(&f, 2, 2), vec![Some(1), None]);
    }
}
