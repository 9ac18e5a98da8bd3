//! `experiments bench` end to end: it runs and reports positive, finite times. This checks the
//! command, not its speed (the tiny preset on a subsampled synthetic scan keeps it to seconds).

use e2e::{run_fails, run_json, s, shared_data};
use serde_json::Value;

fn positive(v: &Value, key: &str) -> f64 {
    let x = v[key].as_f64().unwrap_or_else(|| panic!("{key} is not a number in {v}"));
    assert!(x.is_finite() && x > 0.0, "{key} = {x}");
    x
}

#[test]
fn tiny_model_on_a_synthetic_scan() {
    let v = run_json(&[
        "bench",
        "--model",
        "frnet-tiny",
        "--iters",
        "1",
        "--warmup",
        "0",
        "--max-points",
        "8000",
        "--gemm-runs",
        "1",
        "--quiet",
    ]);
    assert_eq!(v["input_kind"], "synthetic");
    assert_eq!(v["points"], 8000);
    for key in ["forward_ms", "train_step_ms", "forward_gflop", "gemm_gflops", "points_per_s", "train_gflops"]
    {
        positive(&v, key);
    }
    assert!((positive(&v, "train_gflop") - 3.0 * positive(&v, "forward_gflop")).abs() < 1e-9);
    let parts: f64 = ["train_forward_ms", "train_loss_ms", "train_backward_ms", "train_optimiser_ms"]
        .iter()
        .map(|k| positive(&v, k))
        .sum();
    assert!((parts - positive(&v, "train_step_ms")).abs() < 1e-6 * parts.max(1.0));
}

#[test]
fn real_scan_without_training_and_gemm() {
    let Some(data) = shared_data() else { return };
    let (bin, _) = e2e::frame(&data, 0);
    let v = run_json(&[
        "bench",
        "--model",
        "frnet-tiny",
        "--input",
        s(&bin),
        "--iters",
        "1",
        "--warmup",
        "0",
        "--max-points",
        "5000",
        "--gemm-runs",
        "0",
        "--no-train",
        "--quiet",
    ]);
    assert_eq!(v["input_kind"], "file");
    assert_eq!(v["points_in_input"], 124_668);
    assert!(v["labels"].as_str().unwrap().ends_with("000000.label"), "{v}");
    positive(&v, "forward_ms");
    // Not measured: null, never NaN.
    assert!(v["train_step_ms"].is_null() && v["gemm_gflops"].is_null(), "{v}");
}

/// `--grid H W` times the preset on another frustum grid (Tab. 5): the report names it, and half
/// the preset's cells (8 × 128 against 16 × 128) cost less 2D-backbone compute.
#[test]
fn grid_override_sets_the_frustum_grid() {
    let bench = |grid: &[&str]| {
        let mut args = vec!["bench", "--model", "frnet-tiny", "--iters", "1", "--warmup", "0"];
        args.extend(["--max-points", "4000", "--gemm-runs", "0", "--no-train", "--quiet"]);
        args.extend(grid);
        run_json(&args)
    };
    let preset = bench(&[]);
    let small = bench(&["--grid", "8", "128"]);
    assert_eq!(small["grid"], serde_json::json!([8, 128]), "{small}");
    assert_ne!(preset["grid"], small["grid"]);
    assert!(positive(&small, "forward_gflop") < positive(&preset, "forward_gflop"));
    let line = run_fails(&["bench", "--model", "frnet-tiny", "--grid", "0", "128"]);
    assert!(line.contains("--grid 0 128"), "{line}");
}

#[test]
fn bad_arguments_are_one_error_line() {
    assert!(run_fails(&["bench", "--model", "nope"]).contains("nope"));
    assert!(run_fails(&["bench", "--model", "frnet-tiny", "--iters", "0"]).contains("--iters"));
    let line = run_fails(&["bench", "--model", "frnet-tiny", "--input", "/nonexistent/x.bin"]);
    assert!(line.contains("/nonexistent/x.bin"), "{line}");
}

/// `--stack` times the conv-stack workload on both kernel sets; at a small size the two agree
/// in FLOPs and both report every phase.
#[test]
fn conv_stack_fast_and_stock() {
    let v = run_json(&[
        "bench",
        "--stack",
        "--stock",
        "--stack-size",
        "8",
        "16",
        "--iters",
        "1",
        "--warmup",
        "0",
        "--gemm-runs",
        "1",
    ]);
    let stack = v["stack"].as_array().unwrap();
    assert_eq!(stack.len(), 2);
    assert_eq!(stack[0]["kernels"], "fast");
    assert_eq!(stack[1]["kernels"], "stock");
    for r in stack {
        assert_eq!(r["input"], serde_json::json!([64, 8, 16]));
        let gflop = positive(r, "forward_gflop");
        // stem 64->128 + 8 convs 128->128, 3x3, at 8x16 pixels.
        let expect = 2.0 * 9.0 * 128.0 * (64.0 + 8.0 * 128.0) * 128.0 / 1e9;
        assert!((gflop - expect).abs() < 1e-12, "{gflop} vs {expect}");
        positive(r, "forward_ms");
        positive(r, "train_step_ms");
    }
    // The fast kernels are instrumented, candle's are not.
    assert!(!stack[0]["train_kernels"].as_array().unwrap().is_empty());
    assert!(stack[1]["train_kernels"].as_array().unwrap().is_empty());
    assert!(run_fails(&["bench", "--stack", "--model", "frnet-tiny"]).contains("--model"));
}
