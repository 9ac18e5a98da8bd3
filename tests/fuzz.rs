//! What each fuzz target runs (issue 19): `fuzz/fuzz_targets/NAME.rs` hands libFuzzer's bytes to
//! [`run`], and `tests/tests/fuzz_corpus.rs` replays the committed corpora (`fuzz/corpus/NAME/`)
//! through the same function on stable Rust, so every input that once crashed stays a test.
//!
//! A body must never panic: bad input is an `Err`, which it checks is one line. Files go through
//! the loaders' own paths (a per-process scratch folder), as the CLI reads them. Where a load
//! succeeds the body goes on with what the trainer does next (label map, projection, the batch),
//! so a value that loads but breaks later is found too.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use candle_core::Device;
use frnet::data::DatasetKind;
use frnet::model::ModelConfig;
use mixing::{
    FrustumMix, GridSpec, InstanceCopy, LaserMix, Mixer, PipelinePlan, PolarMix, RangeInterp, Scan,
    Transform, Window,
};
use rand::SeedableRng;

/// The fuzz targets, by name (the file names under `fuzz/fuzz_targets/`).
pub const TARGETS: [&str; 11] = [
    "kitti_scan",
    "poss_scan",
    "nuscenes_scan",
    "nuscenes_list",
    "nuscenes_tables",
    "run_file",
    "grid_file",
    "pipeline_toml",
    "plan_replay",
    "mixers",
    "checkpoint",
];

/// Runs target `name` on `data`; panics only on a bug (or an unknown name).
pub fn run(name: &str, data: &[u8]) {
    match name {
        "kitti_scan" => kitti_scan(data),
        "poss_scan" => poss_scan(data),
        "nuscenes_scan" => nuscenes_scan(data),
        "nuscenes_list" => nuscenes_list(data),
        "nuscenes_tables" => nuscenes_tables(data),
        "run_file" => run_file(data),
        "grid_file" => grid_file(data),
        "pipeline_toml" => pipeline_toml(data),
        "plan_replay" => plan_replay(data),
        "mixers" => mixers(data),
        "checkpoint" => checkpoint(data),
        other => panic!("no fuzz target {other}"),
    }
}

/// A folder of this process's own, made once (fuzzing runs one input at a time per process):
/// in /dev/shm where it can be made there (no disk writes per input), else the temp folder.
fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let made = |base: PathBuf| {
            let d = tempfile::Builder::new().prefix("frnet-fuzz-").tempdir_in(base).ok()?;
            Some(d.keep())
        };
        made(PathBuf::from("/dev/shm"))
            .or_else(|| made(std::env::temp_dir()))
            .expect("no writable temporary folder for the fuzz scratch files")
    })
}

/// Removes the scratch folder (the corpus test calls it when done; a fuzzer never ends).
pub fn remove_scratch() {
    let _ = std::fs::remove_dir_all(scratch());
}

/// Writes `bytes` to `rel` under the scratch folder, creating its folders.
fn put(rel: &str, bytes: &[u8]) -> PathBuf {
    let path = scratch().join(rel);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(&path, bytes).unwrap();
    path
}

/// Splits `data` into `n` parts: `n - 1` little-endian u32 lengths, then the parts, the last
/// taking the rest. Lengths past the end are cut, so every input splits.
pub fn split(data: &[u8], n: usize) -> Vec<&[u8]> {
    let head = 4 * (n - 1);
    if data.len() < head {
        return vec![&[][..]; n];
    }
    let (lens, mut rest) = data.split_at(head);
    let mut parts = Vec::with_capacity(n);
    for l in lens.chunks_exact(4) {
        let len = (u32::from_le_bytes([l[0], l[1], l[2], l[3]]) as usize).min(rest.len());
        let (part, tail) = rest.split_at(len);
        parts.push(part);
        rest = tail;
    }
    parts.push(rest);
    parts
}

/// The inverse of [`split`], to build corpus seeds.
pub fn join(parts: &[&[u8]]) -> Vec<u8> {
    let mut out = Vec::new();
    for p in &parts[..parts.len() - 1] {
        out.extend_from_slice(&(p.len() as u32).to_le_bytes());
    }
    for p in parts {
        out.extend_from_slice(p);
    }
    out
}

/// An error's message must be one line (the project's rule for every error a user sees).
fn one_line(e: impl std::fmt::Display) {
    let text = e.to_string();
    assert!(!text.trim().is_empty(), "an empty error message");
    assert!(!text.trim_end().contains('\n'), "a multi-line error: {text:?}");
}

/// What training does with a loaded scan: the label map, then the model's batch (projection,
/// cell indexing, range image) on frnet-tiny's grid for the dataset.
fn train_on(kind: DatasetKind, mut scan: Scan) {
    if let Some(sem) = scan.semantic.take() {
        let map = kind.label_map();
        let train = map.to_train_slice(&sem);
        assert_eq!(train.len(), scan.len(), "labels must travel with points");
        assert!(train.iter().all(|&l| map.is_valid_train(l) || l == map.ignore_index()));
        scan.semantic = Some(train);
    }
    let cfg = ModelConfig::frnet_tiny(kind);
    match frnet::batch::Batch::new(std::slice::from_ref(&scan), &cfg, &Device::Cpu) {
        Ok(b) => assert_eq!(b.num_points(), scan.len()),
        Err(e) => one_line(e),
    }
}

fn kitti_scan(data: &[u8]) {
    let [sel, rest @ ..] = data else { return };
    let kind = if sel & 1 == 0 { DatasetKind::SemanticKitti } else { DatasetKind::ScribbleKitti };
    let p = split(rest, 2);
    let bin = put("kitti/velodyne/000000.bin", p[0]);
    let label = put("kitti/labels/000000.label", p[1]);
    match frnet::data::load_scan(kind, &bin, Some(&label)) {
        Ok(scan) => {
            assert_eq!(scan.len() * 16, p[0].len());
            train_on(kind, scan);
        }
        Err(e) => one_line(e),
    }
}

fn poss_scan(data: &[u8]) {
    let p = split(data, 3);
    let bin = put("poss/velodyne/000000.bin", p[0]);
    let label = put("poss/labels/000000.label", p[1]);
    put("poss/tag/000000.tag", p[2]);
    match frnet::data::load_scan(DatasetKind::SemanticPoss, &bin, Some(&label)) {
        Ok(scan) => train_on(DatasetKind::SemanticPoss, scan),
        Err(e) => one_line(e),
    }
}

fn nuscenes_scan(data: &[u8]) {
    let p = split(data, 2);
    let bin = put("nus/samples/LIDAR_TOP/a.pcd.bin", p[0]);
    let label = put("nus/lidarseg/a_lidarseg.bin", p[1]);
    match frnet::data::load_scan(DatasetKind::NuScenes, &bin, Some(&label)) {
        Ok(scan) => {
            assert_eq!(scan.len() * 20, p[0].len());
            train_on(DatasetKind::NuScenes, scan)
        }
        Err(e) => one_line(e),
    }
}

/// A scan list naming (or not) the two files that exist beside it.
fn nuscenes_list(data: &[u8]) {
    put("list/a.pcd.bin", &[0; 20]);
    put("list/a_lidarseg.bin", &[0]);
    let list = put("list/scans.txt", data);
    match frnet::data::read_nuscenes_list(&list) {
        Ok(refs) => {
            for r in refs {
                assert!(r.points.is_file());
            }
        }
        Err(e) => one_line(e),
    }
}

/// The devkit's four tables (lidarseg.json may be absent: an empty fourth part removes it).
fn nuscenes_tables(data: &[u8]) {
    let p = split(data, 4);
    let names = ["sample_data.json", "sample.json", "scene.json", "lidarseg.json"];
    for (name, bytes) in names.iter().zip(&p) {
        put(&format!("tables/v1.0-fuzz/{name}"), bytes);
    }
    if p[3].is_empty() {
        let _ = std::fs::remove_file(scratch().join("tables/v1.0-fuzz/lidarseg.json"));
    }
    if let Err(e) = frnet::data::nuscenes_list_from_tables(&scratch().join("tables"), "v1.0-fuzz") {
        one_line(e)
    }
}

/// `experiments train FILE --dry-run`: parse, validate, resolve, build the model config and the
/// training pipeline.
fn run_file(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let cfg = match semi::SemiRunConfig::from_toml(text, "fuzz.toml") {
        Ok(c) => c,
        Err(e) => return one_line(e),
    };
    if let Err(e) = cfg.validate() {
        return one_line(e);
    }
    let cfg = match cfg.resolved() {
        Ok(c) => c,
        Err(e) => return one_line(e),
    };
    let kind = match cfg.kind() {
        Ok(k) => k,
        Err(e) => return one_line(e),
    };
    let model = match cfg.model.build(kind) {
        Ok(m) => m,
        Err(e) => return one_line(e),
    };
    if let Err(e) = frnet::train::train_pipeline(&cfg.augment, kind, &model) {
        one_line(e)
    }
}

/// `experiments run FILE --dry-run`: the grid's plan and its printed cell list.
fn grid_file(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let out = scratch().join("grid-out");
    match experiments::grid::plan::resolve(text, "fuzz.toml", &[], Some(&out)) {
        Ok(plan) => drop(experiments::grid::runner::dry_run(&plan)),
        Err(e) => one_line(e),
    }
}

/// Two small labelled scans, fixed: what the pipeline and plan targets transform.
pub fn fixed_scans() -> &'static [Scan; 2] {
    static SCANS: OnceLock<[Scan; 2]> = OnceLock::new();
    SCANS.get_or_init(|| {
        let make = |seed: u32| {
            let pts: Vec<[f32; 4]> = (0..400u32)
                .map(|i| {
                    let a = (i * 7 + seed) as f32 * 0.05;
                    let r = 4.0 + (i % 37) as f32 * 0.9;
                    [r * a.cos(), r * a.sin(), -1.7 + (i % 11) as f32 * 0.3, (i % 13) as f32 / 13.0]
                })
                .collect();
            let sem =
                (0..400u32).map(|i| [10, 40, 48, 50, 70, 81][(i as usize + seed as usize) % 6]).collect();
            let inst = (0..400u32).map(|i| if i % 50 < 10 { 1 + i / 50 } else { 0 }).collect();
            Scan::from_xyzi(pts).with_labels(sem, Some(inst)).unwrap()
        };
        [make(0), make(3)]
    })
}

/// `experiments augment --pipeline FILE`: parse, build, run once on a fixed pair.
fn pipeline_toml(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let cfg = match experiments::cmd::augment::parse_pipeline_toml(text) {
        Ok(c) => c,
        Err(e) => return one_line(e),
    };
    let pipeline = match mixing::Pipeline::new(cfg) {
        Ok(p) => p,
        Err(e) => return one_line(e),
    };
    let [a, b] = fixed_scans();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let source = [b.clone()];
    match pipeline.run(&mut rng, a, &source[..]) {
        Ok((plan, out)) => {
            // The plan it logged replays to the same scan.
            assert_eq!(plan.replay(a, &source[..]).expect("a logged plan replays"), out);
        }
        Err(e) => one_line(e),
    }
}

/// `experiments augment --plan FILE`: a logged plan (JSON) replayed on a fixed pair.
fn plan_replay(data: &[u8]) {
    let Ok(plan) = serde_json::from_slice::<PipelinePlan>(data) else { return };
    let [a, b] = fixed_scans();
    let source = [b.clone(), a.clone()];
    if let Err(e) = plan.replay(a, &source[..]) {
        one_line(e)
    }
}

/// The bytes [`scan_from`] reads back to `scan`'s points (to seed the corpus from real scans).
pub fn points_bytes(scan: &Scan) -> Vec<u8> {
    let mut out = Vec::new();
    for (i, p) in scan.xyzi.iter().enumerate() {
        for v in &p[..3] {
            out.extend_from_slice(&((v * 100.0).clamp(-32768.0, 32767.0) as i16).to_le_bytes());
        }
        let label = scan.semantic.as_ref().map_or(0, |s| s[i] as u8);
        out.extend_from_slice(&[(p[3].clamp(0.0, 1.0) * 255.0) as u8, label]);
    }
    out
}

/// Reads points 8 bytes each (x, y, z as i16 centimetres, intensity u8, label u8) from `bytes`.
fn scan_from(bytes: &[u8]) -> Scan {
    let mut pts = Vec::new();
    let (mut sem, mut inst) = (Vec::new(), Vec::new());
    for c in bytes.chunks_exact(8) {
        let v = |i: usize| i16::from_le_bytes([c[i], c[i + 1]]) as f32 / 100.0;
        pts.push([v(0), v(2), v(4), c[6] as f32 / 255.0]);
        sem.push([0, 10, 30, 40, 48, 50, 70, 71, 72, 80, 81, 252][c[7] as usize % 12]);
        inst.push((c[7] / 64) as u32);
    }
    Scan::from_xyzi(pts).with_labels(sem, Some(inst)).unwrap()
}

/// Every mixer and RangeInterpolation (every window) on two arbitrary scans and small
/// arbitrary settings: sample, apply, and the plan's JSON round trip replays the same scan.
fn mixers(data: &[u8]) {
    if data.len() < 8 {
        return;
    }
    let (head, rest) = data.split_at(8);
    let p = split(rest, 2);
    let (a, b) = (scan_from(p[0]), scan_from(p[1]));
    let seed = u64::from(head[0]);
    let grid = GridSpec {
        height: 1 + head[1] as usize % 64,
        // Small grids: a full-size one spends each run in the per-pixel fill, not in new paths.
        width: 1 + head[2] as usize % 128,
        fov_up_deg: 3.0 - (head[3] % 8) as f32,
        fov_down_deg: -25.0 + (head[3] / 8) as f32,
    };
    let areas = vec![head[4] as usize % 9, 1 + head[5] as usize % 8];
    check_mixer(&FrustumMix { grid, vertical_areas: areas.clone(), ..FrustumMix::default() }, seed, &a, &b);
    check_mixer(
        &LaserMix { areas: areas.clone(), fov_up_deg: grid.fov_up_deg, fov_down_deg: grid.fov_down_deg },
        seed,
        &a,
        &b,
    );
    check_mixer(&PolarMix { swap_p: f64::from(head[6]) / 255.0, ..PolarMix::default() }, seed, &a, &b);
    check_mixer(&InstanceCopy::default(), seed, &a, &b);
    for window in Window::ALL {
        let ri = RangeInterp { grid, window, min_valid: head[7] as usize % 4, ..RangeInterp::default() };
        check_transform(&ri, seed, &a);
    }
}

fn check_mixer<M: Mixer>(m: &M, seed: u64, a: &Scan, b: &Scan) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    match m.run(&mut rng, a, b) {
        Ok((plan, out)) => {
            assert_eq!(out.semantic.as_ref().map(Vec::len), Some(out.len()), "labels travel with points");
            let back: M::Plan = serde_json::from_str(&serde_json::to_string(&plan).unwrap()).unwrap();
            assert_eq!(m.apply(&back, a, b).expect("a plan that applied once replays"), out);
        }
        Err(e) => one_line(e),
    }
}

fn check_transform<T: Transform>(t: &T, seed: u64, a: &Scan) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    match t.run(&mut rng, a) {
        Ok((_, out)) => {
            assert!(out.len() >= a.len(), "RangeInterpolation only adds points");
            assert_eq!(&out.xyzi[..a.len()], &a.xyzi[..]);
        }
        Err(e) => one_line(e),
    }
}

/// `experiments eval --checkpoint DIR`: config.json, state.json, model.safetensors and
/// optimizer.safetensors from the input, loaded as eval and resume load them.
fn checkpoint(data: &[u8]) {
    let p = split(data, 4);
    let dir = scratch().join("ckpt");
    let _ = std::fs::remove_dir_all(&dir);
    let names = ["config.json", "state.json", "model.safetensors", "optimizer.safetensors"];
    for (name, bytes) in names.iter().zip(&p) {
        put(&format!("ckpt/{name}"), bytes);
    }
    // Half the inputs carry the SHA256SUMS a save writes, so the checked path is fuzzed too
    // (its parser's bad lines have unit tests); the others load as checkpoints from before it.
    if data.len().is_multiple_of(2) {
        use sha2::Digest;
        let mut sums = String::new();
        for (name, bytes) in names.iter().zip(&p) {
            let hex: String = sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect();
            sums.push_str(&format!("{hex}  {name}\n"));
        }
        put("ckpt/SHA256SUMS", sums.as_bytes());
    }
    let loaded = match frnet::eval::load_model(&dir, &Device::Cpu) {
        Ok(l) => l,
        Err(e) => return one_line(e),
    };
    let Ok(mut opt) = frnet::optim::AdamW::new(&loaded.varmap, frnet::optim::AdamWConfig::default()) else {
        return;
    };
    if let Err(e) = frnet::checkpoint::load_optimizer(&dir, &mut opt) {
        one_line(e)
    }
}
