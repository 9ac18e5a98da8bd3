//! The memory check (issue 19): a run whose estimated training step exceeds the memory limit is
//! refused with one line before any step, and `loop.memory_check = false` trains regardless.

use std::path::Path;
use std::process::Command;

use e2e::{experiments_bin, text, TINY_RUN};

fn run_file(extra: &str) -> String {
    format!("output = \"out\"\n{TINY_RUN}[loop]\nsteps = 1\nbatch_size = 1\nlog_every = 1\n{extra}\n")
}

fn train(cwd: &Path, file: &str, env: Option<&str>) -> std::process::Output {
    std::fs::write(cwd.join("run.toml"), file).unwrap();
    let mut cmd = Command::new(experiments_bin());
    cmd.args(["--quiet", "train", "run.toml"]).current_dir(cwd);
    match env {
        Some(v) => cmd.env("FRNET_MEMORY_LIMIT_GIB", v),
        None => cmd.env_remove("FRNET_MEMORY_LIMIT_GIB"),
    };
    cmd.output().unwrap()
}

#[test]
fn a_step_over_the_limit_is_refused_before_it_starts() {
    let dir = tempfile::tempdir().unwrap();
    let out = train(dir.path(), &run_file("memory_limit_gib = 0.01"), Some("off"));
    let (_, stderr) = text(&out);
    assert!(!out.status.success(), "trained despite the limit: {stderr}");
    let line = stderr.lines().find(|l| l.contains("a training step needs about")).unwrap_or_else(|| {
        panic!("no refusal in: {stderr}");
    });
    assert!(line.contains("run.toml: a training step needs about"), "{line}");
    for part in [
        "(model frnet-tiny, 16x128 grid, batch 1, 2600 points; estimate from frnet::model::memory)",
        "but loop.memory_limit_gib is 0.01; lower dataset.max_points or loop.batch_size",
    ] {
        assert!(line.contains(part), "{part:?} not in {line}");
    }
    // Nothing of the run was written: no step ran.
    assert!(!dir.path().join("out").exists(), "the refused run wrote its folder");

    // The environment's limit applies when the file sets none.
    let out = train(dir.path(), &run_file(""), Some("0.02"));
    let (_, stderr) = text(&out);
    assert!(!out.status.success() && stderr.contains("but FRNET_MEMORY_LIMIT_GIB is 0.02"), "{stderr}");

    // Switched off, the same run trains its step.
    let out = train(dir.path(), &run_file("memory_limit_gib = 0.01\nmemory_check = false"), None);
    let (_, stderr) = text(&out);
    assert!(out.status.success(), "{stderr}");
    assert!(dir.path().join("out/checkpoints/last").is_dir());
}
