//! Condensing: an OCP whose cost and constraints are affine in the decision vector y and the
//! parameter p = (x_k, θ_k, …) becomes `min ½ yᵀHy + (F p)ᵀy  s.t.  A y ≤ b₀ + E p`, computed
//! once offline; the online step only forms `F p` and `b₀ + E p`.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::linalg::{add_mat_vec, mat_vec};

/// An affine expression `Y y + P p` (k rows) in the decision vector y and the parameter p.
#[derive(Debug, Clone, Serialize)]
pub struct Affine {
    /// Coefficients of y (k × n_y).
    pub y: DMatrix<f64>,
    /// Coefficients of p (k × n_p).
    pub p: DMatrix<f64>,
}

impl Affine {
    /// The zero expression with `rows` rows.
    pub fn zeros(rows: usize, ny: usize, np: usize) -> Self {
        Self {
            y: DMatrix::zeros(rows, ny),
            p: DMatrix::zeros(rows, np),
        }
    }
    /// The block of y starting at `offset` with `len` entries.
    pub fn y_block(offset: usize, len: usize, ny: usize, np: usize) -> Self {
        let mut a = Self::zeros(len, ny, np);
        a.y.view_mut((0, offset), (len, len))
            .copy_from(&DMatrix::identity(len, len));
        a
    }
    /// The block of p starting at `offset` with `len` entries.
    pub fn p_block(offset: usize, len: usize, ny: usize, np: usize) -> Self {
        let mut a = Self::zeros(len, ny, np);
        a.p.view_mut((0, offset), (len, len))
            .copy_from(&DMatrix::identity(len, len));
        a
    }
    /// `M · self`.
    pub fn premul(&self, m: &DMatrix<f64>) -> Self {
        Self {
            y: m * &self.y,
            p: m * &self.p,
        }
    }
    /// `self + other`.
    pub fn add(&self, other: &Self) -> Self {
        Self {
            y: &self.y + &other.y,
            p: &self.p + &other.p,
        }
    }
    /// `self − other`.
    pub fn sub(&self, other: &Self) -> Self {
        Self {
            y: &self.y - &other.y,
            p: &self.p - &other.p,
        }
    }
    /// Rows of `self` stacked over rows of `other`.
    pub fn vstack(parts: &[Self], ny: usize, np: usize) -> Self {
        let rows = parts.iter().map(|a| a.y.nrows()).sum();
        let mut out = Self::zeros(rows, ny, np);
        let mut o = 0;
        for a in parts {
            let k = a.y.nrows();
            out.y.rows_mut(o, k).copy_from(&a.y);
            out.p.rows_mut(o, k).copy_from(&a.p);
            o += k;
        }
        out
    }
}

/// The condensed QP of an OCP (see the module doc).
#[derive(Debug, Clone, Serialize)]
pub struct CondensedQp {
    /// H (n_y × n_y), symmetric positive definite.
    pub hessian: DMatrix<f64>,
    /// F (n_y × n_p): the linear cost term is `F p`.
    pub f: DMatrix<f64>,
    /// A (n_c × n_y).
    pub a: DMatrix<f64>,
    /// b₀ (n_c).
    pub b0: DVector<f64>,
    /// E (n_c × n_p): the right-hand side is `b₀ + E p`.
    pub e: DMatrix<f64>,
}

impl CondensedQp {
    /// Builds the QP from weighted residuals `Σ ‖r_k‖²_{W_k}` and constraints `c ≤ rhs`
    /// (each an affine expression; `rhs` constant). The factor 2 of the squared norms is kept,
    /// so the objective equals the OCP cost up to the constant term.
    pub fn build(
        residuals: &[(Affine, DMatrix<f64>)],
        constraints: &[(Affine, DVector<f64>)],
        ny: usize,
        np: usize,
    ) -> Self {
        let mut hessian = DMatrix::zeros(ny, ny);
        let mut f = DMatrix::zeros(ny, np);
        for (r, w) in residuals {
            let ytw = r.y.transpose() * w;
            hessian += &ytw * &r.y * 2.0;
            f += &ytw * &r.p * 2.0;
        }
        hessian = (&hessian + hessian.transpose()) * 0.5;
        let nc: usize = constraints.iter().map(|(a, _)| a.y.nrows()).sum();
        let mut a = DMatrix::zeros(nc, ny);
        let mut b0 = DVector::zeros(nc);
        let mut e = DMatrix::zeros(nc, np);
        let mut o = 0;
        for (c, rhs) in constraints {
            let k = c.y.nrows();
            a.rows_mut(o, k).copy_from(&c.y);
            e.rows_mut(o, k).copy_from(&(-&c.p));
            b0.rows_mut(o, k).copy_from(rhs);
            o += k;
        }
        Self {
            hessian,
            f,
            a,
            b0,
            e,
        }
    }

    /// Number of decision variables.
    pub fn n_variables(&self) -> usize {
        self.hessian.nrows()
    }
    /// Number of inequality rows.
    pub fn n_constraints(&self) -> usize {
        self.a.nrows()
    }

    /// Writes `q = F p` and `b = b₀ + E p` (no allocation).
    pub fn online_data(&self, p: &DVector<f64>, q: &mut DVector<f64>, b: &mut DVector<f64>) {
        mat_vec(&self.f, p.as_slice(), 1.0, q.as_mut_slice());
        b.copy_from(&self.b0);
        add_mat_vec(&self.e, p.as_slice(), 1.0, b.as_mut_slice());
    }

    /// The unconstrained minimizer as a linear map of p: `y = −H⁻¹ F p`. `None` if H is
    /// singular.
    pub fn unconstrained_map(&self) -> Option<DMatrix<f64>> {
        let chol = self.hessian.clone().cholesky()?;
        Some(-chol.solve(&self.f))
    }
}
