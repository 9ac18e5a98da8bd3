//! Moving features between points, cells and pixels (paper §3.3: Flat and Inflat).
//!
//! All three are compositions of candle ops whose CPU backward passes are correct
//! (`index_select` → `index_add`, `index_add` → `index_select`); see
//! `../shared/design/cpu-performance.md` for why `scatter_add` and `index_select` on dim 1 are
//! avoided.

use candle_core::{Result, Tensor};

use super::{scatter_max, FrustumIndex};

/// Mean of the point features `src [N, C]` over each cell → `[M, C]`.
pub fn scatter_mean(src: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (n, c) = src.dims2()?;
    if n != index.num_points() {
        candle_core::bail!("scatter_mean: {n} feature rows for {} indexed points", index.num_points());
    }
    let m = index.num_cells();
    let src = src.contiguous()?;
    let sums =
        Tensor::zeros((m, c), src.dtype(), src.device())?.index_add(index.point_cell_tensor(), &src, 0)?;
    let counts: Vec<f64> = index.cell_counts().iter().map(|&k| k as f64).collect();
    let counts = Tensor::from_vec(counts, (m, 1), src.device())?.to_dtype(src.dtype())?;
    sums.broadcast_div(&counts)
}

/// Cell features `[M, C]` → the image `[B, C, h, w]`; pixels without a cell are 0.
pub fn cells_to_image(cells: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (m, c) = cells.dims2()?;
    if m != index.num_cells() {
        candle_core::bail!("cells_to_image: {m} cell rows for {} indexed cells", index.num_cells());
    }
    // Cell-major rows copied into pixel-major rows; `u32::MAX` pixels get a zero row.
    let pixels = cells.index_select(index.pixel_cell_tensor(), 0)?; // [B·h·w, C]
    pixels.reshape((index.batch_size, index.height, index.width, c))?.permute((0, 3, 1, 2))?.contiguous()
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
    // Pixel-major rows so that the gather is a row copy and its backward a row index_add.
    let rows = image.permute((0, 2, 3, 1))?.contiguous()?.reshape((b * h * w, c))?;
    rows.index_select(index.point_pixel_tensor(), 0)
}

/// Point features `[N, C]` → the max-pooled image `[B, C, h, w]` (point→frustum→pixel).
pub fn points_to_image_max(src: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    cells_to_image(&scatter_max(src, index)?, index)
}
