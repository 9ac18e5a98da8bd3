use super::*;
use crate::optim::AdamWConfig;
use candle_core::{Module, ModuleT};
use candle_nn::{BatchNorm, Linear, VarBuilder, VarMap};

/// A model config as the trainer would save it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TinyConfig {
    hidden: usize,
    name: String,
}

/// Linear 3 -> 4 then BatchNorm(4): names fc.weight, fc.bias, bn.weight, bn.bias,
/// bn.running_mean, bn.running_var.
fn model(vm: &VarMap) -> (Linear, BatchNorm) {
    let vb = VarBuilder::from_varmap(vm, DType::F32, &Device::Cpu);
    let fc = candle_nn::linear(3, 4, vb.pp("fc")).unwrap();
    let bn = candle_nn::batch_norm(4, candle_nn::BatchNormConfig::default(), vb.pp("bn")).unwrap();
    (fc, bn)
}

fn batch(seed: usize) -> (Tensor, Tensor) {
    let dev = Device::Cpu;
    let x: Vec<f32> = (0..24).map(|i| ((i + 7 * seed) as f32 * 0.61).sin()).collect();
    let y: Vec<f32> = (0..32).map(|i| ((i + 3 * seed) as f32 * 0.29).cos()).collect();
    (Tensor::from_vec(x, (8, 3), &dev).unwrap(), Tensor::from_vec(y, (8, 4), &dev).unwrap())
}

/// One training step: forward in train mode (updates the BN running stats), backward, AdamW.
fn train_step(m: &(Linear, BatchNorm), opt: &mut AdamW, seed: usize) {
    let (x, y) = batch(seed);
    let out = m.1.forward_t(&m.0.forward(&x).unwrap(), true).unwrap();
    let loss = out.sub(&y).unwrap().sqr().unwrap().mean_all().unwrap();
    let grads = loss.backward().unwrap();
    opt.step(&grads, 0.01 * (1.0 + seed as f64)).unwrap();
}

/// Every variable as raw bits, by name.
fn snapshot(vm: &VarMap) -> std::collections::BTreeMap<String, Vec<u32>> {
    let data = vm.data().lock().unwrap();
    data.iter()
        .map(|(k, v)| {
            let bits =
                v.flatten_all().unwrap().to_vec1::<f32>().unwrap().iter().map(|x| x.to_bits()).collect();
            (k.clone(), bits)
        })
        .collect()
}

fn meta(step: u64) -> CheckpointMeta {
    CheckpointMeta {
        step,
        total_steps: 50_000,
        best_metric: Some(0.625),
        metric_name: "miou".into(),
        extra: serde_json::json!({"epoch": 2}),
        ..Default::default()
    }
}

fn cfg() -> TinyConfig {
    TinyConfig { hidden: 4, name: "tiny".into() }
}

#[test]
fn weights_roundtrip_bit_identical_with_bn_running_stats() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("runs/a/best");
    let vm = VarMap::new();
    let m = model(&vm);
    let mut opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    train_step(&m, &mut opt, 0);
    let saved = snapshot(&vm);
    assert_eq!(saved.len(), 6);
    // The running stats moved away from their init (0 / 1), so they are really being saved.
    assert!(saved["bn.running_mean"].iter().any(|&b| b != 0));
    save_checkpoint(&dir, &vm, &cfg(), None, &meta(1)).unwrap();

    let fresh = VarMap::new();
    let _m2 = model(&fresh);
    assert_ne!(snapshot(&fresh), saved);
    load_weights(&dir, &fresh).unwrap();
    assert_eq!(snapshot(&fresh), saved);
    assert_eq!(read_config::<TinyConfig>(&dir).unwrap(), cfg());
    assert_eq!(read_meta(&dir).unwrap(), meta(1));
    let mut opt2 = AdamW::new(&fresh, AdamWConfig::default()).unwrap();
    assert!(!load_optimizer(&dir, &mut opt2).unwrap());
    // Plain safetensors with the VarMap's names, as Python's `safetensors` would list them.
    let raw = candle_core::safetensors::load(dir.join(MODEL_FILE), &Device::Cpu).unwrap();
    let mut names: Vec<_> = raw.keys().cloned().collect();
    names.sort();
    assert_eq!(names, ["bn.bias", "bn.running_mean", "bn.running_var", "bn.weight", "fc.bias", "fc.weight"]);
    // config.json is pretty JSON.
    let text = fs::read_to_string(dir.join(CONFIG_FILE)).unwrap();
    assert!(text.contains("\n  \"hidden\": 4"), "{text}");
}

#[test]
fn resume_equals_uninterrupted_run() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    // Uninterrupted: 3 steps, checkpoint, 2 more.
    let vm = VarMap::new();
    let m = model(&vm);
    let mut opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    for s in 0..3 {
        train_step(&m, &mut opt, s);
    }
    save_checkpoint(&dir, &vm, &cfg(), Some(&opt), &meta(3)).unwrap();
    for s in 3..5 {
        train_step(&m, &mut opt, s);
    }
    let want = snapshot(&vm);

    // Resumed: a fresh model and optimiser loaded from the checkpoint.
    let vm2 = VarMap::new();
    let m2 = model(&vm2);
    let mut opt2 = AdamW::new(&vm2, AdamWConfig::default()).unwrap();
    load_weights(&dir, &vm2).unwrap();
    assert!(load_optimizer(&dir, &mut opt2).unwrap());
    assert_eq!(opt2.step_count(), 3);
    let start = read_meta(&dir).unwrap().step as usize;
    for s in start..5 {
        train_step(&m2, &mut opt2, s);
    }
    assert_eq!(snapshot(&vm2), want);
    assert_eq!(opt2.step_count(), opt.step_count());

    // Without the optimizer state the same run diverges (the check above can fail).
    let vm3 = VarMap::new();
    let m3 = model(&vm3);
    let mut opt3 = AdamW::new(&vm3, AdamWConfig::default()).unwrap();
    load_weights(&dir, &vm3).unwrap();
    for s in 3..5 {
        train_step(&m3, &mut opt3, s);
    }
    assert_ne!(snapshot(&vm3), want);
}

/// A config that refuses to serialise, to make a save fail half-way.
struct Unserialisable;
impl Serialize for Unserialisable {
    fn serialize<S: serde::Serializer>(&self, _: S) -> Result<S::Ok, S::Error> {
        Err(serde::ser::Error::custom("refused"))
    }
}

#[test]
fn atomic_save_replaces_and_survives_a_failed_save() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("best");
    let vm = VarMap::new();
    let m = model(&vm);
    let mut opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    save_checkpoint(&dir, &vm, &cfg(), Some(&opt), &meta(0)).unwrap();
    assert!(dir.join(OPTIMIZER_FILE).exists());
    // Overwrite with a newer checkpoint without optimizer: no stale file survives.
    train_step(&m, &mut opt, 0);
    save_checkpoint(&dir, &vm, &cfg(), None, &meta(1)).unwrap();
    let mut files: Vec<String> =
        fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    files.sort();
    assert_eq!(files, [CONFIG_FILE, MODEL_FILE, META_FILE]);
    assert_eq!(read_meta(&dir).unwrap().step, 1);
    let saved = snapshot(&vm);

    // A save that fails half-way (model written, config refuses) leaves the previous one.
    train_step(&m, &mut opt, 1);
    let e = save_checkpoint(&dir, &vm, &Unserialisable, Some(&opt), &meta(2)).unwrap_err();
    assert_eq!(e.to_string(), format!("checkpoint {}: config.json: refused", dir.display()));
    assert_eq!(read_meta(&dir).unwrap().step, 1);
    let vm2 = VarMap::new();
    let _m2 = model(&vm2);
    load_weights(&dir, &vm2).unwrap();
    assert_eq!(snapshot(&vm2), saved);
    // Nothing but the checkpoint is left in the parent: no temporary or old directories.
    let entries: Vec<_> = fs::read_dir(tmp.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(entries, ["best"]);

    // A plain file under the checkpoint's name is not clobbered.
    let file = tmp.path().join("notes.txt");
    fs::write(&file, "keep").unwrap();
    let e = save_checkpoint(&file, &vm, &cfg(), None, &meta(0)).unwrap_err().to_string();
    let want = format!("checkpoint {}: cannot save: the path exists and is not a directory", file.display());
    assert_eq!(e, want);
    assert_eq!(fs::read_to_string(&file).unwrap(), "keep");
}

fn save_vars(dir: &Path, vars: &[(&str, &[usize])]) -> VarMap {
    let vm = VarMap::new();
    for (name, shape) in vars {
        vm.get(*shape, name, candle_nn::Init::Const(1.5), DType::F32, &Device::Cpu).unwrap();
    }
    save_checkpoint(dir, &vm, &cfg(), None, &meta(0)).unwrap();
    vm
}

fn vars(list: &[(&str, &[usize])]) -> VarMap {
    let vm = VarMap::new();
    for (name, shape) in list {
        vm.get(*shape, name, candle_nn::Init::Const(0.0), DType::F32, &Device::Cpu).unwrap();
    }
    vm
}

fn load_err(dir: &Path, vm: &VarMap) -> String {
    let msg = load_weights(dir, vm).unwrap_err().to_string();
    assert!(!msg.contains('\n'), "{msg}");
    msg
}

#[test]
fn load_weights_errors_name_the_tensor_and_change_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("runs/a/best");
    let d = dir.display();
    save_vars(&dir, &[("backbone.stem.0.conv.weight", &[4, 4]), ("head.bias", &[4])]);

    let vm = vars(&[("backbone.stem.0.conv.weight", &[4, 4]), ("head.bias", &[4]), ("head.w", &[2])]);
    assert_eq!(load_err(&dir, &vm), format!("checkpoint {d}: model.safetensors: missing tensor head.w"));
    let vm = vars(&[("a", &[1]), ("b", &[1]), ("head.bias", &[4]), ("backbone.stem.0.conv.weight", &[4, 4])]);
    assert_eq!(
        load_err(&dir, &vm),
        format!("checkpoint {d}: model.safetensors: missing tensor a (and 1 more)")
    );

    let vm = vars(&[("backbone.stem.0.conv.weight", &[3, 4]), ("head.bias", &[4])]);
    let before = snapshot(&vm);
    assert_eq!(
        load_err(&dir, &vm),
        format!(
            "checkpoint {d}: model.safetensors: tensor backbone.stem.0.conv.weight has shape [4, 4], \
             the model expects [3, 4]"
        )
    );
    // head.bias sorts after the bad tensor, but backbone.* is checked before anything is set.
    assert_eq!(snapshot(&vm), before);

    let vm = vars(&[("head.bias", &[4])]);
    assert_eq!(
        load_err(&dir, &vm),
        format!(
            "checkpoint {d}: model.safetensors: unexpected tensor backbone.stem.0.conv.weight \
             (the model has no such variable)"
        )
    );
    assert_eq!(snapshot(&vm)["head.bias"], vec![0f32.to_bits(); 4]);

    let vm = VarMap::new();
    vm.get(4, "head.bias", candle_nn::Init::Const(0.0), DType::F64, &Device::Cpu).unwrap();
    vm.get((4, 4), "backbone.stem.0.conv.weight", candle_nn::Init::Const(0.0), DType::F32, &Device::Cpu)
        .unwrap();
    assert_eq!(
        load_err(&dir, &vm),
        format!("checkpoint {d}: model.safetensors: tensor head.bias has dtype f32, the model expects f64")
    );
}

#[test]
fn missing_and_corrupt_files() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("nope");
    let m = missing.display();
    let vm = vars(&[("w", &[2])]);
    let mut opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    assert_eq!(read_meta(&missing).unwrap_err().to_string(), format!("checkpoint {m}: no such directory"));
    assert_eq!(
        load_weights(&missing, &vm).unwrap_err().to_string(),
        format!("checkpoint {m}: no such directory")
    );
    assert_eq!(
        load_optimizer(&missing, &mut opt).unwrap_err().to_string(),
        format!("checkpoint {m}: no such directory")
    );
    assert!(matches!(read_config::<TinyConfig>(&missing), Err(CheckpointError::NotFound { .. })));

    let dir = tmp.path().join("c");
    let d = dir.display();
    save_vars(&dir, &[("w", &[2])]);
    fs::write(dir.join(META_FILE), "{\"step\": 3,").unwrap();
    let e = read_meta(&dir).unwrap_err().to_string();
    assert_eq!(
        e,
        format!("checkpoint {d}: state.json: cannot parse: EOF while parsing a value at line 1 column 11")
    );
    fs::write(dir.join(CONFIG_FILE), "{\"hidden\": 4, \"name\": \"x\", \"depth\": 2}").unwrap();
    let e = read_config::<TinyConfig>(&dir).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("checkpoint {d}: config.json: cannot parse: unknown field `depth`")),
        "{e}"
    );
    fs::write(dir.join(MODEL_FILE), b"not a safetensors file").unwrap();
    let e = load_err(&dir, &vm);
    assert!(e.starts_with(&format!("checkpoint {d}: model.safetensors: ")), "{e}");
    fs::remove_file(dir.join(MODEL_FILE)).unwrap();
    let e = load_err(&dir, &vm);
    assert!(e.starts_with(&format!("checkpoint {d}: model.safetensors: No such file")), "{e}");
}

#[test]
fn optimizer_state_mismatch_names_file_and_tensor() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("c");
    let vm = vars(&[("w", &[2, 2])]);
    let opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    save_checkpoint(&dir, &vm, &cfg(), Some(&opt), &meta(0)).unwrap();
    let other = vars(&[("w", &[4])]);
    let mut opt2 = AdamW::new(&other, AdamWConfig::default()).unwrap();
    assert_eq!(
        load_optimizer(&dir, &mut opt2).unwrap_err().to_string(),
        format!(
            "checkpoint {}: optimizer.safetensors: tensor exp_avg.w has shape [2, 2], the model expects [4]",
            dir.display()
        )
    );
    // The optimizer file holds moments and step counts for every parameter.
    let raw = candle_core::safetensors::load(dir.join(OPTIMIZER_FILE), &Device::Cpu).unwrap();
    let mut names: Vec<_> = raw.keys().cloned().collect();
    names.sort();
    assert_eq!(names, ["exp_avg.w", "exp_avg_sq.w", "step", "step.w"]);
}
