//! Global gradient-norm clipping, as `torch.nn.utils.clip_grad_norm_` (FRNet's own configs
//! clip nothing, design §7; it is here as an option and for logging the norm).

use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, DType, Storage, Tensor, Var};
use rayon::prelude::*;

/// Elements per task when summing squares; fixed, so the sum's rounding does not depend on the
/// number of threads.
const CHUNK: usize = 1 << 16;

/// The global L2 norm over the gradients of `params` that have one in `grads` (parameters
/// without a gradient are skipped, as PyTorch skips `p.grad is None`). Squares are summed in
/// f64 in a fixed order, so the result is reproducible. NaN or infinite gradients give a NaN
/// or infinite norm.
pub fn grad_norm(grads: &GradStore, params: &[(String, Var)]) -> candle_core::Result<f64> {
    let sums: Vec<f64> = params
        .par_iter()
        .filter_map(|(_, p)| grads.get(p.as_tensor()))
        .map(sum_squares)
        .collect::<candle_core::Result<_>>()?;
    Ok(sums.iter().sum::<f64>().sqrt())
}

/// Clips the gradients of `params` in `grads` to a global L2 norm of at most `max_norm`, as
/// `torch.nn.utils.clip_grad_norm_(params, max_norm)`: when the norm exceeds `max_norm`, every
/// gradient is multiplied by `max_norm / (norm + 1e-6)` (its entry in the store is replaced by
/// the scaled tensor). Returns the norm before clipping. A non-finite norm is returned as is
/// and nothing is scaled (the caller stops the run); `max_norm = inf` only measures.
pub fn clip_grad_norm(
    grads: &mut GradStore,
    params: &[(String, Var)],
    max_norm: f64,
) -> candle_core::Result<f64> {
    let norm = grad_norm(grads, params)?;
    if norm.is_finite() && max_norm.is_finite() && norm > max_norm {
        let scale = max_norm / (norm + 1e-6);
        for (_, p) in params {
            if let Some(g) = grads.get(p.as_tensor()) {
                let scaled = g.affine(scale, 0.0)?;
                grads.insert(p.as_tensor(), scaled);
            }
        }
    }
    Ok(norm)
}

/// Sum of squares of one tensor in f64: read in place for contiguous f32 on the CPU, through
/// an f64 copy otherwise.
fn sum_squares(t: &Tensor) -> candle_core::Result<f64> {
    if t.device().is_cpu() && t.dtype() == DType::F32 {
        let (storage, layout) = t.storage_and_layout();
        if let (Storage::Cpu(CpuStorage::F32(data)), Some((start, end))) =
            (&*storage, layout.contiguous_offsets())
        {
            let parts: Vec<f64> = data[start..end]
                .par_chunks(CHUNK)
                .map(|c| c.iter().map(|&x| f64::from(x) * f64::from(x)).sum::<f64>())
                .collect();
            return Ok(parts.iter().sum());
        }
    }
    t.to_dtype(DType::F64)?.sqr()?.sum_all()?.to_scalar::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// Two parameters with hand-made gradients [3, 4] and [[12]] (norm sqrt(9+16+144) = 13) and
    /// a third without a gradient.
    fn setup() -> (Vec<(String, Var)>, GradStore) {
        let dev = Device::Cpu;
        let a = Var::zeros(2, DType::F32, &dev).unwrap();
        let b = Var::zeros((1, 1), DType::F32, &dev).unwrap();
        let c = Var::zeros(3, DType::F32, &dev).unwrap();
        // A GradStore comes only from backward: d/da (g . a) = g.
        let ga = Tensor::new(&[3f32, 4.0], &dev).unwrap();
        let gb = Tensor::new(&[[12f32]], &dev).unwrap();
        let loss = (a.as_tensor() * &ga).unwrap().sum_all().unwrap();
        let loss = (loss + (b.as_tensor() * &gb).unwrap().sum_all().unwrap()).unwrap();
        let grads = loss.backward().unwrap();
        let params = vec![("a".into(), a), ("b".into(), b), ("c".into(), c)];
        (params, grads)
    }

    fn grad(grads: &GradStore, params: &[(String, Var)], i: usize) -> Vec<f32> {
        grads.get(params[i].1.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap()
    }

    #[test]
    fn known_norm_and_clipping() {
        let (params, mut grads) = setup();
        assert!(grads.get(params[2].1.as_tensor()).is_none());
        assert_eq!(grad_norm(&grads, &params).unwrap(), 13.0);
        // Below / at the threshold and with max_norm = inf: nothing changes.
        for max in [13.0, 100.0, f64::INFINITY] {
            assert_eq!(clip_grad_norm(&mut grads, &params, max).unwrap(), 13.0);
            assert_eq!(grad(&grads, &params, 0), vec![3.0, 4.0]);
            assert_eq!(grad(&grads, &params, 1), vec![12.0]);
        }
        // Clip to 6.5: scale 6.5 / (13 + 1e-6).
        assert_eq!(clip_grad_norm(&mut grads, &params, 6.5).unwrap(), 13.0);
        let s = 6.5 / (13.0 + 1e-6);
        let want = [3.0 * s, 4.0 * s, 12.0 * s];
        let got = [grad(&grads, &params, 0), grad(&grads, &params, 1)].concat();
        for (g, w) in got.iter().zip(want) {
            assert!((f64::from(*g) - w).abs() < 1e-6, "{got:?} vs {want:?}");
        }
        let after = grad_norm(&grads, &params).unwrap();
        assert!((after - 6.5).abs() < 1e-5, "{after}");
    }

    #[test]
    fn non_finite_norm_is_returned_unclipped() {
        let dev = Device::Cpu;
        let a = Var::zeros(2, DType::F32, &dev).unwrap();
        let g = Tensor::new(&[f32::INFINITY, 1.0], &dev).unwrap();
        let mut grads = (a.as_tensor() * &g).unwrap().sum_all().unwrap().backward().unwrap();
        let params = vec![("a".to_string(), a)];
        assert_eq!(clip_grad_norm(&mut grads, &params, 1.0).unwrap(), f64::INFINITY);
        assert_eq!(grad(&grads, &params, 0), vec![f32::INFINITY, 1.0]);
    }

    #[test]
    fn matches_naive_sum_on_large_and_strided_grads() {
        let dev = Device::Cpu;
        let n = 3 * CHUNK + 17;
        let vals: Vec<f32> = (0..n).map(|i| ((i * 7919 % 1000) as f32 - 500.0) / 250.0).collect();
        let naive: f64 = vals.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>();
        let t = Tensor::from_vec(vals, n, &dev).unwrap();
        let fast = sum_squares(&t).unwrap();
        assert!((fast - naive).abs() <= 1e-12 * naive, "{fast} vs {naive}");
        // A transposed (non-contiguous) view goes through the generic path.
        let m = Tensor::arange(0f32, 6.0, &dev).unwrap().reshape((2, 3)).unwrap().t().unwrap();
        assert_eq!(sum_squares(&m).unwrap(), 55.0);
    }
}
