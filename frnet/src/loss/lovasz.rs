//! Lovász-softmax loss (Berman et al. 2018) as mmdet3d's `LovaszLoss` computes it for FRNet's 2D
//! auxiliary heads (design `frnet-architecture.md` §4: weight 1.5, "present" classes, per-image off).
//!
//! The sort and the Lovász gradient run on the host: candle's `cumsum` is an O(N²) matmul
//! (`cpu-performance.md` §1), and the sort permutation is piecewise constant, so the loss is
//! `Σ e ⊙ W` with a constant weight matrix `W` and stays differentiable in the errors `e`.

use candle_core::{bail, DType, Result, Tensor};
use rayon::prelude::*;

/// Lovász-softmax of image logits `[B, C, H, W]` against u32 labels `[B, H, W]`.
///
/// Softmax over C; the batch is flattened to B·H·W pixels and pixels labelled `ignore_index` are
/// dropped. Only classes that occur among the remaining labels take part ("present" mode). For each
/// of them the errors `|fg − p_c|` are sorted in descending order and dotted with the Lovász gradient
/// of the sorted foreground indicator; the result is the mean over present classes. Returns a
/// rank-0 tensor, 0 (with a zero gradient) when no pixel is valid.
///
/// Ties in the sort are broken by pixel order (a stable descending sort); PyTorch's unstable sort
/// may order ties differently, which changes the gradient split between tied pixels but not the
/// loss value. A label `>= C` that is not `ignore_index` is an error.
pub fn lovasz_softmax(logits: &Tensor, target: &Tensor, ignore_index: u32) -> Result<Tensor> {
    let ok = logits.rank() == 4 && target.rank() == 3 && {
        let (b, _, h, w) = logits.dims4()?;
        target.dims3()? == (b, h, w)
    };
    if !ok || target.dtype() != DType::U32 {
        bail!(
            "lovasz_softmax: logits {:?} must be [B, C, H, W] and target {:?} u32 [B, H, W]",
            logits.shape(),
            target.shape()
        );
    }
    let (b, c, h, w) = logits.dims4()?;
    let n = b * h * w;
    let labels = target.flatten_all()?.to_vec1::<u32>()?;
    let mut rows = Vec::with_capacity(n);
    let mut valid_labels = Vec::with_capacity(n);
    for (i, &l) in labels.iter().enumerate() {
        if l == ignore_index {
            continue;
        }
        if l as usize >= c {
            bail!("lovasz_softmax: label {l} at pixel {i} is >= {c} classes and is not the ignore index");
        }
        rows.push(i as u32);
        valid_labels.push(l);
    }
    if rows.is_empty() {
        // Kept attached to the graph so callers always find a (zero) gradient; not `affine(0, 0)`,
        // which candle's backward prunes.
        return logits.sum_all()?.mul(&Tensor::zeros((), logits.dtype(), logits.device())?);
    }
    let dev = logits.device();
    let p_valid = rows.len();
    // [N, C] in (b, v, u) order, as mmdet3d's flatten_probs; `softmax` (not softmax_last_dim, which
    // has no backward).
    let probs = candle_nn::ops::softmax(&logits.permute((0, 2, 3, 1))?.reshape((n, c))?, 1)?;
    let probs = if p_valid == n { probs } else { probs.index_select(&Tensor::new(rows, dev)?, 0)? };
    let lab = Tensor::from_vec(valid_labels.clone(), (p_valid, 1), dev)?;
    let classes = Tensor::arange(0u32, c as u32, dev)?.unsqueeze(0)?;
    let fg = lab.broadcast_eq(&classes)?.to_dtype(logits.dtype())?; // [P, C] one-hot
    let err = fg.sub(&probs)?.abs()?; // [P, C]
    let err_host = err.to_dtype(DType::F64)?.flatten_all()?.to_vec1::<f64>()?;
    let (weights, present) = lovasz_weights(&err_host, &valid_labels, c);
    let weights = Tensor::from_vec(weights, (p_valid, c), dev)?.to_dtype(logits.dtype())?;
    err.mul(&weights)?.sum_all()?.affine(1.0 / present as f64, 0.0)
}

/// The constant weight matrix `W` `[P, C]` (row-major) with `Σ_i e[i,c]·W[i,c]` = the dot product of
/// class c's descending-sorted errors with the Lovász gradient of its sorted foreground; columns of
/// absent classes are 0. Also returns the number of present classes (≥ 1 when `labels` is
/// non-empty).
fn lovasz_weights(err: &[f64], labels: &[u32], c: usize) -> (Vec<f64>, usize) {
    let p = labels.len();
    let mut counts = vec![0usize; c];
    for &l in labels {
        counts[l as usize] += 1;
    }
    let present: Vec<usize> = (0..c).filter(|&k| counts[k] > 0).collect();
    let columns: Vec<(usize, Vec<f64>)> = present
        .par_iter()
        .map(|&k| {
            // Errors are >= 0, so their f64 bit patterns order like the values; `!bits` turns the
            // ascending tuple sort into a descending-error sort with ties by pixel index.
            let mut order: Vec<(u64, u32)> = (0..p).map(|i| (!err[i * c + k].to_bits(), i as u32)).collect();
            order.sort_unstable();
            let gts = counts[k] as f64;
            let (mut cum_fg, mut cum_bg, mut prev) = (0.0f64, 0.0f64, 0.0f64);
            let mut col = vec![0.0f64; p];
            for &(_, i) in &order {
                if labels[i as usize] as usize == k {
                    cum_fg += 1.0;
                } else {
                    cum_bg += 1.0;
                }
                // gts > 0 for a present class, so the union is never 0.
                let jaccard = 1.0 - (gts - cum_fg) / (gts + cum_bg);
                col[i as usize] = jaccard - prev;
                prev = jaccard;
            }
            (k, col)
        })
        .collect();
    let mut weights = vec![0.0f64; p * c];
    for (k, col) in &columns {
        for (i, &v) in col.iter().enumerate() {
            weights[i * c + k] = v;
        }
    }
    (weights, present.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Straight transcription of the reference algorithm in f64: softmax, drop ignored, then per
    /// present class sort, cumsum, Lovász gradient, dot.
    fn brute_force(
        logits: &[f64],
        labels: &[u32],
        (b, c, h, w): (usize, usize, usize, usize),
        ign: u32,
    ) -> f64 {
        let mut probs = Vec::new(); // [pixel][class] of valid pixels
        let mut lab = Vec::new();
        for bi in 0..b {
            for y in 0..h {
                for x in 0..w {
                    let l = labels[(bi * h + y) * w + x];
                    if l == ign {
                        continue;
                    }
                    let z: Vec<f64> = (0..c).map(|k| logits[((bi * c + k) * h + y) * w + x]).collect();
                    let m = z.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                    let s: f64 = z.iter().map(|v| (v - m).exp()).sum();
                    probs.push(z.iter().map(|v| (v - m).exp() / s).collect::<Vec<_>>());
                    lab.push(l);
                }
            }
        }
        let mut losses = Vec::new();
        for k in 0..c {
            let fg: Vec<f64> = lab.iter().map(|&l| (l as usize == k) as u8 as f64).collect();
            if fg.iter().sum::<f64>() == 0.0 {
                continue;
            }
            let mut pairs: Vec<(f64, f64)> =
                fg.iter().zip(&probs).map(|(&f, p)| ((f - p[k]).abs(), f)).collect();
            pairs.sort_by(|a, b| b.0.partial_cmp(&a.0).unwrap());
            let gts: f64 = fg.iter().sum();
            let mut cum = (0.0, 0.0);
            let mut jac = Vec::new();
            for &(_, f) in &pairs {
                cum.0 += f;
                cum.1 += 1.0 - f;
                jac.push(1.0 - (gts - cum.0) / (gts + cum.1));
            }
            let grad: Vec<f64> =
                (0..jac.len()).map(|i| if i == 0 { jac[0] } else { jac[i] - jac[i - 1] }).collect();
            losses.push(pairs.iter().zip(&grad).map(|(e, g)| e.0 * g).sum::<f64>());
        }
        losses.iter().sum::<f64>() / losses.len() as f64
    }

    fn random_case(seed: u64, dims: (usize, usize, usize, usize), ign: u32) -> (Vec<f64>, Vec<u32>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (b, c, h, w) = dims;
        let logits = (0..b * c * h * w).map(|_| rng.random_range(-3.0..3.0)).collect();
        // Labels use only the first c-1 classes (the last one stays absent) plus ~25% ignore.
        let labels = (0..b * h * w)
            .map(|_| if rng.random_bool(0.25) { ign } else { rng.random_range(0..c as u32 - 1) })
            .collect();
        (logits, labels)
    }

    #[test]
    fn matches_brute_force() {
        let dims = (2, 5, 3, 4);
        for (seed, ign) in [(1, 255), (2, 4), (3, 0)] {
            let (logits, labels) = random_case(seed, dims, ign);
            let want = brute_force(&logits, &labels, dims, ign);
            let t = Tensor::from_vec(labels.clone(), (dims.0, dims.2, dims.3), &Device::Cpu).unwrap();
            let x = Tensor::from_vec(logits.clone(), dims, &Device::Cpu).unwrap();
            let got64 = lovasz_softmax(&x, &t, ign).unwrap().to_scalar::<f64>().unwrap();
            assert!((got64 - want).abs() < 1e-12, "seed {seed}: f64 {got64} vs {want}");
            let x32 = x.to_dtype(DType::F32).unwrap();
            let got32 = lovasz_softmax(&x32, &t, ign).unwrap().to_scalar::<f32>().unwrap() as f64;
            assert!((got32 - want).abs() < 1e-5, "seed {seed}: f32 {got32} vs {want}");
        }
    }

    /// Logits at ignored pixels must not matter; without ignored pixels the index_select path is
    /// skipped and must agree with the brute force too.
    #[test]
    fn ignored_pixels_do_not_contribute() {
        let dims = (1, 3, 2, 3);
        let (mut logits, labels) = random_case(7, dims, 9);
        let t = Tensor::from_vec(labels.clone(), (1, 2, 3), &Device::Cpu).unwrap();
        let a =
            lovasz_softmax(&Tensor::from_vec(logits.clone(), dims, &Device::Cpu).unwrap(), &t, 9).unwrap();
        for (i, &l) in labels.iter().enumerate() {
            if l == 9 {
                for k in 0..3 {
                    logits[k * 6 + i] += 10.0;
                }
            }
        }
        let b = lovasz_softmax(&Tensor::from_vec(logits, dims, &Device::Cpu).unwrap(), &t, 9).unwrap();
        assert_eq!(a.to_scalar::<f64>().unwrap(), b.to_scalar::<f64>().unwrap());
        // Relabel the would-be ignored pixels as class 0: no pixel is ignored now.
        let (logits, labels) = random_case(8, dims, 1000);
        let labels: Vec<u32> = labels.iter().map(|&l| if l == 1000 { 0 } else { l }).collect();
        let want = brute_force(&logits, &labels, dims, 1000);
        let t = Tensor::from_vec(labels, (1, 2, 3), &Device::Cpu).unwrap();
        let x = Tensor::from_vec(logits, dims, &Device::Cpu).unwrap();
        let got = lovasz_softmax(&x, &t, 1000).unwrap().to_scalar::<f64>().unwrap();
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    }

    /// Hand case: one pixel of class 0 with p0 = 1/2 (two equal logits). Only class 0 is present,
    /// gts = 1, the single error 1/2 gets Jaccard weight 1 - 0/1 = 1, so the loss is 0.5.
    #[test]
    fn single_pixel_known_answer() {
        let x = Tensor::from_vec(vec![0.0f32, 0.0], (1, 2, 1, 1), &Device::Cpu).unwrap();
        let t = Tensor::from_vec(vec![0u32], (1, 1, 1), &Device::Cpu).unwrap();
        let got = lovasz_softmax(&x, &t, 255).unwrap().to_scalar::<f32>().unwrap();
        assert!((got - 0.5).abs() < 1e-7, "{got}");
    }

    #[test]
    fn all_ignored_is_zero_with_zero_gradient() {
        let v = candle_core::Var::from_tensor(&Tensor::ones((2, 3, 2, 2), DType::F32, &Device::Cpu).unwrap())
            .unwrap();
        let t = Tensor::full(2u32, (2, 2, 2), &Device::Cpu).unwrap();
        let loss = lovasz_softmax(v.as_tensor(), &t, 2).unwrap();
        assert_eq!(loss.rank(), 0);
        assert_eq!(loss.to_scalar::<f32>().unwrap(), 0.0);
        let g = loss.backward().unwrap();
        let g = g.get(v.as_tensor()).unwrap().abs().unwrap().sum_all().unwrap();
        assert_eq!(g.to_scalar::<f32>().unwrap(), 0.0);
    }

    #[test]
    fn bad_label_is_an_error() {
        let x = Tensor::zeros((1, 2, 1, 2), DType::F32, &Device::Cpu).unwrap();
        let t = Tensor::from_vec(vec![0u32, 2], (1, 1, 2), &Device::Cpu).unwrap();
        assert!(lovasz_softmax(&x, &t, 255).is_err());
        assert!(lovasz_softmax(&x, &t, 2).is_ok());
    }
}
