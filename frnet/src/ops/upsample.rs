//! Bilinear upsampling with align_corners=True (the fusion head's `F.interpolate`, design §3.2),
//! written as `Y = A_h · X · A_wᵀ` with fixed interpolation matrices because candle's
//! `upsample_bilinear2d` has no CPU backward pass.

use candle_core::{DType, Device, Result, Tensor};

/// The `[out, in]` matrix of 1-D linear interpolation with align_corners=True: output `i` samples
/// input position `i·(in−1)/(out−1)`.
pub fn bilinear_matrix(out: usize, input: usize, dtype: DType, device: &Device) -> Result<Tensor> {
    let mut a = vec![0f64; out * input];
    for i in 0..out {
        let pos = if out > 1 { i as f64 * (input as f64 - 1.0) / (out as f64 - 1.0) } else { 0.0 };
        let i0 = (pos.floor() as usize).min(input - 1);
        let frac = pos - i0 as f64;
        a[i * input + i0] += 1.0 - frac;
        if frac > 0.0 && i0 + 1 < input {
            a[i * input + i0 + 1] += frac;
        }
    }
    Tensor::from_vec(a, (out, input), device)?.to_dtype(dtype)
}

/// `x [B, C, h, w]` → `[B, C, height, width]`.
pub fn upsample_bilinear(x: &Tensor, height: usize, width: usize) -> Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    if (h, w) == (height, width) {
        return Ok(x.clone());
    }
    let aw_t = bilinear_matrix(width, w, x.dtype(), x.device())?.t()?.contiguous()?; // [w, W]
    let ah = bilinear_matrix(height, h, x.dtype(), x.device())?; // [H, h]
    let rows = x.contiguous()?.broadcast_matmul(&aw_t)?; // [B, C, h, W]
    ah.broadcast_matmul(&rows) // [B, C, H, W]
}
