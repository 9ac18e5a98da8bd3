//! `experiments params` end to end: the paper's parameter counts (design §8, which the paper's
//! 10.0 M confirms), the Fast-FRNet hypothesis' 7.67 M, and the forward compute of design §9.

use e2e::{count, run_fails, run_json};

/// Design §8, SemanticKITTI (20 logits), depth 34.
const FRNET_BLOCKS: [(&str, u64); 12] = [
    ("voxel_encoder", 112_288),
    ("backbone.stem", 231_040),
    ("backbone.point_stem", 49_408),
    ("backbone.fusion_stem", 295_168),
    ("backbone.res_layers", 4_776_704),
    ("backbone.point_fusion_layers", 132_096),
    ("backbone.pixel_fusion_layers", 1_180_672),
    ("backbone.attention_layers", 1_181_696),
    ("backbone.fuse_layers", 1_770_240),
    ("backbone.point_fuse_layers", 197_376),
    ("decode_head", 92_564),
    ("auxiliary_head", 10_320),
];

#[test]
fn paper_model_has_design_section_8_counts() {
    let v = run_json(&["params", "--model", "frnet", "--dataset", "semantickitti"]);
    assert_eq!(count(&v, "total"), 10_029_572);
    assert_eq!(v["model"], "frnet");
    assert_eq!(v["dataset"], "semantickitti");
    assert_eq!(v["grid"], serde_json::json!([64, 512]));
    let blocks = v["blocks"].as_object().unwrap();
    assert_eq!(blocks.len(), FRNET_BLOCKS.len(), "{blocks:?}");
    for (name, n) in FRNET_BLOCKS {
        assert_eq!(blocks[name].as_u64(), Some(n), "{name}");
    }
    // Design §9 at the default 120k points: 144.2 GMAC 2D + 69.0 GMAC points ≈ 427 GFLOP.
    assert_eq!(count(&v, "points"), 120_000);
    assert_eq!(count(&v, "mac_per_point"), 575_232);
    let f = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} missing in {v}"));
    assert_eq!((f("forward_gmac_2d") * 10.0).round() / 10.0, 144.2);
    assert_eq!((f("forward_gmac_points") * 10.0).round() / 10.0, 69.0);
    assert_eq!(f("forward_gflop").round(), 427.0);
    assert!((f("forward_gflop") - 2.0 * f("forward_gmac")).abs() < 1e-9);
}

#[test]
fn fast_frnet_and_nuscenes_totals() {
    let v = run_json(&["params", "--model", "fast-frnet"]);
    assert_eq!(count(&v, "total"), 7_666_180);
    // Depth 18: only the residual stages change, (2, 2, 2, 2) blocks.
    assert_eq!(v["blocks"]["backbone.res_layers"].as_u64(), Some(8 * 295_424 + 3 * 16_640));
    assert_eq!((v["forward_gmac_2d"].as_f64().unwrap() * 10.0).round() / 10.0, 127.2);
    let v = run_json(&["params", "--model", "frnet", "--dataset", "nuscenes", "--points", "34000"]);
    assert_eq!(count(&v, "total"), 10_027_829);
    assert_eq!(v["grid"], serde_json::json!([32, 480]));
    assert_eq!((v["forward_gmac_2d"].as_f64().unwrap() * 10.0).round() / 10.0, 67.6);
}

#[test]
fn text_report_lists_every_block() {
    let out = e2e::run(&["params", "--model", "frnet-cpu"]);
    let (stdout, stderr) = e2e::text(&out);
    assert!(out.status.success(), "{stderr}");
    for (name, _) in FRNET_BLOCKS {
        assert!(stdout.lines().any(|l| l.starts_with(name)), "{name} missing in\n{stdout}");
    }
    assert!(stdout.lines().any(|l| l.starts_with("total")), "{stdout}");
}

#[test]
fn unknown_preset_is_one_error_line() {
    let line = run_fails(&["params", "--model", "frnet-huge"]);
    assert!(line.contains("frnet-huge") && line.contains("frnet-tiny"), "{line}");
    let line = run_fails(&["params", "--model", "frnet", "--dataset", "waymo"]);
    assert!(line.contains("waymo"), "{line}");
}

/// A reader that has gone away (`experiments params | head -1`) ends the binary the way it ends
/// `cat`: killed by SIGPIPE, silently, where `println!` used to panic with a backtrace.
#[cfg(unix)]
#[test]
fn closed_stdout_ends_quietly_not_in_a_panic() {
    use std::os::unix::process::ExitStatusExt;
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = std::process::Command::new(e2e::experiments_bin())
        .args(["params", "--model", "frnet-cpu"])
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.signal(), Some(13), "SIGPIPE expected: {:?} {stderr}", out.status);
}
