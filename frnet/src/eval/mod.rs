//! Evaluation and inference (design §6): the authors' test pipeline (RangeInterpolation, then
//! the network, predictions of created points dropped), optional TTA, KNN post-processing for
//! per-pixel models, and confusion matrices in both mIoU conventions.

pub mod corrupted;
mod load;
mod predict;
pub mod robustness;

#[cfg(test)]
mod tests;

pub use corrupted::EvalCorrupt;
pub use load::{load_model, LoadedModel};
pub use predict::{
    evaluate, evaluate_subsampled, EvalError, EvalReport, Prediction, Predictor, EVAL_SUBSAMPLE,
};
