//! Max-pooling of point features into frustum cells (the paper's Flat pooling, §3.3), to cell
//! rows or straight into the NCHW image, with an exact backward: each gradient goes to the point
//! that held the maximum, ties to the first point of the cell in point order (torch_scatter's
//! rule).
//!
//! The forward records that point per (cell, channel) in the op when the input is tracked, so
//! the backward is one pass over the points instead of a second search for the maximum.

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};

use super::gather::bytes;
use super::kernels::{self, float_op, Frustum};
use super::FrustumIndex;
use crate::kernels::profile::{Kernel, TimedScope};

/// `src [N, C]` → `[M, C]`, the channel-wise maximum over the points of each cell.
pub fn scatter_max(src: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (n, c) = src.dims2()?;
    if c == 0 {
        candle_core::bail!("scatter_max: zero channels");
    }
    if n != index.num_points() {
        candle_core::bail!("scatter_max: {n} feature rows for {} indexed points", index.num_points());
    }
    let f = Frustum::new(index, "scatter_max")?;
    src.contiguous()?.apply_op1(ScatterMax {
        f,
        image: false,
        record: src.track_op(),
        argmax: Mutex::default(),
    })
}

/// Point features `[N, C]` → the max-pooled image `[B, C, h, w]` (point→frustum→pixel), empty
/// pixels 0: `cells_to_image(scatter_max(src))` as one op, whose `[M, C]` maxima are dropped as
/// soon as the image is written. (Reducing the points straight into each plane block was
/// measured slower: it reads every point row once per block of channels.)
pub fn points_to_image_max(src: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (n, _) = src.dims2()?;
    if n != index.num_points() {
        candle_core::bail!("points_to_image_max: {n} feature rows for {} indexed points", index.num_points());
    }
    let f = Frustum::new(index, "points_to_image_max")?;
    src.contiguous()?.apply_op1(ScatterMax {
        f,
        image: true,
        record: src.track_op(),
        argmax: Mutex::default(),
    })
}

/// The argmax recorded by a forward, taken by its backward.
fn recorded<A>(slot: &Mutex<Option<Arc<A>>>, op: &str) -> Result<Arc<A>> {
    match slot.lock() {
        Ok(g) => match g.as_ref() {
            Some(a) => Ok(a.clone()),
            None => candle_core::bail!("{op}: backward without a recorded forward"),
        },
        Err(_) => candle_core::bail!("{op}: argmax lock poisoned"),
    }
}

fn record<A>(slot: &Mutex<Option<Arc<A>>>, value: A) {
    if let Ok(mut g) = slot.lock() {
        *g = Some(Arc::new(value));
    }
}

/// `[N, C]` → `[M, C]`, or with `image` → `[B, C, h, w]`; `argmax [M, C]` holds the point of
/// each maximum.
struct ScatterMax {
    f: Frustum,
    image: bool,
    record: bool,
    argmax: Mutex<Option<Arc<Vec<u32>>>>,
}

impl CustomOp1 for ScatterMax {
    fn name(&self) -> &'static str {
        if self.image {
            "frustum-points-to-image-max"
        } else {
            "frustum-scatter-max"
        }
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let (n, c) = layout.shape().dims2()?;
        let f = &self.f;
        let out_rows = if self.image { f.batch * f.height * f.width } else { f.num_cells() };
        let _t = TimedScope::new(Kernel::FrustumForward, bytes(storage, (n + out_rows) * c));
        if n != f.num_points() {
            candle_core::bail!("{}: {n} rows for {} indexed points", self.name(), f.num_points());
        }
        let out = float_op!(self.name(), storage, layout, |v| {
            let (cells, argmax) = kernels::cells_max(v, c, f, self.record);
            if self.record {
                record(&self.argmax, argmax);
            }
            if self.image {
                kernels::cells_to_image(&cells, c, f)
            } else {
                cells
            }
        });
        let shape = if self.image {
            Shape::from((f.batch, c, f.height, f.width))
        } else {
            Shape::from((f.num_cells(), c))
        };
        Ok((out, shape))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let op = ScatterMaxBwd {
            f: self.f.clone(),
            image: self.image,
            argmax: recorded(&self.argmax, self.name())?,
        };
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&op)?))
    }
}

/// `grad [M, C]` (or with `image`, `[B, C, h, w]`, read at the cells' pixels) → `dsrc [N, C]`.
struct ScatterMaxBwd {
    f: Frustum,
    image: bool,
    argmax: Arc<Vec<u32>>,
}

impl CustomOp1 for ScatterMaxBwd {
    fn name(&self) -> &'static str {
        "frustum-scatter-max-bwd"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let f = &self.f;
        let shape = layout.shape();
        let out_elems = f.num_points() * shape.dims().get(1).copied().unwrap_or(0);
        let _t = TimedScope::new(Kernel::FrustumBackward, bytes(storage, shape.elem_count() + out_elems));
        let (c, fits) = if self.image {
            let (b, c, h, w) = shape.dims4()?;
            (c, (b, h, w) == (f.batch, f.height, f.width))
        } else {
            let (m, c) = shape.dims2()?;
            (c, m == f.num_cells())
        };
        if !fits || self.argmax.len() != f.num_cells() * c {
            candle_core::bail!("{}: gradient {shape:?} for {} recorded cells", self.name(), f.num_cells());
        }
        let out = if self.image {
            float_op!(self.name(), storage, layout, |v| {
                kernels::cells_max_bwd(&kernels::image_to_cells(v, c, f), c, f, &self.argmax)
            })
        } else {
            float_op!(self.name(), storage, layout, |v| kernels::cells_max_bwd(v, c, f, &self.argmax))
        };
        Ok((out, Shape::from((f.num_points(), c))))
    }
}
