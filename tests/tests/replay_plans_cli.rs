//! A mean-teacher run's `plans` events replayed through `experiments augment --plan` give the
//! scans the step trained on: the labeled scan (FrustumMix and InstanceCopy partners included)
//! and the unlabeled view through the run's `replay/*.toml` pipelines, and both mixes from those
//! two outputs with the logged LaserMix plan.

use std::fs;
use std::path::Path;

use e2e::{run_json, s};
use frnet::data::{kitti, DatasetKind};
use frnet::train::{labeled_scans, train_pipeline, ScanSet};
use mixing::{Mixer, Scan};
use semi::{LabelSplit, MeanTeacherStep, SemiRunConfig};
use serde_json::Value;

fn run_file(root: &Path, out: &Path) -> String {
    format!(
        r#"output = "{out}"
[dataset]
format = "semantickitti"
root = "{root}"
train_sequences = ["00"]
val_sequences = ["01"]
max_points = 2000
max_val_scans = 1
[model]
preset = "frnet-tiny"
[augment]
train = "authors-train"
[loop]
steps = 3
batch_size = 1
val_every = 3
log_every = 1
[semi]
mixer = "laser_mix"
fraction = 0.34
threshold = 0.0
"#,
        out = out.display(),
        root = root.display()
    )
}

/// Points and training-id labels of a `.bin` (+ `.label`) that `augment` wrote.
fn read(points: &Path, labels: Option<&Path>) -> Scan {
    let mut scan = kitti::read_scan(points, labels).unwrap();
    if let Some(sem) = scan.semantic.as_mut() {
        *sem = DatasetKind::SemanticKitti.label_map().to_train_slice(sem);
    }
    scan
}

/// `--input`/`--labels` (or `--other`/`--other-labels`) of a record's files; `--no-labels` when
/// the record has none.
fn file_args(flag: &str, labels_flag: &str, f: &Value, args: &mut Vec<String>) {
    args.extend([flag.to_string(), f["points"].as_str().unwrap().to_string()]);
    if let Some(l) = f["labels"].as_str() {
        args.extend([labels_flag.to_string(), l.to_string()]);
    }
}

fn augment(args: &[String]) -> Value {
    run_json(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

#[test]
fn logged_plans_replay_through_augment_to_the_scans_the_step_trained_on() {
    let dir = tempfile::tempdir().unwrap();
    let (root, out, work) = (dir.path().join("data"), dir.path().join("run"), dir.path().join("replay"));
    let synth = frnet::synth::SynthConfig { sequences: 2, scans_per_sequence: 3, ..Default::default() };
    frnet::synth::write_dataset(&synth, &root, &mut |_, _| {}).unwrap();
    fs::create_dir_all(&work).unwrap();
    let text = run_file(&root, &out);
    fs::write(dir.path().join("run.toml"), &text).unwrap();
    let o = std::process::Command::new(e2e::experiments_bin())
        .args(["train", s(&dir.path().join("run.toml")), "--quiet"])
        .output()
        .unwrap();
    assert!(o.status.success(), "train failed: {}", e2e::text(&o).1);

    // The scans of optimiser step 2 (0-based index 1), built in this process.
    let cfg = SemiRunConfig::from_toml(&text, "run.toml").unwrap();
    let (kind, semi) = (cfg.kind().unwrap(), cfg.semi.clone().unwrap());
    let train = ScanSet::open(&cfg.dataset.data_config().unwrap(), frnet::data::Split::Train).unwrap();
    let split = LabelSplit::uniform(train.len(), semi.fraction, semi.split_seed).unwrap();
    let model = cfg.model.build(kind).unwrap();
    let (lab_set, unl_set) = (split.labeled_set(&train), split.unlabeled_set(&train));
    let pipeline = train_pipeline(&cfg.augment, kind, &model).unwrap();
    let lab = labeled_scans(&lab_set, &pipeline, &cfg.train, cfg.dataset.budget(), 1).unwrap().0;
    let mt = MeanTeacherStep::new(&cfg, &model, lab_set, unl_set).unwrap();
    let unl = mt.unlabeled_scans(1).unwrap();

    let events = fs::read_to_string(out.join("events.jsonl")).unwrap();
    let events: Vec<Value> = events.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let plans: Vec<&Value> = events.iter().filter(|e| e["type"] == "plans").collect();
    assert_eq!(plans.iter().map(|e| e["step"].as_u64().unwrap()).collect::<Vec<_>>(), [1, 2, 3]);
    let step = plans[1];

    // Labeled and unlabeled scans: each record is itself the --plan file.
    let mut outs = Vec::new();
    for (role, want) in [("labeled", &lab[0]), ("unlabeled", &unl[0])] {
        let record = &step[role][0];
        let plan = work.join(format!("{role}.json"));
        fs::write(&plan, record.to_string()).unwrap();
        let (bin, label) = (work.join(format!("{role}.bin")), work.join(format!("{role}.label")));
        let pipeline = out.join("replay").join(format!("{role}.toml"));
        let mut args: Vec<String> =
            ["augment", "--pipeline", s(&pipeline), "--dataset", "semantickitti"].map(String::from).to_vec();
        file_args("--input", "--labels", &record["input"], &mut args);
        for other in record["others"].as_array().into_iter().flatten() {
            file_args("--other", "--other-labels", other, &mut args);
        }
        let labeled = record["input"]["labels"].is_string();
        if !labeled {
            args.push("--no-labels".into());
        }
        args.extend(["--plan", s(&plan), "--out", s(&bin)].map(String::from));
        if labeled {
            args.extend(["--out-labels".to_string(), s(&label).to_string()]);
        }
        let v = augment(&args);
        assert_eq!(v["plan"], record["plan"], "{role}");
        let got = read(&bin, labeled.then_some(label.as_path()));
        assert_eq!(got.xyzi, want.xyzi, "{role}: points");
        assert_eq!(got.semantic, want.semantic, "{role}: labels");
        outs.push(bin);
    }
    let ops: Vec<&str> = step["labeled"][0]["plan"]["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["op"].as_str().unwrap())
        .collect();
    assert_eq!(ops[0], "subsample", "the point budget comes first: {ops:?}");
    assert!(step["labeled"][0]["others"].as_array().is_some_and(|o| !o.is_empty()), "partners drawn");

    // The two mixes: the logged plan on (labeled, unlabeled) and on (unlabeled, labeled).
    let record = &step["mixed"][0];
    assert_eq!(record["op"], "laser_mix");
    let plan = work.join("mix.json");
    fs::write(&plan, record.to_string()).unwrap();
    let laser: mixing::LaserMixPlan = serde_json::from_value(record["plan"].clone()).unwrap();
    let strip = |s: &Scan| Scan { semantic: None, instance: None, created: None, ..s.clone() };
    for (n, (a, b), (sa, sb)) in
        [(1, (&outs[0], &outs[1]), (&lab[0], &unl[0])), (2, (&outs[1], &outs[0]), (&unl[0], &lab[0]))]
    {
        let bin = work.join(format!("mix{n}.bin"));
        let args = ["augment", "--op", "laser_mix", "--input", s(a), "--other", s(b), "--no-labels"];
        let args: Vec<String> =
            args.iter().chain(&["--plan", s(&plan), "--out", s(&bin)]).map(|a| a.to_string()).collect();
        augment(&args);
        let want = mixing::LaserMix::default().apply(&laser, &strip(sa), &strip(sb)).unwrap();
        assert_eq!(read(&bin, None).xyzi, want.xyzi, "mix {n}");
    }
}
