//! `experiments interp-holdout` on the real SemanticKITTI frames: its counts agree with
//! `augment --op range_interp` on the same scan, repeat for one seed, and bad input fails on one
//! line naming the cause.

use e2e::{count, frame, run_fails, run_json, s, shared_data};

#[test]
fn counts_match_augment_and_repeat_for_a_seed() {
    let Some(data) = shared_data() else { return };
    let (bin, label) = frame(&data, 0);
    let args = ["interp-holdout", s(&bin), "--windows", "1x3,5x5", "--draws", "2"];
    let v = run_json(&args);
    assert_eq!(v["points"], 124_668);
    assert_eq!(v["grid"], serde_json::json!([64, 2048]));
    let rows = v["windows"].as_array().unwrap();
    assert_eq!(rows.iter().map(|r| r["window"].as_str().unwrap()).collect::<Vec<_>>(), ["1x3", "5x5"]);
    // The points a window adds to the full scan are the ones augment adds.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.bin");
    for r in rows {
        let w = r["window"].as_str().unwrap();
        let a = ["augment", "--op", "range_interp", "--window", w, "--input", s(&bin), "--labels", s(&label)];
        let a = run_json(&[&a[..], &["--out", s(&out)]].concat());
        assert_eq!(r["created"].as_u64().unwrap() as usize, count(&a, "points_added"), "{w}");
        let sc = &r["score"];
        let n = |k: &str| sc[k].as_u64().unwrap();
        assert!(n("refilled") <= n("hidden") && n("scored") <= n("refilled"), "{r}");
        assert_eq!(n("scored") - n("label_kept") - n("label_ignored"), r["label_wrong"].as_u64().unwrap());
        // 5 % of ~100k occupied pixels, twice.
        assert!((7_000..13_000).contains(&n("hidden")), "{r}");
    }
    // Same hidden pixels for both windows; 5x5 reaches every pixel 1x3 reaches.
    assert_eq!(rows[0]["score"]["hidden"], rows[1]["score"]["hidden"]);
    assert!(rows[1]["score"]["refilled"].as_u64() >= rows[0]["score"]["refilled"].as_u64());
    assert_eq!(run_json(&args), v, "same seed, same result");
    let mut other = args.to_vec();
    other.extend(["--seed", "7"]);
    assert_ne!(run_json(&other)["windows"][0]["score"], v["windows"][0]["score"]);
}

#[test]
fn bad_input_is_one_line() {
    let Some(data) = shared_data() else { return };
    let unlabeled = data.join("kitti-unlabeled/seq00_000003.bin");
    let e = run_fails(&["interp-holdout", s(&unlabeled)]);
    assert!(e.contains("seq00_000003.bin: no labels found"), "{e}");
    let (bin, _) = frame(&data, 0);
    let e = run_fails(&["interp-holdout", s(&bin), "--hide", "1"]);
    assert!(e.contains("--hide 1 must lie strictly between 0 and 1"), "{e}");
    let e = run_fails(&["interp-holdout", s(&bin), "--windows", "2x2"]);
    assert!(e.contains("2x2") && e.contains("expected one of 1x3"), "{e}");
}
