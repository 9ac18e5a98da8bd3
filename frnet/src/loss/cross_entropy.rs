//! Cross-entropy with an ignore index, mmdet style (design `frnet-architecture.md` §4: the point head's
//! CE and the 2D auxiliary heads' CE).
//!
//! Built from `log_softmax` + `gather` + a 0/1 mask, all of which have working backward passes in
//! candle 0.11 (`cpu-performance.md` §1); `candle_nn::loss::cross_entropy` has no ignore index.

use candle_core::{bail, DType, Result, Tensor};
use serde::{Deserialize, Serialize};

/// How cross-entropy is averaged.
///
/// - [`CeReduction::AllElements`] (the default, the authors' setting): mmdet's
///   `CrossEntropyLoss(avg_non_ignore=False)` zeroes the loss of ignored elements and divides the sum
///   by **all** elements, ignored ones included. For the 2D heads that is B·H·W, empty frustum cells
///   included, so the loss scale shrinks as the range image gets sparser (design §4, §10).
/// - [`CeReduction::NonIgnored`]: divides by the number of non-ignored elements, PyTorch's
///   `ignore_index` mean. When every element is ignored the loss is 0, not NaN.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CeReduction {
    /// Divide by every element, ignored ones included (mmdet `avg_non_ignore=False`).
    #[default]
    AllElements,
    /// Divide by the non-ignored elements only (PyTorch `ignore_index` mean).
    NonIgnored,
}

/// Cross-entropy of point logits.
///
/// `logits` is `[N, C]` (any float dtype), `target` is u32 `[N]` with values in `0..C` or equal to
/// `ignore_index`. `ignore_index` may be a real channel (FRNet's 20-logit head has class 19 =
/// ignore): those targets are excluded from the loss, but the channel still takes part in the
/// softmax normalisation. Returns a rank-0 tensor. A target `>= C` that is not `ignore_index` is an
/// error (from `gather`).
pub fn cross_entropy(
    logits: &Tensor,
    target: &Tensor,
    ignore_index: u32,
    reduction: CeReduction,
) -> Result<Tensor> {
    if logits.rank() != 2 || target.rank() != 1 || logits.dim(0)? != target.dim(0)? {
        bail!(
            "cross_entropy: logits {:?} must be [N, C] and target {:?} [N]",
            logits.shape(),
            target.shape()
        );
    }
    masked_nll(logits, target, ignore_index, reduction)
}

/// Cross-entropy of image logits: `logits` `[B, C, H, W]`, `target` u32 `[B, H, W]`.
///
/// Same semantics as [`cross_entropy`]; the [`CeReduction::AllElements`] denominator is B·H·W.
pub fn cross_entropy_2d(
    logits: &Tensor,
    target: &Tensor,
    ignore_index: u32,
    reduction: CeReduction,
) -> Result<Tensor> {
    let ok = logits.rank() == 4 && target.rank() == 3 && {
        let (b, _, h, w) = logits.dims4()?;
        target.dims3()? == (b, h, w)
    };
    if !ok {
        bail!(
            "cross_entropy_2d: logits {:?} must be [B, C, H, W] and target {:?} [B, H, W]",
            logits.shape(),
            target.shape()
        );
    }
    masked_nll(logits, target, ignore_index, reduction)
}

/// Shared body: the class axis is dim 1 for both `[N, C]` and `[B, C, H, W]`, and the target has
/// the logits' shape without that axis.
fn masked_nll(logits: &Tensor, target: &Tensor, ignore_index: u32, reduction: CeReduction) -> Result<Tensor> {
    if target.dtype() != DType::U32 {
        bail!("cross_entropy: target must be u32, got {:?}", target.dtype());
    }
    let log_p = candle_nn::ops::log_softmax(logits, 1)?;
    // u8, 1 = trained. Ignored targets may be >= C (e.g. 255): point them at class 0 so that
    // `gather` stays in range.
    let keep = target.ne(ignore_index)?;
    let safe = keep.where_cond(target, &target.zeros_like()?)?;
    let picked = log_p.gather(&safe.unsqueeze(1)?, 1)?.squeeze(1)?;
    let mask = keep.to_dtype(logits.dtype())?;
    let nll_sum = picked.mul(&mask)?.sum_all()?.neg()?;
    match reduction {
        CeReduction::AllElements => nll_sum.affine(1.0 / target.elem_count().max(1) as f64, 0.0),
        // `max(1)`: an all-ignored batch gives 0 / 1 = 0 rather than NaN, and stays on device.
        CeReduction::NonIgnored => nll_sum.div(&mask.sum_all()?.maximum(1.0)?),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn t2(v: &[f32], n: usize, c: usize) -> Tensor {
        Tensor::from_vec(v.to_vec(), (n, c), &Device::Cpu).unwrap()
    }
    fn tu(v: &[u32]) -> Tensor {
        Tensor::from_vec(v.to_vec(), v.len(), &Device::Cpu).unwrap()
    }
    fn scalar(t: &Tensor) -> f64 {
        assert_eq!(t.rank(), 0, "loss must be rank 0");
        t.to_scalar::<f32>().unwrap() as f64
    }

    /// Hand-computed: row 0 [1,2,3] target 2: ln(e+e²+e³) - 3 = 0.407605964; row 1 [0,0] target 0 of
    /// [0,0,0]: ln 3 = 1.098612289; row 2 ignored (target 7 = ignore_index, >= C on purpose).
    #[test]
    fn known_answer_both_reductions() {
        let logits = t2(&[1., 2., 3., 0., 0., 0., 5., -1., 2.], 3, 3);
        let target = tu(&[2, 0, 7]);
        let (a, b) = (0.407_605_964_f64, 1.098_612_289_f64);
        let all = scalar(&cross_entropy(&logits, &target, 7, CeReduction::AllElements).unwrap());
        let non = scalar(&cross_entropy(&logits, &target, 7, CeReduction::NonIgnored).unwrap());
        assert!((all - (a + b) / 3.0).abs() < 1e-6, "{all}");
        assert!((non - (a + b) / 2.0).abs() < 1e-6, "{non}");
    }

    /// ignore_index = C-1 (FRNet's head): target C-1 is excluded, but the channel still normalises.
    #[test]
    fn ignore_index_inside_the_class_range() {
        let logits = t2(&[1., 2., 3., 0., 0., 0.], 2, 3);
        let target = tu(&[2, 0]);
        let got = scalar(&cross_entropy(&logits, &target, 2, CeReduction::NonIgnored).unwrap());
        assert!((got - 1.098_612_289).abs() < 1e-6, "{got}");
        let got = scalar(&cross_entropy(&logits, &target, 2, CeReduction::AllElements).unwrap());
        assert!((got - 1.098_612_289 / 2.0).abs() < 1e-6, "{got}");
    }

    /// Without ignored targets both reductions equal candle's own (unmasked) cross-entropy.
    #[test]
    fn matches_candle_without_ignore() {
        let logits = t2(&[0.3, -1.2, 2.0, 0.5, 1.5, 0.1, -0.7, 0.9, 0.0, 0.0, 4.0, -3.0], 4, 3);
        let target = tu(&[0, 2, 1, 1]);
        let reference = scalar(&candle_nn::loss::cross_entropy(&logits, &target).unwrap());
        for r in [CeReduction::AllElements, CeReduction::NonIgnored] {
            let got = scalar(&cross_entropy(&logits, &target, 255, r).unwrap());
            assert!((got - reference).abs() < 1e-6, "{r:?}: {got} vs {reference}");
        }
    }

    /// The NCHW version equals the flat version on the same pixels; AllElements divides by B*H*W.
    #[test]
    fn two_d_matches_flat() {
        let (b, c, h, w) = (2, 3, 2, 2);
        let vals: Vec<f32> = (0..b * c * h * w).map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.3).collect();
        let img = Tensor::from_vec(vals, (b, c, h, w), &Device::Cpu).unwrap();
        let tgt: Vec<u32> = vec![0, 1, 2, 2, 1, 2, 0, 0];
        let target = Tensor::from_vec(tgt.clone(), (b, h, w), &Device::Cpu).unwrap();
        let flat = img.permute((0, 2, 3, 1)).unwrap().reshape((b * h * w, c)).unwrap();
        for r in [CeReduction::AllElements, CeReduction::NonIgnored] {
            let a = scalar(&cross_entropy_2d(&img, &target, 2, r).unwrap());
            let f = scalar(&cross_entropy(&flat, &tu(&tgt), 2, r).unwrap());
            assert!((a - f).abs() < 1e-6, "{r:?}: {a} vs {f}");
        }
    }

    #[test]
    fn all_ignored_is_zero_not_nan() {
        let logits = t2(&[1., 2., 3., 0., 0., 0.], 2, 3);
        let target = tu(&[19, 19]);
        for r in [CeReduction::AllElements, CeReduction::NonIgnored] {
            let got = scalar(&cross_entropy(&logits, &target, 19, r).unwrap());
            assert_eq!(got, 0.0, "{r:?}");
        }
        let img = Tensor::zeros((1, 3, 2, 2), DType::F32, &Device::Cpu).unwrap();
        let target = Tensor::full(2u32, (1, 2, 2), &Device::Cpu).unwrap();
        let got = scalar(&cross_entropy_2d(&img, &target, 2, CeReduction::NonIgnored).unwrap());
        assert_eq!(got, 0.0);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let logits = t2(&[1., 2., 3., 0., 0., 0.], 2, 3);
        // out-of-range target that is not the ignore index
        assert!(cross_entropy(&logits, &tu(&[0, 3]), 255, CeReduction::AllElements).is_err());
        // wrong length, wrong rank
        assert!(cross_entropy(&logits, &tu(&[0]), 255, CeReduction::AllElements).is_err());
        assert!(cross_entropy_2d(&logits, &tu(&[0, 1]), 255, CeReduction::AllElements).is_err());
    }

    #[test]
    fn reduction_serde_names() {
        let s = serde_json::to_string(&CeReduction::NonIgnored).unwrap();
        assert_eq!(s, "\"non_ignored\"");
        let r: CeReduction = serde_json::from_str("\"all_elements\"").unwrap();
        assert_eq!(r, CeReduction::default());
    }
}
