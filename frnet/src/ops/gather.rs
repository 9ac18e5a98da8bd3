//! Moving features between points, cells and pixels (paper §3.3: Flat and Inflat), as custom ops
//! that transpose only the occupied pixels of the NCHW image (no permuted copy of the whole
//! image) and whose backward passes are parallel (no `index_add`, single-threaded on CPU).
//!
//! The gather (image → rows) and the splat (rows → image, summed per cell) are each other's
//! adjoint, so each op's backward is the other one. Points go through cell rows `[M, C]` on the
//! way (see `kernels`): image → cells → points, and points → cells (CSR sum) → image.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};

use super::kernels::{self, float_op, Frustum};
use super::FrustumIndex;
use crate::kernels::profile::{Kernel, TimedScope};

/// Mean of the point features `src [N, C]` over each cell → `[M, C]`.
pub fn scatter_mean(src: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (n, _) = src.dims2()?;
    if n != index.num_points() {
        candle_core::bail!("scatter_mean: {n} feature rows for {} indexed points", index.num_points());
    }
    src.contiguous()?.apply_op1(ScatterMean { f: Frustum::new(index, "scatter_mean")?, bwd: false })
}

/// Cell features `[M, C]` → the image `[B, C, h, w]`; pixels without a cell are 0.
pub fn cells_to_image(cells: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (m, _) = cells.dims2()?;
    if m != index.num_cells() {
        candle_core::bail!("cells_to_image: {m} cell rows for {} indexed cells", index.num_cells());
    }
    let f = Frustum::new(index, "cells_to_image")?;
    cells.contiguous()?.apply_op1(Splat { f, rows: Rows::Cells, backward: false })
}

/// An image `[B, C, h, w]` → one row per point `[N, C]`, read at the point's pixel.
pub fn gather_points(image: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (b, c, h, w) = image.dims4()?;
    if (b, h, w) != (index.batch_size, index.height, index.width) {
        candle_core::bail!(
            "gather_points: image {b}x{c}x{h}x{w} does not match the index's {}x{}x{} at stride {}",
            index.batch_size,
            index.height,
            index.width,
            index.stride
        );
    }
    let f = Frustum::new(index, "gather_points")?;
    image.contiguous()?.apply_op1(Gather { f, rows: Rows::Points, backward: false })
}

/// The profile counter of a forward or backward kernel.
pub(super) fn kernel(backward: bool) -> Kernel {
    if backward {
        Kernel::FrustumBackward
    } else {
        Kernel::FrustumForward
    }
}

/// Bytes of `elems` elements of `storage`'s dtype (the work count of a memory-bound op).
pub(super) fn bytes(storage: &CpuStorage, elems: usize) -> u64 {
    use candle_core::backend::BackendStorage;
    (elems * storage.dtype().size_in_bytes()) as u64
}

/// What the rows of a gather or splat are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Rows {
    /// Row m is cell m.
    Cells,
    /// Row p is point p; a splat sums a cell's points.
    Points,
}

/// `[B, C, h, w]` → `[R, C]`, the image at the pixel of every point or cell.
struct Gather {
    f: Frustum,
    rows: Rows,
    /// Runs as the backward of a [`Splat`] (for [`crate::kernels::profile`]).
    backward: bool,
}

impl CustomOp1 for Gather {
    fn name(&self) -> &'static str {
        match self.rows {
            Rows::Points => "frustum-gather-points",
            Rows::Cells => "frustum-gather-cells",
        }
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let (b, c, h, w) = layout.shape().dims4()?;
        let f = &self.f;
        let rows = if self.rows == Rows::Cells { f.num_cells() } else { f.num_points() };
        let _t =
            TimedScope::new(kernel(self.backward), bytes(storage, layout.shape().elem_count() + rows * c));
        if (b, h, w) != (f.batch, f.height, f.width) {
            candle_core::bail!(
                "{}: image {b}x{c}x{h}x{w} for a {}x{}x{} index",
                self.name(),
                f.batch,
                f.height,
                f.width
            );
        }
        let (out, rows) = match self.rows {
            Rows::Cells => {
                (float_op!(self.name(), storage, layout, |v| kernels::image_to_cells(v, c, f)), f.num_cells())
            }
            Rows::Points => (
                float_op!(self.name(), storage, layout, |v| {
                    kernels::cells_to_points(&kernels::image_to_cells(v, c, f), c, f)
                }),
                f.num_points(),
            ),
        };
        Ok((out, Shape::from((rows, c))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let op = Splat { f: self.f.clone(), rows: self.rows, backward: true };
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&op)?))
    }
}

/// `[R, C]` → `[B, C, h, w]`: each cell's row (cells) or the sum of its points' rows (points) at
/// its pixel, 0 elsewhere.
struct Splat {
    f: Frustum,
    rows: Rows,
    /// Runs as the backward of a [`Gather`].
    backward: bool,
}

impl CustomOp1 for Splat {
    fn name(&self) -> &'static str {
        match self.rows {
            Rows::Points => "frustum-splat-points",
            Rows::Cells => "frustum-splat-cells",
        }
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let (r, c) = layout.shape().dims2()?;
        let f = &self.f;
        let pixels = f.batch * f.height * f.width;
        let _t = TimedScope::new(kernel(self.backward), bytes(storage, (r + pixels) * c));
        let expect = match self.rows {
            Rows::Points => f.num_points(),
            Rows::Cells => f.num_cells(),
        };
        if r != expect {
            candle_core::bail!("{}: {r} rows for {expect} indexed rows", self.name());
        }
        let out = match self.rows {
            Rows::Cells => float_op!(self.name(), storage, layout, |v| kernels::cells_to_image(v, c, f)),
            Rows::Points => float_op!(self.name(), storage, layout, |v| {
                kernels::cells_to_image(&kernels::cells_sum(v, c, f, false), c, f)
            }),
        };
        Ok((out, Shape::from((f.batch, c, f.height, f.width))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let op = Gather { f: self.f.clone(), rows: self.rows, backward: true };
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&op)?))
    }
}

/// `[N, C]` → `[M, C]` cell means; with `bwd`, its backward `[M, C]` → `[N, C]`.
struct ScatterMean {
    f: Frustum,
    bwd: bool,
}

impl CustomOp1 for ScatterMean {
    fn name(&self) -> &'static str {
        if self.bwd {
            "frustum-scatter-mean-bwd"
        } else {
            "frustum-scatter-mean"
        }
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let (r, c) = layout.shape().dims2()?;
        let f = &self.f;
        let _t = TimedScope::new(kernel(self.bwd), bytes(storage, (f.num_points() + f.num_cells()) * c));
        let (expect, rows_out) =
            if self.bwd { (f.num_cells(), f.num_points()) } else { (f.num_points(), f.num_cells()) };
        if r != expect {
            candle_core::bail!("{}: {r} rows for {expect} indexed rows", self.name());
        }
        let out = if self.bwd {
            float_op!(self.name(), storage, layout, |v| kernels::cells_mean_bwd(v, c, f))
        } else {
            float_op!(self.name(), storage, layout, |v| kernels::cells_sum(v, c, f, true))
        };
        Ok((out, Shape::from((rows_out, c))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        if self.bwd {
            candle_core::bail!("{}: no second derivative", self.name());
        }
        let op = ScatterMean { f: self.f.clone(), bwd: true };
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&op)?))
    }
}
