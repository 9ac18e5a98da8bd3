//! Evaluation and inference (design §6): the authors' test pipeline (RangeInterpolation, then
//! the network, predictions of created points dropped), optional TTA, KNN post-processing for
//! per-pixel models, and confusion matrices in both mIoU conventions.

mod predict;

pub use predict::{evaluate, predict_scan, EvalReport, Prediction, Predictor};
