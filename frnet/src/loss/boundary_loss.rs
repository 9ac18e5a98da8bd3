//! Boundary loss (BF1, Bokhovkin et al. 2019) of FRNet's 2D auxiliary heads (design
//! `frnet-architecture.md` §4, F: frnet/models/losses/boundary_loss.py; weight 1.0, θ0 = 3).
//!
//! candle's `max_pool2d` backward is wrong and has no padding (`cpu-performance.md` §1). The 3×3
//! pool's arg-max is piecewise constant, so it is found on the host and the pooled value is a
//! `gather` (exact gradient): forward + backward is about 1.7× faster than shifted `maximum`s over
//! `narrow` views (whose backward makes a dozen full-size passes per `maximum`) at [4, 20, 64, 512].

use candle_core::{bail, DType, Result, Tensor};
use rayon::prelude::*;

/// Smoothing term of the precision, recall and F1 denominators, as in the authors' code.
const EPS: f64 = 1e-7;

/// Boundary F1 loss of image logits `[B, C, H, W]` against u32 labels `[B, H, W]` with values `< C`.
///
/// p = softmax over C; g = one-hot(label) over **all** C channels: the ignore class is a normal
/// channel here, as in the authors' code (design §4, §10). With `b(x) = maxpool3×3(1 − x) − (1 − x)`
/// (stride 1, pad 1 with −inf: a pixel's boundary response), per (sample, class) over H·W:
/// P = Σ b(p)·b(g) / (Σ b(p) + ε), R = Σ b(p)·b(g) / (Σ b(g) + ε), BF1 = 2PR / (P + R + ε),
/// and the loss is the mean of 1 − BF1 over samples and classes (a rank-0 tensor).
///
/// The pool's gradient goes to one window arg-max (the first in row-major window order on ties),
/// as PyTorch's `max_pool2d` does.
pub fn boundary_loss(logits: &Tensor, target: &Tensor) -> Result<Tensor> {
    boundary_f1(logits, target, None)
}

/// [`boundary_loss`] that does not train class `ignore`: its channel leaves the mean over
/// classes, and pixels labelled `ignore` leave every class's sums (their `b(p)` and `b(g)` count
/// zero). Mixed scans use it (our reading, semi/README.md), so a region of rejected
/// pseudo-labels does not teach the heads to predict "ignore" on real points.
pub fn boundary_loss_skipping(logits: &Tensor, target: &Tensor, ignore: u32) -> Result<Tensor> {
    boundary_f1(logits, target, Some(ignore))
}

fn boundary_f1(logits: &Tensor, target: &Tensor, ignore: Option<u32>) -> Result<Tensor> {
    let ok = logits.rank() == 4 && target.rank() == 3 && {
        let (b, _, h, w) = logits.dims4()?;
        target.dims3()? == (b, h, w)
    };
    if !ok || target.dtype() != DType::U32 {
        bail!(
            "boundary_loss: logits {:?} must be [B, C, H, W] and target {:?} u32 [B, H, W]",
            logits.shape(),
            target.shape()
        );
    }
    let (b, c, h, w) = logits.dims4()?;
    let labels = target.flatten_all()?.to_vec1::<u32>()?;
    // A label >= C would silently give an all-zero one-hot column; reject it instead.
    if let Some(l) = labels.iter().find(|&&l| l as usize >= c) {
        bail!("boundary_loss: label {l} is >= the {c} logit channels");
    }
    let dev = logits.device();
    // maxpool(1 − p) − (1 − p) = p − p[argmin over the window]: one gather, and no padding
    // because the window is clipped to the image, which is exactly −inf padding. The arg-min is
    // found in the input's own precision, so f64 runs (the gradient tests) see no new ties.
    let p = candle_nn::ops::softmax(logits, 1)?.flatten_all()?; // [B·C·H·W]
    let argmin = match p.dtype() {
        DType::F64 => window_argmin(&p.to_vec1::<f64>()?, h, w),
        _ => window_argmin(&p.to_dtype(DType::F32)?.to_vec1::<f32>()?, h, w),
    };
    let argmin = Tensor::from_vec(argmin, p.elem_count(), dev)?;
    let mut pb = p.sub(&p.gather(&argmin, 0)?)?.reshape((b, c, h * w))?;
    let mut gb = Tensor::from_vec(label_boundary(&labels, b, c, h, w), (b, c, h * w), dev)?
        .to_dtype(logits.dtype())?;
    if let Some(ignore) = ignore {
        let valid: Vec<f32> = labels.iter().map(|&l| (l != ignore) as u8 as f32).collect();
        let valid = Tensor::from_vec(valid, (b, 1, h * w), dev)?.to_dtype(logits.dtype())?;
        let keep: Vec<u32> = (0..c as u32).filter(|&k| k != ignore).collect();
        let keep = Tensor::from_vec(keep.clone(), keep.len(), dev)?;
        pb = pb.broadcast_mul(&valid)?.index_select(&keep, 1)?;
        gb = gb.broadcast_mul(&valid)?.index_select(&keep, 1)?;
    }
    let inter = pb.mul(&gb)?.sum(2)?; // [B, C]
    let precision = inter.div(&(pb.sum(2)? + EPS)?)?;
    let recall = inter.div(&(gb.sum(2)? + EPS)?)?;
    let bf1 = (precision.mul(&recall)? * 2.0)?.div(&((&precision + &recall)? + EPS)?)?;
    bf1.affine(-1.0, 1.0)?.mean_all()
}

/// For every element of a stack of `H × W` planes, the flat index of the smallest value in its
/// 3×3 window clipped to the plane (the first in row-major window order on ties). Separable: the
/// first minimum of each 1×3 row window, then the first (topmost) minimum of three of those.
fn window_argmin<T: PartialOrd + Copy + Sync>(x: &[T], h: usize, w: usize) -> Vec<u32> {
    let mut out = vec![0u32; x.len()];
    if x.is_empty() {
        return out;
    }
    out.par_chunks_mut(h * w).enumerate().for_each(|(plane, out)| {
        let base = plane * h * w;
        let v = &x[base..base + h * w];
        let mut row_arg = vec![0usize; h * w];
        for y in 0..h {
            for xx in 0..w {
                let mut best = y * w + xx.saturating_sub(1);
                for j in best + 1..=y * w + (xx + 1).min(w - 1) {
                    if v[j] < v[best] {
                        best = j;
                    }
                }
                row_arg[y * w + xx] = best;
            }
        }
        for y in 0..h {
            let (lo, hi) = (y.saturating_sub(1), (y + 1).min(h - 1));
            for xx in 0..w {
                let mut best = row_arg[lo * w + xx];
                for r in lo + 1..=hi {
                    let cand = row_arg[r * w + xx];
                    if v[cand] < v[best] {
                        best = cand;
                    }
                }
                out[y * w + xx] = (base + best) as u32;
            }
        }
    });
    out
}

/// `b(g)` of the one-hot labels, `[B, C, H·W]`: for a 0/1 map, `maxpool(1 − g) − (1 − g)` is 1
/// exactly at pixels of class k that have a neighbour (3×3, inside the image) of another class.
fn label_boundary(labels: &[u32], b: usize, c: usize, h: usize, w: usize) -> Vec<f32> {
    let mut out = vec![0f32; b * c * h * w];
    out.par_chunks_mut(c * h * w).enumerate().for_each(|(bi, out)| {
        let lab = &labels[bi * h * w..(bi + 1) * h * w];
        for y in 0..h {
            for x in 0..w {
                let l = lab[y * w + x];
                let edge = (y.saturating_sub(1)..(y + 2).min(h))
                    .any(|r| (x.saturating_sub(1)..(x + 2).min(w)).any(|cc| lab[r * w + cc] != l));
                if edge {
                    out[l as usize * h * w + y * w + x] = 1.0;
                }
            }
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Direct f64 transcription: explicit 3×3 windows with −inf padding.
    fn naive(logits: &[f64], labels: &[u32], dims: (usize, usize, usize, usize)) -> f64 {
        naive_skipping(logits, labels, dims, None)
    }

    /// `ignore`: its channel is left out and its pixels count zero in every sum.
    fn naive_skipping(
        logits: &[f64],
        labels: &[u32],
        (b, c, h, w): (usize, usize, usize, usize),
        ignore: Option<u32>,
    ) -> f64 {
        let at = |bi: usize, k: usize, y: usize, x: usize| ((bi * c + k) * h + y) * w + x;
        let mut p = vec![0.0; logits.len()];
        let mut g = vec![0.0; logits.len()];
        for bi in 0..b {
            for y in 0..h {
                for x in 0..w {
                    let m = (0..c).map(|k| logits[at(bi, k, y, x)]).fold(f64::NEG_INFINITY, f64::max);
                    let s: f64 = (0..c).map(|k| (logits[at(bi, k, y, x)] - m).exp()).sum();
                    for k in 0..c {
                        p[at(bi, k, y, x)] = (logits[at(bi, k, y, x)] - m).exp() / s;
                        g[at(bi, k, y, x)] = (labels[(bi * h + y) * w + x] as usize == k) as u8 as f64;
                    }
                }
            }
        }
        let bnd = |v: &[f64], bi, k, y: usize, x: usize| {
            let mut m = f64::NEG_INFINITY;
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (yy, xx) = (y as i64 + dy, x as i64 + dx);
                    let inside = yy >= 0 && xx >= 0 && (yy as usize) < h && (xx as usize) < w;
                    let val =
                        if inside { 1.0 - v[at(bi, k, yy as usize, xx as usize)] } else { f64::NEG_INFINITY };
                    m = m.max(val);
                }
            }
            m - (1.0 - v[at(bi, k, y, x)])
        };
        let (mut total, mut terms) = (0.0, 0);
        for bi in 0..b {
            for k in (0..c).filter(|&k| Some(k as u32) != ignore) {
                terms += 1;
                let (mut inter, mut sp, mut sg) = (0.0, 0.0, 0.0);
                for y in 0..h {
                    for x in 0..w {
                        if Some(labels[(bi * h + y) * w + x]) == ignore {
                            continue;
                        }
                        let (pb, gb) = (bnd(&p, bi, k, y, x), bnd(&g, bi, k, y, x));
                        inter += pb * gb;
                        sp += pb;
                        sg += gb;
                    }
                }
                let (pr, rc) = (inter / (sp + 1e-7), inter / (sg + 1e-7));
                total += 1.0 - 2.0 * pr * rc / (pr + rc + 1e-7);
            }
        }
        total / terms as f64
    }

    #[test]
    fn matches_naive_reference() {
        let dims = (2, 4, 5, 7);
        for seed in 0..3u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let logits: Vec<f64> = (0..2 * 4 * 5 * 7).map(|_| rng.random_range(-3.0..3.0)).collect();
            // Blocky labels so that real boundaries exist (plus some noise).
            let labels: Vec<u32> = (0..2 * 5 * 7)
                .map(|i| {
                    if rng.random_bool(0.2) {
                        rng.random_range(0..4)
                    } else {
                        ((i % 7) / 3 + i / 35) as u32
                    }
                })
                .collect();
            let want = naive(&logits, &labels, dims);
            let x = Tensor::from_vec(logits, dims, &Device::Cpu).unwrap();
            let t = Tensor::from_vec(labels, (2, 5, 7), &Device::Cpu).unwrap();
            let got = boundary_loss(&x, &t).unwrap().to_scalar::<f64>().unwrap();
            assert!((got - want).abs() < 1e-12, "seed {seed}: {got} vs {want}");
            let got32 =
                boundary_loss(&x.to_dtype(DType::F32).unwrap(), &t).unwrap().to_scalar::<f32>().unwrap();
            assert!((got32 as f64 - want).abs() < 1e-5, "seed {seed}: f32 {got32} vs {want}");
        }
    }

    #[test]
    fn skipping_matches_naive_reference_and_ignores_the_ignore_class() {
        let dims = (2, 4, 5, 7);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let logits: Vec<f64> = (0..2 * 4 * 5 * 7).map(|_| rng.random_range(-3.0..3.0)).collect();
        let labels: Vec<u32> = (0..2 * 5 * 7).map(|i| ((i % 7) / 2 + i / 35) as u32 % 4).collect();
        let x = Tensor::from_vec(logits.clone(), dims, &Device::Cpu).unwrap();
        let t = Tensor::from_vec(labels.clone(), (2, 5, 7), &Device::Cpu).unwrap();
        let want = naive_skipping(&logits, &labels, dims, Some(3));
        let got = boundary_loss_skipping(&x, &t, 3).unwrap().to_scalar::<f64>().unwrap();
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        assert!((got - naive(&logits, &labels, dims)).abs() > 1e-6, "skipping changes the loss");
        // An all-ignore target has nothing to score: every class term is 1.
        let labels: Vec<u32> = vec![3; 2 * 5 * 7];
        let t = Tensor::from_vec(labels, (2, 5, 7), &Device::Cpu).unwrap();
        let loss = boundary_loss_skipping(&x, &t, 3).unwrap().to_scalar::<f64>().unwrap();
        assert!((loss - 1.0).abs() < 1e-12, "an all-ignore target has no boundary to score: {loss}");
    }

    /// A class with no pixel has no boundary: P = R = 0 and its term is exactly 1. A uniform label
    /// map has no boundary in any channel, so the loss is 1 whatever the logits.
    #[test]
    fn uniform_labels_give_one() {
        let x = Tensor::from_vec(
            (0..2 * 3 * 4 * 4).map(|i| (i as f32 * 0.37).sin()).collect(),
            (2, 3, 4, 4),
            &Device::Cpu,
        )
        .unwrap();
        let t = Tensor::full(1u32, (2, 4, 4), &Device::Cpu).unwrap();
        let got = boundary_loss(&x, &t).unwrap().to_scalar::<f32>().unwrap();
        assert!((got - 1.0).abs() < 1e-6, "{got}");
    }

    /// The window arg-min is the smallest value of the clipped 3×3 window.
    #[test]
    fn argmin_matches_window() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (planes, h, w) = (2usize, 3usize, 4usize);
        let v: Vec<f64> = (0..planes * h * w).map(|_| rng.random_range(0.0..1.0)).collect();
        let got = window_argmin(&v, h, w);
        for p in 0..planes {
            for y in 0..h as i64 {
                for x in 0..w as i64 {
                    let mut m = f64::INFINITY;
                    for (dy, dx) in (-1..=1).flat_map(|a| (-1..=1).map(move |b| (a, b))) {
                        let (yy, xx) = (y + dy, x + dx);
                        if (0..h as i64).contains(&yy) && (0..w as i64).contains(&xx) {
                            m = m.min(v[p * h * w + (yy * w as i64 + xx) as usize]);
                        }
                    }
                    let i = p * h * w + (y * w as i64 + x) as usize;
                    assert_eq!(v[got[i] as usize], m, "plane {p} ({y}, {x})");
                }
            }
        }
    }

    #[test]
    fn label_out_of_range_is_an_error() {
        let x = Tensor::zeros((1, 2, 2, 2), DType::F32, &Device::Cpu).unwrap();
        let t = Tensor::from_vec(vec![0u32, 1, 2, 0], (1, 2, 2), &Device::Cpu).unwrap();
        assert!(boundary_loss(&x, &t).is_err());
    }
}
