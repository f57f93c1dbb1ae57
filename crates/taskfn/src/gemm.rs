//! The one matrix product of the fused inference path (`fused.rs`) and the taped training
//! path (`tape.rs`): faer's `matmul` on one thread (`Par::Seq`), on contiguous slices seen as
//! column-major (feature-major) or row-major matrices.
//!
//! Why faer and not matrixmultiply (through ndarray, what both paths used before): at every
//! one of the paths' shapes (blocks of 512 state rows, hidden 64 and 512, the encoder's
//! convolutions; `benches/gemm.rs`, docs/LEARNING.md "Speed") faer was as fast or faster,
//! 1.05-2.6x, ~100-145 GFLOP/s against matrixmultiply's 45-85 on this VM: faer dispatches
//! at run time to AVX-512 kernels (`private-gemm-x86`), matrixmultiply has none. faer's safe API takes slices and checks their lengths (a mismatch panics), so every
//! length is checked here first and a mismatch is a typed error.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use ndarray::Array2;

use crate::error::Result;
use crate::fused::shape_err;

/// How a matrix lies in its slice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Layout {
    /// Element `(i, j)` at `j * rows + i` (the paths' feature-major block matrices).
    ColMajor,
    /// Element `(i, j)` at `i * cols + j` (ndarray's standard layout: the weights).
    RowMajor,
}

impl Layout {
    /// The layout of the transpose of a matrix stored this way (the same slice).
    pub(crate) fn t(self) -> Self {
        match self {
            Self::ColMajor => Self::RowMajor,
            Self::RowMajor => Self::ColMajor,
        }
    }
}

/// A `[rows, cols]` matrix in the first `rows cols` values of `data`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Mat<'a> {
    pub(crate) data: &'a [f32],
    pub(crate) rows: usize,
    pub(crate) cols: usize,
    pub(crate) layout: Layout,
}

impl<'a> Mat<'a> {
    /// A feature-major (column-major) `[rows, cols]` matrix.
    pub(crate) fn fm(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            layout: Layout::ColMajor,
        }
    }

    /// A weight `[d_in, d_out]` held in an `Array2` in either contiguous order (row-major,
    /// ndarray's standard layout, or column-major); a strided one is refused.
    pub(crate) fn weight(w: &'a Array2<f32>) -> Result<Self> {
        let (rows, cols) = w.dim();
        let layout = if w.is_standard_layout() {
            Layout::RowMajor
        } else if w.t().is_standard_layout() {
            Layout::ColMajor
        } else {
            return Err(shape_err("a contiguous weight", rows * cols, 0));
        };
        let data =
            w.as_slice_memory_order()
                .ok_or(shape_err("a contiguous weight", rows * cols, 0))?;
        Ok(Self {
            data,
            rows,
            cols,
            layout,
        })
    }

    /// The transpose (the same values).
    pub(crate) fn t(self) -> Self {
        Self {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            layout: self.layout.t(),
        }
    }

    fn faer(self, what: &'static str) -> Result<MatRef<'a, f32>> {
        let len = self.rows * self.cols;
        let data = self
            .data
            .get(..len)
            .ok_or(shape_err(what, len, self.data.len()))?;
        Ok(match self.layout {
            Layout::ColMajor => MatRef::from_column_major_slice(data, self.rows, self.cols),
            Layout::RowMajor => MatRef::from_row_major_slice(data, self.rows, self.cols),
        })
    }
}

/// `c = a b` (`accumulate` false: `c` overwritten, not read) or `c += a b`, with `c` the
/// first `a.rows b.cols` values of `c_data` laid out as `c_layout`.
pub(crate) fn product(
    a: Mat<'_>,
    b: Mat<'_>,
    c_data: &mut [f32],
    c_layout: Layout,
    accumulate: bool,
) -> Result<()> {
    if a.cols != b.rows {
        return Err(shape_err("GEMM inner sizes", a.cols, b.rows));
    }
    let (m, n) = (a.rows, b.cols);
    let a = a.faer("GEMM left operand")?;
    let b = b.faer("GEMM right operand")?;
    let c_len = c_data.len();
    let c = c_data
        .get_mut(..m * n)
        .ok_or(shape_err("GEMM output", m * n, c_len))?;
    let c = match c_layout {
        Layout::ColMajor => MatMut::from_column_major_slice_mut(c, m, n),
        Layout::RowMajor => MatMut::from_row_major_slice_mut(c, m, n),
    };
    let beta = if accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    matmul(c, beta, a, b, 1.0, Par::Seq);
    Ok(())
}

/// `c = a w` with `a` `[rows, d_in]` and `c` `[rows, d_out]` both feature-major, `w`
/// `[d_in, d_out]` (burn's layout); `c` overwritten, not read.
pub(crate) fn gemm(a: &[f32], rows: usize, w: &Array2<f32>, c: &mut [f32]) -> Result<()> {
    let w = Mat::weight(w)?;
    product(Mat::fm(a, rows, w.rows), w, c, Layout::ColMajor, false)
}

/// `grad += a^T b` for feature-major `a` `[rows, d_a]` and `b` `[rows, d_b]`: a weight's
/// gradient (`[d_a, d_b]`, standard layout) from its inputs and its outputs' gradients.
pub(crate) fn add_weight_grad(
    a: &[f32],
    b: &[f32],
    rows: usize,
    grad: &mut Array2<f32>,
) -> Result<()> {
    let (d_a, d_b) = grad.dim();
    let layout = if grad.is_standard_layout() {
        Layout::RowMajor
    } else {
        Layout::ColMajor
    };
    let g = grad.as_slice_memory_order_mut().ok_or(shape_err(
        "a contiguous weight gradient",
        d_a * d_b,
        0,
    ))?;
    product(
        Mat::fm(a, rows, d_a).t(),
        Mat::fm(b, rows, d_b),
        g,
        layout,
        true,
    )
}

/// `out (+)= d w^T` for feature-major `d` `[rows, d_out]` and `out` `[rows, d_in]`, `w`
/// `[d_in, d_out]`: the gradient of a GEMM's input (`accumulate` adds, else overwrites).
pub(crate) fn input_grad(
    d: &[f32],
    rows: usize,
    w: &Array2<f32>,
    accumulate: bool,
    out: &mut [f32],
) -> Result<()> {
    let w = Mat::weight(w)?;
    product(
        Mat::fm(d, rows, w.cols),
        w.t(),
        out,
        Layout::ColMajor,
        accumulate,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every layout combination against a plain triple loop.
    #[test]
    fn product_matches_the_definition_in_every_layout() {
        let (m, k, n) = (7, 5, 3);
        let a: Vec<f32> = (0..m * k).map(|i| (i % 11) as f32 - 5.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i % 7) as f32 * 0.5 - 1.0).collect();
        let at = |v: &[f32], i: usize, j: usize, rows: usize, cols: usize, l: Layout| match l {
            Layout::ColMajor => v[j * rows + i],
            Layout::RowMajor => v[i * cols + j],
        };
        for la in [Layout::ColMajor, Layout::RowMajor] {
            for lb in [Layout::ColMajor, Layout::RowMajor] {
                for lc in [Layout::ColMajor, Layout::RowMajor] {
                    for accumulate in [false, true] {
                        let mut c = vec![1.0f32; m * n + 2];
                        let am = Mat {
                            data: &a,
                            rows: m,
                            cols: k,
                            layout: la,
                        };
                        let bm = Mat {
                            data: &b,
                            rows: k,
                            cols: n,
                            layout: lb,
                        };
                        product(am, bm, &mut c, lc, accumulate).unwrap();
                        for i in 0..m {
                            for j in 0..n {
                                let want: f32 = (0..k)
                                    .map(|p| at(&a, i, p, m, k, la) * at(&b, p, j, k, n, lb))
                                    .sum::<f32>()
                                    + if accumulate { 1.0 } else { 0.0 };
                                let got = at(&c, i, j, m, n, lc);
                                assert!((want - got).abs() < 1e-4, "{la:?} {lb:?} {lc:?}");
                            }
                        }
                        // Values past the output are not touched.
                        assert_eq!(c[m * n..], [1.0, 1.0]);
                    }
                }
            }
        }
    }

    #[test]
    fn short_operands_are_errors_not_panics() {
        let a = vec![0.0f32; 5];
        let w = Array2::<f32>::zeros((2, 3));
        let mut c = vec![0.0f32; 9];
        assert!(gemm(&a, 3, &w, &mut c).is_err());
        let a = vec![0.0f32; 6];
        let mut c = vec![0.0f32; 8];
        assert!(gemm(&a, 3, &w, &mut c).is_err());
        let mut c = vec![0.0f32; 9];
        assert!(gemm(&a, 3, &w, &mut c).is_ok());
        // Column-major weights are read as such; strided ones refused.
        let w = Array2::<f32>::zeros((3, 2)).reversed_axes();
        assert!(gemm(&a, 3, &w, &mut c).is_ok());
        let w = Array2::<f32>::zeros((2, 6)).slice_move(ndarray::s![.., ..;2]);
        assert!(gemm(&a, 3, &w, &mut c).is_err());
    }
}
