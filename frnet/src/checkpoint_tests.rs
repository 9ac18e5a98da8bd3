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
    assert_eq!(files, [SUMS_FILE, CONFIG_FILE, MODEL_FILE, META_FILE]);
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
    // Without SHA256SUMS (as saved before it existed), so the parsers see the bad bytes.
    fs::remove_file(dir.join(SUMS_FILE)).unwrap();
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

/// A checkpoint with an optimizer (so every file kind is there) in `parent/name`.
fn saved_with_optimizer(parent: &Path, name: &str, step: u64) -> PathBuf {
    let dir = parent.join(name);
    let vm = vars(&[("w", &[64]), ("b", &[8])]);
    let opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    save_checkpoint(&dir, &vm, &cfg(), Some(&opt), &meta(step)).unwrap();
    dir
}

/// Every public read of the checkpoint: meta, config, weights, optimizer.
fn load_all(dir: &Path) -> Result<u64, CheckpointError> {
    let vm = vars(&[("w", &[64]), ("b", &[8])]);
    let mut opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    let step = read_meta(dir)?.step;
    read_config::<TinyConfig>(dir)?;
    load_weights(dir, &vm)?;
    assert!(load_optimizer(dir, &mut opt)?);
    Ok(step)
}

#[test]
fn sha256sums_lists_every_file_in_sha256sum_format() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = saved_with_optimizer(tmp.path(), "c", 4);
    let text = fs::read_to_string(dir.join(SUMS_FILE)).unwrap();
    let files: Vec<&str> = text.lines().map(|l| &l[66..]).collect();
    assert_eq!(files, [MODEL_FILE, CONFIG_FILE, OPTIMIZER_FILE, META_FILE]);
    for line in text.lines() {
        let file = &line[66..];
        assert_eq!(&line[64..66], "  ", "{line}");
        assert_eq!(line[..64], sha256_hex(&fs::read(dir.join(file)).unwrap()), "{file}");
    }
    // The known answer of SHA-256, so the digests are SHA-256's and in lowercase hex.
    assert_eq!(sha256_hex(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
    // `sha256sum -c` agrees, where coreutils is installed.
    if let Ok(out) =
        std::process::Command::new("sha256sum").arg("-c").arg(SUMS_FILE).current_dir(&dir).output()
    {
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
    }
    assert_eq!(load_all(&dir).unwrap(), 4);
}

#[test]
fn damaged_checkpoints_are_one_line_errors_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    // Each damage on a fresh checkpoint; the error of every public read that sees it.
    let case = |name: &str, damage: &dyn Fn(&Path)| -> (PathBuf, String) {
        let dir = saved_with_optimizer(tmp.path(), name, 7);
        damage(&dir);
        let e = load_all(&dir).unwrap_err().to_string();
        assert!(!e.contains('\n'), "{e}");
        (dir, e)
    };
    let len = |dir: &Path, file: &str| fs::metadata(dir.join(file)).unwrap().len();

    let (dir, e) = case("truncated", &|d| {
        let f = fs::OpenOptions::new().write(true).open(d.join(MODEL_FILE)).unwrap();
        f.set_len(len(d, MODEL_FILE) - 10).unwrap();
    });
    // read_meta passes (state.json is whole); load_weights names the model file.
    let n = len(&dir, MODEL_FILE);
    assert_eq!(
        e,
        format!(
            "checkpoint {}: model.safetensors: does not match its SHA-256 in SHA256SUMS \
             (truncated or altered; {n} bytes)",
            dir.display()
        )
    );

    let (dir, e) = case("flipped", &|d| {
        let mut bytes = fs::read(d.join(OPTIMIZER_FILE)).unwrap();
        let i = bytes.len() - 5;
        bytes[i] ^= 0x01;
        fs::write(d.join(OPTIMIZER_FILE), bytes).unwrap();
    });
    let n = len(&dir, OPTIMIZER_FILE);
    assert_eq!(
        e,
        format!(
            "checkpoint {}: optimizer.safetensors: does not match its SHA-256 in SHA256SUMS \
             (truncated or altered; {n} bytes)",
            dir.display()
        )
    );

    // Valid JSON, just another step: only the checksum can tell.
    let (dir, e) = case("altered", &|d| {
        let text = fs::read_to_string(d.join(META_FILE)).unwrap().replace("\"step\": 7", "\"step\": 8");
        fs::write(d.join(META_FILE), text).unwrap();
    });
    let n = len(&dir, META_FILE);
    let want = format!(
        "checkpoint {}: state.json: does not match its SHA-256 in SHA256SUMS (truncated or altered; {n} bytes)",
        dir.display()
    );
    assert_eq!(e, want);

    let (dir, e) = case("missing", &|d| fs::remove_file(d.join(CONFIG_FILE)).unwrap());
    assert_eq!(e, format!("checkpoint {}: config.json: listed in SHA256SUMS but missing", dir.display()));

    let (dir, e) = case("malformed", &|d| {
        let text = fs::read_to_string(d.join(SUMS_FILE)).unwrap();
        fs::write(d.join(SUMS_FILE), text.replacen("  ", " ", 2)).unwrap();
    });
    assert_eq!(
        e,
        format!(
            "checkpoint {}: SHA256SUMS: malformed: line 1 is not `<64 hex digits>  <file>`",
            dir.display()
        )
    );

    // A file the save did not write (here: weights the loaders would take) is not trusted.
    let (dir, e) = case("unlisted", &|d| {
        fs::copy(d.join(MODEL_FILE), d.join(STUDENT_FILE)).unwrap();
        // A file of the user's own is no part of the checkpoint and no error.
        fs::write(d.join("notes.txt"), "lr 0.01 looked best").unwrap();
    });
    assert_eq!(
        e,
        format!(
            "checkpoint {}: student.safetensors: not listed in SHA256SUMS (not saved with the checkpoint)",
            dir.display()
        )
    );
    let vm = vars(&[("w", &[64]), ("b", &[8])]);
    assert!(load_weights_from(&dir, STUDENT_FILE, &vm)
        .unwrap_err()
        .to_string()
        .contains("student.safetensors"));
}

#[test]
fn malformed_sha256sums_lines() {
    let hex = "a".repeat(64);
    assert_eq!(parse_sums(&format!("{hex}  state.json\n{hex} *model.safetensors\n")).unwrap().len(), 2);
    let bad = |text: String| parse_sums(&text).unwrap_err();
    let not_line = |n: usize| format!("malformed: line {n} is not `<64 hex digits>  <file>`");
    assert_eq!(bad(String::new()), "malformed: lists no file");
    assert_eq!(bad(format!("{hex}  a\n\n")), not_line(2));
    assert_eq!(bad(format!("{}  a", "g".repeat(64))), not_line(1));
    assert_eq!(bad(format!("{}  a", "a".repeat(63))), not_line(1));
    assert_eq!(bad(format!("{hex}  ../model.safetensors")), not_line(1));
    assert_eq!(bad(format!("{hex}  ")), not_line(1));
    assert_eq!(bad(format!("{hex}  a\n{hex}  a")), "malformed: line 2 lists a a second time");
    assert_eq!(bad("é".repeat(40)), not_line(1));
}

#[test]
fn checkpoint_without_sha256sums_still_loads() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = saved_with_optimizer(tmp.path(), "legacy", 5);
    fs::remove_file(dir.join(SUMS_FILE)).unwrap();
    assert_eq!(load_all(&dir).unwrap(), 5);
    // And a legacy checkpoint without optimizer still reports it has none.
    let vm = vars(&[("w", &[64]), ("b", &[8])]);
    fs::remove_file(dir.join(OPTIMIZER_FILE)).unwrap();
    let mut opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    assert!(!load_optimizer(&dir, &mut opt).unwrap());
}

/// The pid of no process: above Linux's largest `pid_max` (2^22).
const DEAD_PID: u32 = 4_194_400;

#[test]
fn a_kill_between_the_renames_is_restored_from_the_old_copy() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path();
    let dir = p.join("last");
    assert_eq!(locate(&dir).unwrap(), None);
    // As killed writers leave them: the previous checkpoint (step 6) renamed away, an older
    // whole one (step 3), a newer one damaged, one without SHA256SUMS, a half-written temp.
    let old = |pid: u32, step: u64| {
        let d = saved_with_optimizer(p, "x", step);
        let to = p.join(format!(".last.old{pid}"));
        fs::rename(d, &to).unwrap();
        to
    };
    let whole = old(DEAD_PID, 6);
    old(DEAD_PID + 1, 3);
    let damaged = old(DEAD_PID + 2, 9);
    fs::write(damaged.join(MODEL_FILE), b"half").unwrap();
    let legacy = old(DEAD_PID + 3, 10);
    fs::remove_file(legacy.join(SUMS_FILE)).unwrap();
    let half = p.join(format!(".last.tmp{DEAD_PID}"));
    fs::create_dir(&half).unwrap();
    fs::write(half.join(MODEL_FILE), b"half").unwrap();

    // Any read restores the newest whole copy under the checkpoint's own name.
    assert_eq!(read_meta(&dir).unwrap().step, 6);
    assert!(dir.is_dir() && !whole.exists());
    assert_eq!(load_all(&dir).unwrap(), 6);
    assert_eq!(locate(&dir).unwrap(), Some(dir.clone()));

    // The next save removes what the killed writers left.
    saved_with_optimizer(p, "last", 7);
    let left: Vec<_> = fs::read_dir(p).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(left, ["last"]);
    assert_eq!(load_all(&dir).unwrap(), 7);

    // A save into a missing checkpoint first puts the old copy back, then swaps it away as usual.
    fs::rename(&dir, p.join(format!(".last.old{DEAD_PID}"))).unwrap();
    saved_with_optimizer(p, "last", 8);
    let left: Vec<_> = fs::read_dir(p).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(left, ["last"]);
}

#[cfg(unix)]
#[test]
fn an_old_copy_of_a_running_writer_is_read_in_place() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("best");
    // The test runner's process: alive, so this is a swap in progress, not debris.
    let live = std::os::unix::process::parent_id();
    let old = tmp.path().join(format!(".best.old{live}"));
    fs::rename(saved_with_optimizer(tmp.path(), "x", 2), &old).unwrap();
    if !Path::new(&format!("/proc/{live}")).exists() {
        return; // no /proc: every writer counts as gone
    }
    assert_eq!(locate(&dir).unwrap(), Some(old.clone()));
    assert_eq!(load_all(&dir).unwrap(), 2);
    assert!(!dir.exists() && old.is_dir());
}

/// The kill test's child (below): where it saves, and the step it starts at.
const KILL_DIR_ENV: &str = "FRNET_CHECKPOINT_KILL_DIR";
const KILL_STEP_ENV: &str = "FRNET_CHECKPOINT_KILL_STEP";
/// 4 MB of weights (and 8 MB of optimizer moments) per save.
const KILL_N: usize = 1 << 20;

/// The weights of step `step`, so a loaded checkpoint shows which step it holds.
fn kill_weights(step: u64) -> Vec<f32> {
    (0..KILL_N).map(|i| step as f32 + (i % 1021) as f32 / 1024.0).collect()
}

fn kill_varmap() -> VarMap {
    vars(&[("w", &[KILL_N])])
}

fn set_w(vm: &VarMap, step: u64) {
    let data = vm.data().lock().unwrap();
    data["w"].set(&Tensor::from_vec(kill_weights(step), KILL_N, &Device::Cpu).unwrap()).unwrap();
}

/// The child process of [`a_kill_during_a_save_never_loses_the_checkpoint`]: saves checkpoints
/// with increasing steps until killed, writing the step it is about to save to `writing` first.
/// Does nothing when run as an ordinary test (no KILL_DIR_ENV).
#[test]
fn kill_test_child_saves_until_killed() {
    let Some(root) = std::env::var_os(KILL_DIR_ENV).map(PathBuf::from) else { return };
    let mut step: u64 = std::env::var(KILL_STEP_ENV).unwrap().parse().unwrap();
    let vm = kill_varmap();
    let opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    println!("kill-child ready");
    std::io::Write::flush(&mut std::io::stdout()).unwrap();
    loop {
        atomic_write(&root.join("writing"), step.to_string().as_bytes()).unwrap();
        set_w(&vm, step);
        save_checkpoint(&root.join("last"), &vm, &cfg(), Some(&opt), &meta(step)).unwrap();
        step += 1;
    }
}

/// A child process that is SIGKILLed and reaped when dropped, so a failing test leaves none.
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// What a kill left: the checkpoint's step (the last saved or the one being saved, by the
/// child's `writing`), with the weights of that step and an optimizer.
fn check_after_kill(dir: &Path, writing: u64) -> Result<u64, String> {
    let step = read_meta(dir).map_err(|e| e.to_string())?.step;
    if step != writing && step + 1 != writing {
        return Err(format!("step {step}, but the child was saving step {writing}"));
    }
    let vm = kill_varmap();
    load_weights(dir, &vm).map_err(|e| e.to_string())?;
    let w = vm.data().lock().unwrap()["w"].as_tensor().to_vec1::<f32>().unwrap();
    if w != kill_weights(step) {
        return Err(format!("the weights are not step {step}'s"));
    }
    let mut opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    match load_optimizer(dir, &mut opt) {
        Ok(true) => Ok(step),
        Ok(false) => Err("no optimizer state".into()),
        Err(e) => Err(e.to_string()),
    }
}

/// SIGKILLs a process that saves checkpoints in a loop, at seeded random moments, 200 times;
/// after each kill the checkpoint loads whole, at the step saved last or the one being saved.
#[test]
fn a_kill_during_a_save_never_loses_the_checkpoint() {
    use rand::{Rng, SeedableRng};
    use std::io::BufRead;
    const KILLS: usize = 200;
    const MAX_DELAY_MS: u64 = 150;
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let dir = root.join("last");
    let vm = kill_varmap();
    set_w(&vm, 0);
    let opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    let t = std::time::Instant::now();
    save_checkpoint(&dir, &vm, &cfg(), Some(&opt), &meta(0)).unwrap();
    let save_ms = t.elapsed().as_secs_f64() * 1e3;
    fs::write(root.join("writing"), "0").unwrap();

    let exe = std::env::current_exe().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(19);
    let mut phases = std::collections::BTreeMap::<&str, usize>::new();
    let mut lost = Vec::new();
    let mut next = 1;
    let start = std::time::Instant::now();
    for kill in 0..KILLS {
        let mut child = KillOnDrop(
            std::process::Command::new(&exe)
                .args(["--exact", "checkpoint::tests::kill_test_child_saves_until_killed", "--nocapture"])
                .args(["--test-threads", "1"])
                .env(KILL_DIR_ENV, root)
                .env(KILL_STEP_ENV, next.to_string())
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::null())
                .spawn()
                .unwrap(),
        );
        let pid = child.0.id();
        let mut out = std::io::BufReader::new(child.0.stdout.take().unwrap());
        let mut line = String::new();
        // After libtest's `test NAME ... ` on the same line.
        while !line.trim_end().ends_with("kill-child ready") {
            line.clear();
            assert!(out.read_line(&mut line).unwrap() > 0, "the child ended before it was ready");
        }
        std::thread::sleep(std::time::Duration::from_millis(rng.random_range(0..=MAX_DELAY_MS)));
        drop(child); // SIGKILL, and reaped
                     // Where it landed, by what this child (its pid) left.
        let (tmp_left, old_left) =
            (root.join(format!(".last.tmp{pid}")).exists(), root.join(format!(".last.old{pid}")).exists());
        let phase = match (dir.is_dir(), tmp_left, old_left) {
            (false, _, true) => "between the renames",
            (_, true, _) => "writing the new checkpoint",
            (true, false, true) => "removing the previous checkpoint",
            _ => "clean",
        };
        *phases.entry(phase).or_default() += 1;
        let writing: u64 = fs::read_to_string(root.join("writing")).unwrap().parse().unwrap();
        match check_after_kill(&dir, writing) {
            Ok(step) => next = step + 1,
            Err(e) => lost.push(format!("kill {kill} ({phase}): {e}")),
        }
    }
    // A save after all that leaves nothing but the checkpoint (and the child's step file).
    set_w(&vm, next);
    save_checkpoint(&dir, &vm, &cfg(), Some(&opt), &meta(next)).unwrap();
    let mut left: Vec<String> = fs::read_dir(root)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with(".writing.tmp"))
        .collect();
    left.sort();
    println!(
        "{KILLS} kills in {:.1} s (one save {save_ms:.0} ms, steps reached {next}): {phases:?}; lost {}",
        start.elapsed().as_secs_f64(),
        lost.len()
    );
    assert!(lost.is_empty(), "{} lost checkpoints: {lost:#?}", lost.len());
    assert!(phases.len() >= 2, "every kill landed in one phase: {phases:?}");
    assert_eq!(left, ["last", "writing"]);
}
