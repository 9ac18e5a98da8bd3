//! Slice kernels behind the frustum ops: one pass each, parallel with rayon, no atomics.
//!
//! Every kernel splits its *output* into contiguous pieces that one task owns: chunks of rows
//! for `[N, C]` and `[M, C]` (a row finds its cell or pixel through the index), and for
//! `[B, C, h, w]` one task per (scan, block of channels), whose planes are contiguous.
//!
//! Only two kernels touch NCHW, both as blocked transposes between the image and cell rows
//! `[M, C]` (one contiguous run of a plane at a time: the plane stride is a power of two, so
//! reading many planes at one pixel would thrash the cache sets). Everything point-sized works on
//! whole rows: the CSR reductions points → cells and the row expansions cells → points. An op
//! that crosses points ↔ pixels goes through `[M, C]`, which is smaller than `[N, C]` by the
//! points per cell (≈5 at stride 1, ≈250 at stride 8 on a KITTI scan).

use std::sync::Arc;

use candle_core::{Layout, Result, WithDType};
use rayon::prelude::*;

use super::FrustumIndex;

/// Rows (points or cells) per rayon task of the row-parallel kernels.
const ROWS_PER_TASK: usize = 256;
/// Cells per tile of the image → cells transpose: a 64 × 128-channel f32 tile fits L1.
const TILE_CELLS: usize = 64;
/// Pixels per tile of the cells → image transpose.
const TILE_PIXELS: usize = 256;
/// Most channels per task of the cells → image transpose: 16 f32 are one cache line of a row.
const MAX_BLOCK: usize = 16;

/// Dispatches a kernel on F32/F64 contiguous storage; other dtypes are an error.
macro_rules! float_op {
    ($name:expr, $storage:expr, $layout:expr, |$v:ident| $body:expr) => {
        match $storage {
            candle_core::CpuStorage::F32(d) => {
                let $v = $crate::ops::kernels::contiguous(d, $layout, $name)?;
                candle_core::CpuStorage::F32($body)
            }
            candle_core::CpuStorage::F64(d) => {
                let $v = $crate::ops::kernels::contiguous(d, $layout, $name)?;
                candle_core::CpuStorage::F64($body)
            }
            s => candle_core::bail!(
                "{}: unsupported dtype {:?}",
                $name,
                candle_core::backend::BackendStorage::dtype(s)
            ),
        }
    };
}
pub(super) use float_op;

pub(super) fn contiguous<'a, T>(data: &'a [T], layout: &Layout, op: &'static str) -> Result<&'a [T]> {
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => Err(candle_core::Error::RequiresContiguous { op }.bt()),
    }
}

/// The index arrays an op keeps in the autograd graph (shared `Arc`s, no copies).
#[derive(Debug, Clone)]
pub(super) struct Frustum {
    pub batch: usize,
    pub height: usize,
    pub width: usize,
    pub point_pixel: Arc<[u32]>,
    pub point_cell: Arc<[u32]>,
    pub cell_pixel: Arc<[u32]>,
    pub cell_offsets: Arc<[u32]>,
    pub cell_points: Arc<[u32]>,
    pub pixel_cell: Arc<[u32]>,
}

impl Frustum {
    /// Checks that the index's arrays agree in length (its fields are public).
    pub fn new(index: &FrustumIndex, op: &str) -> Result<Self> {
        let (n, m) = (index.point_pixel.len(), index.cell_pixel.len());
        let plane = index.height * index.width;
        if index.point_cell.len() != n
            || index.cell_points.len() != n
            || index.cell_offsets.len() != m + 1
            || index.pixel_cell.len() != index.batch_size * plane
        {
            candle_core::bail!("{op}: inconsistent frustum index ({n} points, {m} cells)");
        }
        Ok(Self {
            batch: index.batch_size,
            height: index.height,
            width: index.width,
            point_pixel: index.point_pixel.clone(),
            point_cell: index.point_cell.clone(),
            cell_pixel: index.cell_pixel.clone(),
            cell_offsets: index.cell_offsets.clone(),
            cell_points: index.cell_points.clone(),
            pixel_cell: index.pixel_cell.clone(),
        })
    }

    pub fn num_points(&self) -> usize {
        self.point_pixel.len()
    }

    pub fn num_cells(&self) -> usize {
        self.cell_pixel.len()
    }

    pub fn plane(&self) -> usize {
        self.height * self.width
    }

    fn points_of(&self, cell: usize) -> &[u32] {
        &self.cell_points[self.cell_offsets[cell] as usize..self.cell_offsets[cell + 1] as usize]
    }
}

/// Channels per task of the cells → image transpose: enough tasks for the pool.
fn channel_block(c: usize, batch: usize) -> usize {
    let per_batch = (4 * rayon::current_num_threads()).div_ceil(batch.max(1));
    c.div_ceil(per_batch).clamp(4.min(c).max(1), MAX_BLOCK)
}

/// `image [B, C, h, w]` → `[M, C]`, every cell's pixel.
pub(super) fn image_to_cells<T: WithDType>(image: &[T], c: usize, f: &Frustum) -> Vec<T> {
    let hw = f.plane();
    let mut out = vec![T::zero(); f.num_cells() * c];
    if out.is_empty() {
        return out;
    }
    out.par_chunks_mut(c * TILE_CELLS).enumerate().for_each(|(task, tile)| {
        let pix = &f.cell_pixel[task * TILE_CELLS..][..tile.len() / c];
        let mut base = [0usize; TILE_CELLS];
        for (o, &p) in base.iter_mut().zip(pix) {
            let p = p as usize;
            *o = (p / hw) * c * hw + p % hw;
        }
        // Channel by channel: the tile's pixels are ascending, so each plane is read in one
        // short run; the tile itself stays in L1.
        for ch in 0..c {
            let plane = &image[ch * hw..];
            for (row, &at) in tile.chunks_exact_mut(c).zip(&base[..pix.len()]) {
                row[ch] = plane[at];
            }
        }
    });
    out
}

/// `cells [M, C]` → `image [B, C, h, w]`, each cell's row at its pixel, empty pixels 0.
pub(super) fn cells_to_image<T: WithDType>(cells: &[T], c: usize, f: &Frustum) -> Vec<T> {
    let hw = f.plane();
    let mut out = vec![T::zero(); f.batch * c * hw];
    if out.is_empty() {
        return out;
    }
    let block = channel_block(c, f.batch);
    let tasks: Vec<(usize, usize, &mut [T])> = out
        .chunks_mut(c * hw)
        .enumerate()
        .flat_map(|(b, img)| img.chunks_mut(block * hw).enumerate().map(move |(j, p)| (b, j * block, p)))
        .collect();
    tasks.into_par_iter().for_each(|(b, c0, planes)| {
        let pixel_cell = &f.pixel_cell[b * hw..][..hw];
        // A run of pixels per channel: the cell rows it reads (one line per block) stay in L1
        // across the block's channels, and the plane is written in order.
        for q0 in (0..hw).step_by(TILE_PIXELS) {
            let cells_here = &pixel_cell[q0..hw.min(q0 + TILE_PIXELS)];
            for (k, plane) in planes.chunks_exact_mut(hw).enumerate() {
                let col = cells.get(c0 + k..).unwrap_or_default(); // no cells: every pixel is empty
                for (o, &m) in plane[q0..].iter_mut().zip(cells_here) {
                    *o = if m == u32::MAX { T::zero() } else { col[m as usize * c] };
                }
            }
        }
    });
    out
}

/// Elements per block of [`build_rows`]: blocks of 16 measured 1.6× slower, of 512 no faster.
const BLOCK: usize = 128;

/// A fresh `[rows, c]` buffer, built in parallel from blocks of [`BLOCK`] elements that
/// `fill(row, col, dst)` writes (columns `col..col + dst.len()` of `row`), without zero-filling
/// it first: rayon collects the blocks straight into the new vector. At `[N, C]` sizes a zero
/// fill costs as much as the copy itself (a 64 MB memset takes ~7 ms here); this builder brought
/// the `[N, C]` row expansion from ~14 ms to ~10 ms (a serial `extend` takes ~8 ms: the copy is
/// bandwidth-bound on this 2-core machine).
fn build_rows<T: WithDType>(rows: usize, c: usize, fill: impl Fn(usize, usize, &mut [T]) + Sync) -> Vec<T> {
    let len = rows * c;
    if len == 0 {
        return Vec::new();
    }
    let mut blocks: Vec<[T; BLOCK]> = Vec::new();
    (0..len.div_ceil(BLOCK))
        .into_par_iter()
        .with_min_len(1024)
        .map_init(
            || (usize::MAX, 0, 0),
            |(next, r, k), blk| {
                // Blocks of one task come in order: step (row, col) instead of dividing.
                if blk != *next {
                    (*r, *k) = (blk * BLOCK / c, blk * BLOCK % c);
                }
                *next = blk + 1;
                let mut out = [T::zero(); BLOCK];
                if *k + BLOCK <= c {
                    fill(*r, *k, &mut out);
                    *k += BLOCK;
                } else {
                    let mut done = 0;
                    while done < BLOCK && *r < rows {
                        let take = (c - *k).min(BLOCK - done);
                        fill(*r, *k, &mut out[done..done + take]);
                        (done, *k) = (done + take, *k + take);
                        if *k == c {
                            (*r, *k) = (*r + 1, 0);
                        }
                    }
                }
                if *k == c {
                    (*r, *k) = (*r + 1, 0);
                }
                out
            },
        )
        .collect_into_vec(&mut blocks);
    let mut out = blocks.into_flattened();
    out.truncate(len);
    out
}

/// `cells [M, C]` → `[N, C]`, every point's cell row.
pub(super) fn cells_to_points<T: WithDType>(cells: &[T], c: usize, f: &Frustum) -> Vec<T> {
    build_rows(f.num_points(), c, |p, k, dst| {
        let at = f.point_cell[p] as usize * c + k;
        dst.copy_from_slice(&cells[at..at + dst.len()]);
    })
}

/// `src [N, C]` → `[M, C]`, the sum over each cell's points, divided by the count with `mean`.
pub(super) fn cells_sum<T: WithDType>(src: &[T], c: usize, f: &Frustum, mean: bool) -> Vec<T> {
    let mut out = vec![T::zero(); f.num_cells() * c];
    if out.is_empty() {
        return out;
    }
    out.par_chunks_mut(c * ROWS_PER_TASK).enumerate().for_each(|(task, chunk)| {
        for (j, row) in chunk.chunks_exact_mut(c).enumerate() {
            let pts = f.points_of(task * ROWS_PER_TASK + j);
            let Some((&first, rest)) = pts.split_first() else { continue };
            row.copy_from_slice(&src[first as usize * c..][..c]);
            for &p in rest {
                for (o, &v) in row.iter_mut().zip(&src[p as usize * c..][..c]) {
                    *o += v;
                }
            }
            if mean {
                let count = T::from_f64(pts.len() as f64);
                for o in row.iter_mut() {
                    *o /= count;
                }
            }
        }
    });
    out
}

/// Backward of the mean: `grad [M, C]` → `[N, C]`, `grad[cell(p)] / count(cell(p))`.
pub(super) fn cells_mean_bwd<T: WithDType>(grad: &[T], c: usize, f: &Frustum) -> Vec<T> {
    build_rows(f.num_points(), c, |p, k, dst| {
        let m = f.point_cell[p] as usize;
        let count = T::from_f64((f.cell_offsets[m + 1] - f.cell_offsets[m]) as f64);
        for (o, &g) in dst.iter_mut().zip(&grad[m * c + k..]) {
            *o = g / count;
        }
    })
}

/// Channels [`cells_max`] updates per step, loaded into registers.
const MAX_LANES: usize = 16;

/// `row = max(row, v)` and `arg = p` where `v` is greater, over [`MAX_LANES`]-channel steps
/// that load, select and store back whole: written per element in place, the compiler turns the
/// select into a branchy conditional store that does not vectorise (measured 2× slower).
#[inline(always)]
fn max_step<T: WithDType, const RECORD: bool>(row: &mut [T], arg: &mut [u32], v: &[T], p: u32) {
    let full = row.len() / MAX_LANES * MAX_LANES;
    for (j, (o, v)) in row[..full].chunks_exact_mut(MAX_LANES).zip(v.chunks_exact(MAX_LANES)).enumerate() {
        let mut best: [T; MAX_LANES] = (&*o).try_into().unwrap();
        let v: &[T; MAX_LANES] = v.try_into().unwrap();
        let mut at = [0u32; MAX_LANES];
        if RECORD {
            at.copy_from_slice(&arg[j * MAX_LANES..][..MAX_LANES]);
        }
        for k in 0..MAX_LANES {
            // Strictly greater keeps the first maximum.
            let greater = v[k] > best[k];
            best[k] = if greater { v[k] } else { best[k] };
            at[k] = if greater { p } else { at[k] };
        }
        o.copy_from_slice(&best);
        if RECORD {
            arg[j * MAX_LANES..][..MAX_LANES].copy_from_slice(&at);
        }
    }
    for k in full..row.len() {
        if v[k] > row[k] {
            row[k] = v[k];
            if RECORD {
                arg[k] = p;
            }
        }
    }
}

/// The rows of [`cells_max`] from cell `cell0` on; `am` is empty unless `RECORD`.
fn max_rows<T: WithDType, const RECORD: bool>(
    src: &[T],
    c: usize,
    f: &Frustum,
    cell0: usize,
    out: &mut [T],
    am: &mut [u32],
) {
    for (j, row) in out.chunks_exact_mut(c).enumerate() {
        let arg = if RECORD { &mut am[j * c..(j + 1) * c] } else { &mut [][..] };
        let Some((&first, rest)) = f.points_of(cell0 + j).split_first() else { continue };
        row.copy_from_slice(&src[first as usize * c..][..c]);
        if RECORD {
            arg.fill(first);
        }
        for &p in rest {
            max_step::<T, RECORD>(row, arg, &src[p as usize * c..][..c], p);
        }
    }
}

/// `src [N, C]` → `[M, C]`, the maximum over each cell's points, and with `record` the point
/// holding each maximum (`[M, C]`; ties go to the first point, torch_scatter's rule).
pub(super) fn cells_max<T: WithDType>(src: &[T], c: usize, f: &Frustum, record: bool) -> (Vec<T>, Vec<u32>) {
    let m = f.num_cells();
    let mut out = vec![T::zero(); m * c];
    let mut argmax = vec![0u32; if record { m * c } else { 0 }];
    if out.is_empty() {
        return (out, argmax);
    }
    let rows = c * ROWS_PER_TASK;
    if record {
        out.par_chunks_mut(rows)
            .zip(argmax.par_chunks_mut(rows))
            .enumerate()
            .for_each(|(t, (o, a))| max_rows::<T, true>(src, c, f, t * ROWS_PER_TASK, o, a));
    } else {
        out.par_chunks_mut(rows)
            .enumerate()
            .for_each(|(t, o)| max_rows::<T, false>(src, c, f, t * ROWS_PER_TASK, o, &mut []));
    }
    (out, argmax)
}

/// Backward of [`cells_max`]: `grad [M, C]` → `[N, C]`, each cell's gradient on its argmax point.
pub(super) fn cells_max_bwd<T: WithDType>(grad: &[T], c: usize, f: &Frustum, argmax: &[u32]) -> Vec<T> {
    build_rows(f.num_points(), c, |p, k, dst| {
        let at = f.point_cell[p] as usize * c + k;
        let (am, g) = (&argmax[at..at + dst.len()], &grad[at..at + dst.len()]);
        for ((o, &a), &g) in dst.iter_mut().zip(am).zip(g) {
            *o = if a == p as u32 { g } else { T::zero() };
        }
    })
}
