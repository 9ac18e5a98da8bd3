//! The fuzz targets' committed corpora (`fuzz/corpus/TARGET/`), replayed through the targets'
//! own bodies (`e2e::fuzz`) on stable Rust: every seed and every input that once crashed a
//! target (its regression file) must run clean. `write_seed_corpora` (ignored) rebuilds the
//! seeds from the real sample scans and the shipped configs.

use std::fs;
use std::path::{Path, PathBuf};

use e2e::fuzz::{self, join, TARGETS};
use e2e::shared_data;
use frnet::data::DatasetKind;
use mixing::{Pipeline, PipelineConfig, Scan};
use rand::SeedableRng;

fn corpus_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus")
}

#[test]
fn every_committed_fuzz_input_runs_clean() {
    // As under cargo fuzz: candle then appends backtraces to its errors, which must not reach a
    // message (regress-build-error-backtrace). Set before the first capture reads it.
    std::env::set_var("RUST_BACKTRACE", "1");
    let mut total = 0;
    for target in TARGETS {
        let dir = corpus_root().join(target);
        let mut files: Vec<PathBuf> = fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert!(!files.is_empty(), "no corpus for fuzz target {target}");
        for f in &files {
            let data = fs::read(f).unwrap();
            // A panic names the file: run it again with `cargo fuzz run TARGET FILE`.
            let r = std::panic::catch_unwind(|| fuzz::run(target, &data));
            assert!(r.is_ok(), "fuzz target {target} panicked on {}", f.display());
        }
        total += files.len();
    }
    fuzz::remove_scratch();
    println!("{total} corpus inputs over {} targets ran clean", TARGETS.len());
}

fn write(target: &str, name: &str, bytes: &[u8]) {
    let dir = corpus_root().join(target);
    fs::create_dir_all(&dir).unwrap();
    fs::write(dir.join(name), bytes).unwrap();
}

/// The first `n` records of a real file.
fn head(path: &Path, record: usize, n: usize) -> Vec<u8> {
    let b = fs::read(path).unwrap();
    b[..(record * n).min(b.len())].to_vec()
}

/// Rebuilds the seed corpora (run by hand: `cargo test -p e2e --test fuzz_corpus -- --ignored`).
#[test]
#[ignore]
fn write_seed_corpora() {
    let Some(data) = shared_data() else { return };
    let seq = data.join("semantickitti-sample/sequences/00");
    let (bin, label) = (seq.join("velodyne/000000.bin"), seq.join("labels/000000.label"));
    let (pts, labels) = (head(&bin, 16, 300), head(&label, 4, 300));
    for sel in [0u8, 1] {
        let mut seed = vec![sel];
        seed.extend(join(&[&pts, &labels]));
        write("kitti_scan", &format!("seed-kitti-300-{sel}"), &seed);
    }
    let mut short = vec![0u8];
    short.extend(join(&[&pts, &labels[..400]]));
    write("kitti_scan", "seed-kitti-label-count", &short);

    // SemanticPOSS: 64 KITTI points with a 40x1800 tag of 64 set pixels.
    let mut tag = vec![0u8; 40 * 1800];
    for i in 0..64 {
        tag[i * 1000 + 17] = 1;
    }
    write("poss_scan", "seed-poss-64", &join(&[&pts[..64 * 16], &labels[..64 * 4], &tag]));
    write("poss_scan", "seed-poss-no-tag", &join(&[&pts[..64 * 16], &labels[..64 * 4], &[]]));

    let nus = fs::read_dir(data.join("nuscenes-sample")).unwrap().next().unwrap().unwrap().path();
    let npts = head(&nus, 20, 300);
    let nlab: Vec<u8> = (0..300u32).map(|i| (i * 7 % 32) as u8).collect();
    write("nuscenes_scan", "seed-nuscenes-300", &join(&[&npts, &nlab]));

    write(
        "nuscenes_list",
        "seed-list",
        b"# points labels\na.pcd.bin a_lidarseg.bin scene=scene-0001 token=abc123\n\na.pcd.bin - token=t2\n",
    );
    let sample_data =
        br#"[{"token":"sd1","sample_token":"s1","filename":"samples/LIDAR_TOP/a.pcd.bin","timestamp":1},
{"token":"sd2","sample_token":"s1","filename":"sweeps/LIDAR_TOP/b.pcd.bin","timestamp":2}]"#;
    let sample = br#"[{"token":"s1","scene_token":"sc1","timestamp":1}]"#;
    let scene = br#"[{"token":"sc1","name":"scene-0001"}]"#;
    let lidarseg =
        br#"[{"token":"l1","sample_data_token":"sd1","filename":"lidarseg/v1.0-mini/l1_lidarseg.bin"}]"#;
    write("nuscenes_tables", "seed-tables", &join(&[sample_data, sample, scene, lidarseg]));
    write("nuscenes_tables", "seed-tables-test", &join(&[sample_data, sample, scene, b""]));

    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../experiments/configs");
    for entry in fs::read_dir(&configs).unwrap() {
        let p = entry.unwrap().path();
        let name = p.file_stem().unwrap().to_string_lossy().into_owned();
        let text = fs::read(&p).unwrap();
        write("grid_file", &format!("seed-{name}"), &text);
        if name == "synth_frnet_cpu" {
            write("run_file", "seed-synth_frnet_cpu", &text);
        }
    }
    write("run_file", "seed-tiny", e2e::TINY_RUN.as_bytes());
    let semi = format!("{}[semi]\nfraction = 0.1\nmixer = \"laser_mix\"\n", e2e::TINY_RUN);
    write("run_file", "seed-tiny-semi", semi.as_bytes());

    let presets = [
        ("authors_train_kitti", PipelineConfig::authors_train_kitti()),
        ("authors_train_nuscenes", PipelineConfig::authors_train_nuscenes()),
        ("authors_test_kitti", PipelineConfig::authors_test_kitti()),
        ("lasermix_view", PipelineConfig::lasermix_view()),
    ];
    let [a, b] = fuzz::fixed_scans();
    let source: Vec<Scan> = vec![b.clone(), a.clone()];
    for (name, cfg) in presets {
        write("pipeline_toml", &format!("seed-{name}"), toml::to_string(&cfg).unwrap().as_bytes());
        let pipeline = Pipeline::new(cfg).unwrap();
        for seed in 0..3 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let (plan, _) = pipeline.run(&mut rng, a, &source[..]).unwrap();
            let json = serde_json::to_vec(&plan).unwrap();
            write("plan_replay", &format!("seed-{name}-{seed}"), &json);
        }
    }
    let corrupt =
        "[[steps]]\nop = \"corrupt\"\ncorruption = \"fog\"\nlevel = \"light\"\n\n[[steps]]\nop = \"flip\"\n";
    write("pipeline_toml", "seed-corrupt", corrupt.as_bytes());

    let scan = frnet::data::load_scan(DatasetKind::SemanticKitti, &bin, Some(&label)).unwrap();
    let part = |from: usize| {
        let s = Scan::from_xyzi(scan.xyzi[from..from + 200].to_vec())
            .with_labels(scan.semantic.as_ref().unwrap()[from..from + 200].to_vec(), None)
            .unwrap();
        fuzz::points_bytes(&s)
    };
    let mut m = vec![3u8, 15, 64, 0, 3, 1, 128, 2];
    m.extend(join(&[&part(0), &part(50_000)]));
    write("mixers", "seed-real-pair", &m);

    // A checkpoint of a micro model (frnet-tiny's layout at 4 channels), with its optimizer.
    let mut cfg = frnet::model::ModelConfig::frnet_tiny(DatasetKind::SemanticKitti);
    cfg.encoder_channels = vec![4, 4, 4, 4];
    cfg.compression_channels = 4;
    cfg.stem_channels = vec![4, 4, 4];
    cfg.channels = 4;
    cfg.fuse_channels = vec![4, 4];
    cfg.point_fuse_channels = vec![4, 4];
    let varmap = candle_nn::VarMap::new();
    let vb = candle_nn::VarBuilder::from_varmap(&varmap, candle_core::DType::F32, &candle_core::Device::Cpu);
    frnet::model::Frnet::new(vb, &cfg).unwrap();
    let opt = frnet::optim::AdamW::new(&varmap, frnet::optim::AdamWConfig::default()).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ckpt");
    let meta = frnet::checkpoint::CheckpointMeta { step: 3, total_steps: 10, ..Default::default() };
    frnet::checkpoint::save_checkpoint(&dir, &varmap, &cfg, Some(&opt), &meta).unwrap();
    let files = ["config.json", "state.json", "model.safetensors", "optimizer.safetensors"];
    let bytes: Vec<Vec<u8>> = files.iter().map(|f| fs::read(dir.join(f)).unwrap()).collect();
    let parts: Vec<&[u8]> = bytes.iter().map(Vec::as_slice).collect();
    write("checkpoint", "seed-micro", &join(&parts));
    // An odd length: loaded without SHA256SUMS, as a checkpoint from before it (e2e::fuzz).
    let mut unchecked = join(&parts);
    if unchecked.len().is_multiple_of(2) {
        unchecked.push(b'\n');
    }
    write("checkpoint", "seed-micro-unchecked", &unchecked);
    write("checkpoint", "seed-micro-no-optimizer", &join(&[parts[0], parts[1], parts[2], b""]));
}
