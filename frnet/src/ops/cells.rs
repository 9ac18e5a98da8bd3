//! Cell indexing: which frustum cell every point falls in, at one stride (design §1, §10).

use std::sync::Arc;

use candle_core::{Device, Result, Tensor};

/// The occupied cells of a batch at one stride and the maps between points, cells and pixels.
///
/// Pixels are flat indices `b·h·w + v·w + u` into the `[B, h, w]` image at this stride; cells are
/// the occupied pixels in ascending pixel order, which is the order `torch.unique` gives the
/// authors' (b, v, u) rows. The per-point arrays are shared (`Arc`) with the custom ops that keep
/// them in the autograd graph.
#[derive(Debug, Clone)]
pub struct FrustumIndex {
    pub stride: usize,
    pub batch_size: usize,
    /// Image size at this stride.
    pub height: usize,
    pub width: usize,
    /// Pixel of every point.
    pub point_pixel: Arc<[u32]>,
    /// Cell of every point (the inverse index).
    pub point_cell: Arc<[u32]>,
    /// Pixel of every cell, ascending.
    pub cell_pixel: Arc<[u32]>,
    /// Cell of every pixel, `u32::MAX` for an empty pixel (candle's index ops give a zero row).
    pub pixel_cell: Arc<[u32]>,
    /// CSR of points per cell: points of cell m are `cell_points[cell_offsets[m]..cell_offsets[m+1]]`,
    /// in ascending point order.
    pub cell_offsets: Arc<[u32]>,
    pub cell_points: Arc<[u32]>,
    point_pixel_t: Tensor,
    point_cell_t: Tensor,
    pixel_cell_t: Tensor,
}

impl FrustumIndex {
    /// Indexes points, given by batch, row and column on the stride-1 `height × width` grid, at
    /// `stride`: cells are `(b, v/s, u/s)` and the image is `ceil(H/s) × ceil(W/s)`, the size a
    /// chain of stride-2 3×3 convs with padding 1 produces.
    pub fn new(
        batch: &[u32],
        rows: &[u32],
        cols: &[u32],
        batch_size: usize,
        (height, width): (usize, usize),
        stride: usize,
        device: &Device,
    ) -> Result<Self> {
        let n = batch.len();
        if rows.len() != n || cols.len() != n {
            candle_core::bail!("frustum index: {n} batch ids, {} rows, {} cols", rows.len(), cols.len());
        }
        let s = stride.max(1);
        let (h, w) = (height.div_ceil(s), width.div_ceil(s));
        let num_pixels = batch_size * h * w;
        if num_pixels >= u32::MAX as usize || n >= u32::MAX as usize {
            candle_core::bail!("frustum index: {num_pixels} pixels or {n} points do not fit u32 indices");
        }
        let mut point_pixel = Vec::with_capacity(n);
        let mut count = vec![0u32; num_pixels];
        for i in 0..n {
            let (b, v, u) = (batch[i] as usize, rows[i] as usize / s, cols[i] as usize / s);
            if b >= batch_size || v >= h || u >= w {
                candle_core::bail!(
                    "frustum index: point {i} at (b {b}, row {v}, col {u}) is outside {batch_size}x{h}x{w}"
                );
            }
            let p = (b * h + v) * w + u;
            point_pixel.push(p as u32);
            count[p] += 1;
        }
        // Cells in ascending pixel order, and a counting sort of the points by cell.
        let mut pixel_cell = vec![u32::MAX; num_pixels];
        let mut cell_pixel = Vec::new();
        let mut cell_offsets = vec![0u32];
        for (p, &c) in count.iter().enumerate() {
            if c > 0 {
                pixel_cell[p] = cell_pixel.len() as u32;
                cell_pixel.push(p as u32);
                cell_offsets.push(cell_offsets.last().unwrap() + c);
            }
        }
        let point_cell: Vec<u32> = point_pixel.iter().map(|&p| pixel_cell[p as usize]).collect();
        let mut fill: Vec<u32> = cell_offsets[..cell_offsets.len() - 1].to_vec();
        let mut cell_points = vec![0u32; n];
        for (i, &m) in point_cell.iter().enumerate() {
            cell_points[fill[m as usize] as usize] = i as u32;
            fill[m as usize] += 1;
        }
        let point_pixel_t = Tensor::from_slice(&point_pixel, n, device)?;
        let point_cell_t = Tensor::from_slice(&point_cell, n, device)?;
        let pixel_cell_t = Tensor::from_slice(&pixel_cell, num_pixels, device)?;
        Ok(Self {
            stride: s,
            batch_size,
            height: h,
            width: w,
            point_pixel: point_pixel.into(),
            point_cell: point_cell.into(),
            cell_pixel: cell_pixel.into(),
            pixel_cell: pixel_cell.into(),
            cell_offsets: cell_offsets.into(),
            cell_points: cell_points.into(),
            point_pixel_t,
            point_cell_t,
            pixel_cell_t,
        })
    }

    pub fn num_points(&self) -> usize {
        self.point_cell.len()
    }

    pub fn num_cells(&self) -> usize {
        self.cell_pixel.len()
    }

    pub fn num_pixels(&self) -> usize {
        self.pixel_cell.len()
    }

    /// `point_pixel` as a u32 tensor `[N]`.
    pub fn point_pixel_tensor(&self) -> &Tensor {
        &self.point_pixel_t
    }

    /// `point_cell` as a u32 tensor `[N]`.
    pub fn point_cell_tensor(&self) -> &Tensor {
        &self.point_cell_t
    }

    /// `pixel_cell` as a u32 tensor `[B·h·w]` with `u32::MAX` for empty pixels.
    pub fn pixel_cell_tensor(&self) -> &Tensor {
        &self.pixel_cell_t
    }

    /// Number of points in each cell.
    pub fn cell_counts(&self) -> Vec<u32> {
        self.cell_offsets.windows(2).map(|w| w[1] - w[0]).collect()
    }
}
