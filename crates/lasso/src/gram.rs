//! The Lasso in Gram form: `min_s μ‖s‖₁ + sᵀQs − 2cᵀs + ‖y‖²`.
//!
//! This is the form PG-ELLA needs (paper Eq. 5; SPEC.md §3): with `Q = LᵀΓL`, `c = LᵀΓα` and
//! `‖y‖² = αᵀΓα` the objective is exactly `μ‖s‖₁ + (α − Ls)ᵀΓ(α − Ls)`, solved without a
//! matrix square root of `Γ`. For a design matrix `X` and response `y` it is
//! `μ‖s‖₁ + ‖y − Xs‖²` with `Q = XᵀX`, `c = Xᵀy`.
//!
//! Cyclic coordinate descent: coordinate `j` minimizes `Q_jj s_j² − 2ρ_j s_j + μ|s_j|` with
//! `ρ_j = c_j − Σ_{i≠j} Q_ji s_i`, so `s_j = soft(ρ_j, μ/2) / Q_jj`; `Qs` is kept up to date in
//! `O(k)` per changed coordinate. The constant `‖y‖²` does not change the minimizer; it is what
//! makes the duality gap computable (the dual point is the scaled residual, as in
//! scikit-learn's Gram solver), so every solution carries a certificate.

use crate::error::{Error, Result, check_finite, check_len, check_penalty};
use crate::solution::{Options, Solution, Status, elastic_net_gap, kkt_violation, soft_threshold};

/// Relative tolerance of the symmetry and `2 × 2`-minor checks on `Q`.
const PSD_TOL: f64 = 1e-10;

/// A validated Gram-form Lasso problem. `Q` is `k × k`, column-major.
///
/// ```
/// use lasso::{GramLasso, Options};
///
/// // Q = XᵀX and c = Xᵀy for X = I₂, y = (3, 0.2): the solution soft-thresholds y by μ/2.
/// let q = [1.0, 0.0, 0.0, 1.0];
/// let c = [3.0, 0.2];
/// let problem = GramLasso::new(&q, &c, 9.04, 1.0).unwrap();
/// let solution = problem.solve(&Options::default()).unwrap();
/// assert!(solution.converged());
/// assert!((solution.coefficients[0] - 2.5).abs() < 1e-12);
/// assert_eq!(solution.coefficients[1], 0.0);
/// assert_eq!(problem.critical_penalty(), 6.0);
/// ```
#[derive(Debug, Clone, Copy)]
pub struct GramLasso<'a> {
    q: &'a [f64],
    c: &'a [f64],
    k: usize,
    y_sq: f64,
    mu: f64,
}

impl<'a> GramLasso<'a> {
    /// Validates `Q` (`k × k` column-major, symmetric PSD as far as can be told cheaply),
    /// `c ∈ R^k`, the constant `‖y‖² ≥ 0` and the penalty `μ ≥ 0`.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`], [`Error::NonFinite`], [`Error::InvalidPenalty`],
    /// [`Error::NotPositiveSemiDefinite`], or [`Error::Unbounded`] if a coordinate without
    /// curvature has a slope above the penalty.
    pub fn new(q: &'a [f64], c: &'a [f64], y_sq: f64, mu: f64) -> Result<Self> {
        let k = c.len();
        check_len("q", q.len(), k * k)?;
        check_finite("q", q)?;
        check_finite("c", c)?;
        check_penalty("y_sq", y_sq)?;
        check_penalty("mu", mu)?;
        let scale = q.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for j in 0..k {
            let qjj = q[j + j * k];
            if qjj < 0.0 {
                return Err(Error::NotPositiveSemiDefinite { reason: "negative diagonal", row: j, col: j });
            }
            for i in j + 1..k {
                let (qij, qji, qii) = (q[i + j * k], q[j + i * k], q[i + i * k]);
                if (qij - qji).abs() > PSD_TOL * scale {
                    return Err(Error::NotPositiveSemiDefinite { reason: "not symmetric", row: i, col: j });
                }
                if qij * qij > qii * qjj * (1.0 + PSD_TOL) + PSD_TOL * scale * scale {
                    return Err(Error::NotPositiveSemiDefinite {
                        reason: "negative 2×2 principal minor",
                        row: i,
                        col: j,
                    });
                }
            }
            if qjj == 0.0 && 2.0 * c[j].abs() > mu {
                return Err(Error::Unbounded { coordinate: j, slope: 2.0 * c[j].abs() });
            }
        }
        if let Some(j) = failed_cholesky(q, k, scale) {
            return Err(Error::NotPositiveSemiDefinite {
                reason: "a negative eigenvalue (the Cholesky factorization of Q + δI fails)",
                row: j,
                col: j,
            });
        }
        Ok(Self { q, c, k, y_sq, mu })
    }

    /// The same problem with another penalty.
    ///
    /// # Errors
    /// As [`GramLasso::new`].
    pub fn with_penalty(&self, mu: f64) -> Result<Self> {
        Self::new(self.q, self.c, self.y_sq, mu)
    }

    /// The penalty `μ_max = 2‖c‖∞`: for every `μ ≥ μ_max` the solution is exactly zero.
    pub fn critical_penalty(&self) -> f64 {
        2.0 * self.c.iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }

    /// The penalty `μ`.
    pub fn penalty(&self) -> f64 {
        self.mu
    }

    /// Solves from `s = 0`.
    ///
    /// # Errors
    /// [`Error::NegativeGap`] if the certificate reveals an indefinite `Q` or an inconsistent
    /// `‖y‖²`. Hitting the iteration limit is not an error: it is reported in
    /// [`Solution::status`] (use [`Solution::into_converged`] to make it one).
    pub fn solve(&self, options: &Options) -> Result<Solution> {
        self.run(vec![0.0; self.k], options)
    }

    /// Solves from the warm start `s₀`.
    ///
    /// # Errors
    /// As [`GramLasso::solve`], and [`Error::DimensionMismatch`] / [`Error::NonFinite`] for a
    /// bad warm start.
    pub fn solve_warm(&self, warm_start: &[f64], options: &Options) -> Result<Solution> {
        check_len("warm_start", warm_start.len(), self.k)?;
        check_finite("warm_start", warm_start)?;
        self.run(warm_start.to_vec(), options)
    }

    /// Solutions along `penalties` in the order given (decreasing is the efficient order), each
    /// warm-started from the previous one.
    ///
    /// # Errors
    /// As [`GramLasso::solve`], and [`Error::InvalidPenalty`] for a bad penalty.
    pub fn path(&self, penalties: &[f64], options: &Options) -> Result<Vec<Solution>> {
        let mut warm = vec![0.0; self.k];
        let mut solutions = Vec::with_capacity(penalties.len());
        for &mu in penalties {
            let solution = self.with_penalty(mu)?.solve_warm(&warm, options)?;
            warm.clone_from(&solution.coefficients);
            solutions.push(solution);
        }
        Ok(solutions)
    }

    fn q(&self, i: usize, j: usize) -> f64 {
        self.q[i + j * self.k]
    }

    fn run(&self, mut s: Vec<f64>, options: &Options) -> Result<Solution> {
        let k = self.k;
        let mut g: Vec<f64> = (0..k).map(|i| (0..k).map(|j| self.q(i, j) * s[j]).sum()).collect();
        let mut iterations = 0;
        let mut last_signs: Vec<i8> = Vec::new();
        loop {
            let certificate = self.certificate(&s, &g)?;
            let met = match certificate.gap {
                // The gap is computed as y² − 2cᵀs + sᵀQs plus small terms: when s is large (a
                // nearly singular Q), those terms cancel and the computed gap carries a
                // rounding error far above tolerance · y². Below that bound no iterate can be
                // told from the optimum, so it counts as met.
                Some(gap) => {
                    gap <= options.tolerance * self.y_sq.max(f64::MIN_POSITIVE) + certificate.rounding
                }
                None => certificate.kkt <= options.tolerance * self.y_sq.sqrt().max(1.0),
            };
            if met || iterations >= options.max_iterations {
                let status = if met { Status::Converged } else { Status::MaxIterations };
                return Ok(Solution {
                    coefficients: s,
                    objective: certificate.objective,
                    duality_gap: certificate.gap,
                    kkt_violation: certificate.kkt,
                    iterations,
                    status,
                });
            }
            iterations += 1;
            for j in 0..k {
                let qjj = self.q(j, j);
                let old = s[j];
                // Without curvature the coordinate is zero (new() ruled out unboundedness).
                let new = if qjj > 0.0 {
                    soft_threshold(self.c[j] - g[j] + qjj * old, 0.5 * self.mu) / qjj
                } else {
                    0.0
                };
                if new != old {
                    let delta = new - old;
                    for (i, gi) in g.iter_mut().enumerate() {
                        *gi += delta * self.q(i, j);
                    }
                    s[j] = new;
                }
            }
            // Once a sweep leaves the sign pattern unchanged, the active set is probably found:
            // solve for it exactly. Coordinate descent alone converges only linearly, slowly
            // when columns of L are nearly collinear in the Γ metric.
            let signs: Vec<i8> = s
                .iter()
                .map(|v| {
                    if *v > 0.0 {
                        1
                    } else if *v < 0.0 {
                        -1
                    } else {
                        0
                    }
                })
                .collect();
            if signs == last_signs
                && let Some(polished) = self.polish(&s, &signs)
            {
                s = polished;
                g = (0..k).map(|i| (0..k).map(|j| self.q(i, j) * s[j]).sum()).collect();
            }
            last_signs = signs;
        }
    }

    /// An active-set step on the sign pattern `signs`: the exact minimizer of the objective on
    /// that orthant face, `Q_AA s_A = c_A − (μ/2) σ_A`, or, if it leaves the face, the point
    /// where the segment towards it first crosses zero (that coordinate set to zero). Either
    /// way the objective does not increase, which is checked.
    fn polish(&self, s: &[f64], signs: &[i8]) -> Option<Vec<f64>> {
        let active: Vec<usize> = (0..self.k).filter(|&j| signs[j] != 0).collect();
        if active.is_empty() {
            return None;
        }
        let a = active.len();
        let scale = active.iter().map(|&j| self.q(j, j)).sum::<f64>() / a as f64;
        // A singular Q_AA (dependent columns of L) has no minimizer on the face: a tiny ridge
        // puts the target far along the flat direction, and the step below stops where the
        // segment leaves the face, which is where the minimizer lies.
        let rhs = [0.0, 1e-12, 1e-9, 1e-6, 1e-3].iter().find_map(|&ridge| {
            let mut m: Vec<f64> = (0..a * a)
                .map(|idx| {
                    let v = self.q(active[idx % a], active[idx / a]);
                    if idx % a == idx / a { v + ridge * scale } else { v }
                })
                .collect();
            let mut rhs: Vec<f64> =
                active.iter().map(|&j| self.c[j] - 0.5 * self.mu * f64::from(signs[j])).collect();
            cholesky_solve(&mut m, a, &mut rhs).then_some(rhs)
        })?;
        if rhs.iter().any(|v| !v.is_finite()) {
            return None;
        }
        // The largest step along the segment s → target that keeps every sign.
        let (mut step, mut blocking) = (1.0f64, None);
        for (&j, &target) in active.iter().zip(&rhs) {
            if f64::from(signs[j]) * target <= 0.0 {
                let t = s[j] / (s[j] - target);
                if t < step {
                    step = t;
                    blocking = Some(j);
                }
            }
        }
        let mut out = vec![0.0; self.k];
        for (&j, &target) in active.iter().zip(&rhs) {
            out[j] = s[j] + step * (target - s[j]);
        }
        if let Some(j) = blocking {
            out[j] = 0.0;
        }
        (self.objective_at(&out) <= self.objective_at(s)).then_some(out)
    }

    fn objective_at(&self, s: &[f64]) -> f64 {
        let k = self.k;
        let quad: f64 = (0..k).map(|i| s[i] * (0..k).map(|j| self.q(i, j) * s[j]).sum::<f64>()).sum();
        quad - 2.0 * dot(self.c, s) + self.mu * s.iter().map(|v| v.abs()).sum::<f64>()
    }

    /// Objective, gap and KKT violation at `s` with `g = Qs`.
    fn certificate(&self, s: &[f64], g: &[f64]) -> Result<Certificate> {
        let (cs, sqs): (f64, f64) = (dot(self.c, s), dot(s, g));
        let l1: f64 = s.iter().map(|v| v.abs()).sum();
        // ‖y − Xs‖² cannot be negative for PSD Q and consistent ‖y‖²; if it is (beyond
        // rounding), the objective is unbounded below and descent would run away.
        let r_norm2 = self.y_sq - 2.0 * cs + sqs;
        if r_norm2 < -1e-9 * self.y_sq.max(1.0) || !r_norm2.is_finite() {
            return Err(Error::NegativeGap { gap: r_norm2 });
        }
        let r_norm2 = r_norm2.max(0.0);
        let objective = r_norm2 + self.mu * l1;
        let kkt = s
            .iter()
            .zip(g.iter().zip(self.c))
            .map(|(&sj, (&gj, &cj))| {
                let grad = 2.0 * (gj - cj);
                kkt_violation(grad, sj, self.mu)
            })
            .fold(0.0f64, f64::max);
        // Higham's bound γ_n = nε/(1 − nε) on the sums' rounding, n = 2k + 4 terms deep, applied
        // to the sum of the magnitudes that make up the gap.
        let abs_s: Vec<f64> = s.iter().map(|v| v.abs()).collect();
        let abs_sqs: f64 = (0..self.k)
            .map(|i| abs_s[i] * (0..self.k).map(|j| self.q(i, j).abs() * abs_s[j]).sum::<f64>())
            .sum();
        let abs_cs: f64 = self.c.iter().zip(&abs_s).map(|(c, v)| c.abs() * v).sum();
        let n = (2 * self.k + 4) as f64 * f64::EPSILON;
        let rounding = n / (1.0 - n) * (self.y_sq + 2.0 * abs_cs + abs_sqs + self.mu * l1) * 2.0;
        let gap = if self.mu > 0.0 {
            let residual_corr: Vec<f64> = self.c.iter().zip(g).map(|(c, g)| c - g).collect();
            let gap = 2.0 * elastic_net_gap(&residual_corr, r_norm2, self.y_sq - cs, s, 0.5 * self.mu, 0.0);
            // Rounding leaves gaps of a few ulps of ‖y‖² either side of zero.
            if gap < -1e-9 * self.y_sq.max(1.0) {
                return Err(Error::NegativeGap { gap });
            }
            Some(gap.max(0.0))
        } else {
            None
        };
        Ok(Certificate { objective, rounding, gap, kkt })
    }
}

/// The pivot at which the Cholesky factorization of `Q + δI` breaks down, if it does, with
/// `δ = PSD_TOL · k · max|Q|`: a negative eigenvalue below `−δ` makes some pivot non-positive,
/// while a PSD `Q` (singular ones included) factors. The `2 × 2` minor test above misses, e.g.,
/// `1.6I − 0.6·11ᵀ` in three dimensions (eigenvalue −0.2).
fn failed_cholesky(q: &[f64], k: usize, scale: f64) -> Option<usize> {
    let delta = PSD_TOL * k as f64 * scale.max(f64::MIN_POSITIVE);
    let mut m = q.to_vec();
    for j in 0..k {
        m[j + j * k] += delta;
    }
    cholesky_in_place(&mut m, k, |_| 0.0).err()
}

/// Overwrites the lower triangle of `m` (`n × n`, column-major) with its Cholesky factor, or
/// returns the first pivot that is not finite or not above `min_pivot(M_jj)`.
fn cholesky_in_place(m: &mut [f64], n: usize, min_pivot: impl Fn(f64) -> f64) -> Result<(), usize> {
    for j in 0..n {
        let mut diag = m[j + j * n];
        for p in 0..j {
            diag -= m[j + p * n] * m[j + p * n];
        }
        if !(diag.is_finite() && diag > min_pivot(m[j + j * n])) {
            return Err(j);
        }
        let ljj = diag.sqrt();
        m[j + j * n] = ljj;
        for i in j + 1..n {
            let mut v = m[i + j * n];
            for p in 0..j {
                v -= m[i + p * n] * m[j + p * n];
            }
            m[i + j * n] = v / ljj;
        }
    }
    Ok(())
}

struct Certificate {
    objective: f64,
    /// A bound on the rounding error of the computed gap.
    rounding: f64,
    gap: Option<f64>,
    kkt: f64,
}

/// Solves `M x = b` in place for symmetric positive definite `M` (`n × n`, column-major,
/// overwritten by its factor). Returns `false` if `M` is not numerically positive definite.
fn cholesky_solve(m: &mut [f64], n: usize, b: &mut [f64]) -> bool {
    if cholesky_in_place(m, n, |diag| 1e-14 * diag.abs().max(f64::MIN_POSITIVE)).is_err() {
        return false;
    }
    for i in 0..n {
        let mut v = b[i];
        for p in 0..i {
            v -= m[i + p * n] * b[p];
        }
        b[i] = v / m[i + i * n];
    }
    for i in (0..n).rev() {
        let mut v = b[i];
        for p in i + 1..n {
            v -= m[p + i * n] * b[p];
        }
        b[i] = v / m[i + i * n];
    }
    true
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
