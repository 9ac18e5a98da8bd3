//! Scatter-max of point features into frustum cells (the paper's Flat pooling, §3.3), with an
//! exact backward: each cell's gradient goes to the point that held the maximum, ties to the
//! first point of the cell in point order (torch_scatter's rule).

use std::sync::Arc;

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, CustomOp3, Layout, Result, Shape, Tensor, WithDType};
use rayon::prelude::*;

use super::FrustumIndex;

/// Cells handled per rayon task; a cell is a few rows, so tasks must batch many.
const CELLS_PER_TASK: usize = 256;

/// `src [N, C]` → `[M, C]`, the channel-wise maximum over the points of each cell.
pub fn scatter_max(src: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (n, c) = src.dims2()?;
    if c == 0 {
        candle_core::bail!("scatter_max: zero channels");
    }
    if n != index.num_points() {
        candle_core::bail!("scatter_max: {n} feature rows for {} indexed points", index.num_points());
    }
    src.contiguous()?
        .apply_op1(ScatterMax { offsets: index.cell_offsets.clone(), points: index.cell_points.clone() })
}

struct ScatterMax {
    offsets: Arc<[u32]>,
    points: Arc<[u32]>,
}

fn contiguous<'a, T>(data: &'a [T], layout: &Layout, op: &'static str) -> Result<&'a [T]> {
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => Err(candle_core::Error::RequiresContiguous { op }.bt()),
    }
}

fn forward<T: WithDType>(src: &[T], c: usize, offsets: &[u32], points: &[u32]) -> Vec<T> {
    let m = offsets.len() - 1;
    let mut out = vec![T::zero(); m * c];
    out.par_chunks_mut((c * CELLS_PER_TASK).max(1)).enumerate().for_each(|(task, chunk)| {
        for (j, row) in chunk.chunks_mut(c).enumerate() {
            let cell = task * CELLS_PER_TASK + j;
            let pts = &points[offsets[cell] as usize..offsets[cell + 1] as usize];
            let first = pts[0] as usize * c;
            row.copy_from_slice(&src[first..first + c]);
            for &p in &pts[1..] {
                let r = &src[p as usize * c..p as usize * c + c];
                for (o, &v) in row.iter_mut().zip(r) {
                    // Strictly greater keeps the first maximum.
                    if v > *o {
                        *o = v;
                    }
                }
            }
        }
    });
    out
}

impl CustomOp1 for ScatterMax {
    fn name(&self) -> &'static str {
        "frustum-scatter-max"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let (_, c) = layout.shape().dims2()?;
        let m = self.offsets.len() - 1;
        let out = match storage {
            CpuStorage::F32(v) => {
                CpuStorage::F32(forward(contiguous(v, layout, self.name())?, c, &self.offsets, &self.points))
            }
            CpuStorage::F64(v) => {
                CpuStorage::F64(forward(contiguous(v, layout, self.name())?, c, &self.offsets, &self.points))
            }
            s => candle_core::bail!("scatter_max: unsupported dtype {:?}", s.dtype()),
        };
        Ok((out, Shape::from((m, c))))
    }

    fn bwd(&self, arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let op = ScatterMaxBwd { offsets: self.offsets.clone(), points: self.points.clone() };
        let grad = arg.apply_op3_no_bwd(&res.contiguous()?, &grad_res.contiguous()?, &op)?;
        Ok(Some(grad))
    }
}

/// `(src [N, C], max [M, C], grad [M, C])` → `dsrc [N, C]`.
struct ScatterMaxBwd {
    offsets: Arc<[u32]>,
    points: Arc<[u32]>,
}

fn backward<T: WithDType>(
    src: &[T],
    max: &[T],
    grad: &[T],
    c: usize,
    offsets: &[u32],
    points: &[u32],
) -> Vec<T> {
    let n = src.len() / c.max(1);
    let m = offsets.len() - 1;
    // Pass 1, parallel over cells: the point that holds each (cell, channel) maximum.
    let mut argmax = vec![u32::MAX; m * c];
    argmax.par_chunks_mut((c * CELLS_PER_TASK).max(1)).enumerate().for_each(|(task, chunk)| {
        for (j, row) in chunk.chunks_mut(c).enumerate() {
            let cell = task * CELLS_PER_TASK + j;
            let best = &max[cell * c..cell * c + c];
            for &p in &points[offsets[cell] as usize..offsets[cell + 1] as usize] {
                let r = &src[p as usize * c..p as usize * c + c];
                for k in 0..c {
                    if row[k] == u32::MAX && r[k] == best[k] {
                        row[k] = p;
                    }
                }
            }
        }
    });
    // Pass 2, parallel over points: a point's row reads its own cell only, so writes never
    // conflict. The cell of each point comes from the CSR.
    let mut point_cell = vec![0u32; n];
    for cell in 0..m {
        for &p in &points[offsets[cell] as usize..offsets[cell + 1] as usize] {
            point_cell[p as usize] = cell as u32;
        }
    }
    let mut out = vec![T::zero(); n * c];
    out.par_chunks_mut((c * 1024).max(1)).enumerate().for_each(|(task, chunk)| {
        for (j, row) in chunk.chunks_mut(c).enumerate() {
            let p = (task * 1024 + j) as u32;
            let cell = point_cell[p as usize] as usize;
            let (am, g) = (&argmax[cell * c..cell * c + c], &grad[cell * c..cell * c + c]);
            for k in 0..c {
                if am[k] == p {
                    row[k] = g[k];
                }
            }
        }
    });
    out
}

impl CustomOp3 for ScatterMaxBwd {
    fn name(&self) -> &'static str {
        "frustum-scatter-max-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (n, c) = l1.shape().dims2()?;
        let name = self.name();
        let out = match (s1, s2, s3) {
            (CpuStorage::F32(a), CpuStorage::F32(b), CpuStorage::F32(g)) => CpuStorage::F32(backward(
                contiguous(a, l1, name)?,
                contiguous(b, l2, name)?,
                contiguous(g, l3, name)?,
                c,
                &self.offsets,
                &self.points,
            )),
            (CpuStorage::F64(a), CpuStorage::F64(b), CpuStorage::F64(g)) => CpuStorage::F64(backward(
                contiguous(a, l1, name)?,
                contiguous(b, l2, name)?,
                contiguous(g, l3, name)?,
                c,
                &self.offsets,
                &self.points,
            )),
            _ => candle_core::bail!("scatter_max backward: mixed or unsupported dtypes"),
        };
        Ok((out, Shape::from((n, c))))
    }
}
