//! Loading a trained model from a checkpoint directory.

use std::path::Path;

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};

use crate::checkpoint::{self, CheckpointError, CheckpointMeta};
use crate::model::{Frnet, ModelConfig};

/// A model rebuilt from its checkpoint for inference: config, weights (BN statistics
/// included, not tracked by autograd) and meta.
pub struct LoadedModel {
    pub cfg: ModelConfig,
    pub varmap: VarMap,
    pub model: Frnet,
    pub meta: CheckpointMeta,
}

/// Builds the model from `dir/config.json` and fills it from `dir/model.safetensors`.
pub fn load_model(dir: &Path, device: &Device) -> Result<LoadedModel, CheckpointError> {
    let cfg: ModelConfig = checkpoint::read_config(dir)?;
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
    // Building the model creates its variables in `varmap`, which the weights then fill.
    Frnet::new(vb, &cfg).map_err(|e| CheckpointError::File {
        dir: dir.to_path_buf(),
        file: checkpoint::CONFIG_FILE,
        reason: format!("the model does not build: {}", checkpoint::one_line(&e)),
    })?;
    checkpoint::load_weights(dir, &varmap)?;
    // Predict on detached weights: over the variables every forward would keep its graph alive.
    let model = crate::model::inference_model(&varmap, &cfg, device).map_err(|e| CheckpointError::File {
        dir: dir.to_path_buf(),
        file: checkpoint::CONFIG_FILE,
        reason: format!("the model does not build: {}", checkpoint::one_line(&e)),
    })?;
    let meta = checkpoint::read_meta(dir)?;
    Ok(LoadedModel { cfg, varmap, model, meta })
}
