//! `experiments eval --robustness ROOT_C`: the checkpoint on every corruption × level folder of
//! a Robo3D benchmark (as `experiments corrupt` writes it), scored as Robo3D does — per-level
//! mIoU, CE and RR per corruption against MinkUNet-18 (cr 1.0), mCE and mRR — beside the
//! baseline's and FRNet's published rows. mIoU is semantic-kitti-api's (all classes).

use std::path::Path;

use anyhow::{Context, Result};
use frnet::data::{read_nuscenes_list, DatasetKind, ScanRef};
use frnet::eval::robustness::{score, Baseline, RobustnessScore, FRNET_KITTI_C, FRNET_NUSCENES_C};
use frnet::eval::{evaluate, Predictor};
use frnet::train::ScanSet;
use mixing::corrupt::{Corruption, Level, Robo3dSet};
use serde_json::{json, Value};

use super::corrupt::kitti_folder;
use super::eval::evenly_spaced;
use crate::progress;

/// One level folder's score.
pub struct LevelScore {
    pub corruption: Corruption,
    pub level: Level,
    pub scans: usize,
    pub miou: f64,
}

/// Evaluates every `<corruption>/<level>` folder under `root` (missing ones are skipped).
pub fn evaluate_levels(
    predictor: &Predictor<'_>,
    kind: DatasetKind,
    root: &Path,
    max_scans: Option<usize>,
    quiet: bool,
) -> Result<Vec<LevelScore>> {
    let names = kind.label_map().class_names();
    let mut out = Vec::new();
    for c in Corruption::ALL {
        for l in Level::ALL {
            let dir = root.join(c.name()).join(l.name());
            if !dir.is_dir() {
                continue;
            }
            let refs = level_refs(kind, &dir)?;
            let set = ScanSet::from_refs(kind, evenly_spaced(refs, max_scans));
            let bar = progress::bar(set.len() as u64, &format!("{c} {l}"), quiet);
            let report = evaluate(predictor, &set, |done| bar.set_position(done as u64))
                .with_context(|| format!("evaluating {}", dir.display()))?;
            bar.finish_and_clear();
            out.push(LevelScore {
                corruption: c,
                level: l,
                scans: report.scans,
                miou: 100.0 * report.points.report(&names).miou_sk_api,
            });
        }
    }
    if out.is_empty() {
        anyhow::bail!(
            "--robustness {}: no <corruption>/<level> folders inside (see `experiments corrupt`)",
            root.display()
        );
    }
    Ok(out)
}

fn level_refs(kind: DatasetKind, dir: &Path) -> Result<Vec<ScanRef>> {
    if kind == DatasetKind::NuScenes {
        Ok(read_nuscenes_list(&dir.join("scans.txt"))?)
    } else {
        kitti_folder(dir)
    }
}

/// Robo3D's benchmark of a dataset kind.
pub fn robo3d_set(kind: DatasetKind) -> Robo3dSet {
    frnet::eval::corrupted::robo3d_set(kind)
}

/// CE / RR of the corruptions with all three levels scored.
pub fn scores(set: Robo3dSet, clean: f64, levels: &[LevelScore]) -> RobustnessScore {
    let per: Vec<(Corruption, [f64; 3])> = Corruption::ALL
        .into_iter()
        .filter_map(|c| {
            let m: Vec<f64> = Level::ALL
                .iter()
                .filter_map(|&l| levels.iter().find(|s| s.corruption == c && s.level == l).map(|s| s.miou))
                .collect();
            (m.len() == 3).then(|| (c, [m[0], m[1], m[2]]))
        })
        .collect();
    score(&Baseline::minkunet18(set), clean, &per)
}

/// The table: one row per corruption, the means, and the published rows beside them.
pub fn print_table(set: Robo3dSet, clean: f64, levels: &[LevelScore]) {
    let base = Baseline::minkunet18(set);
    let frnet = match set {
        Robo3dSet::Semantickitti => FRNET_KITTI_C,
        Robo3dSet::Nuscenes => FRNET_NUSCENES_C,
    };
    let s = scores(set, clean, levels);
    println!(
        "clean mIoU {clean:.2} (MinkUNet-18 {:.2}, FRNet paper {:.2}); mIoU in %, CE and RR in %",
        base.clean, frnet.0
    );
    println!(
        "| corruption | light | moderate | heavy | mean | CE | RR | MinkUNet-18 mean | FRNet paper mean |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (i, c) in Corruption::ALL.into_iter().enumerate() {
        let cell = |l: Level| {
            levels
                .iter()
                .find(|s| s.corruption == c && s.level == l)
                .map_or("–".to_string(), |s| format!("{:.2}", s.miou))
        };
        let (mean, ce, rr) = match s.per.iter().find(|p| p.corruption == c) {
            Some(p) => (
                format!("{:.2}", p.miou.iter().sum::<f64>() / 3.0),
                format!("{:.2}", 100.0 * p.ce),
                format!("{:.2}", 100.0 * p.rr),
            ),
            None => ("–".into(), "–".into(), "–".into()),
        };
        println!(
            "| {c} | {} | {} | {} | {mean} | {ce} | {rr} | {:.2} | {:.2} |",
            cell(Level::Light),
            cell(Level::Moderate),
            cell(Level::Heavy),
            base.mean[i],
            frnet.1[i]
        );
    }
    match (s.mce, s.mrr) {
        (Some(mce), Some(mrr)) => {
            println!("mCE {:.2}, mRR {:.2} (FRNet paper: {})", 100.0 * mce, 100.0 * mrr, paper_means(set))
        }
        _ => println!(
            "mCE / mRR: need all eight corruptions at three levels ({} scored); FRNet paper: {}",
            s.per.len(),
            paper_means(set)
        ),
    }
}

fn paper_means(set: Robo3dSet) -> &'static str {
    match set {
        Robo3dSet::Semantickitti => "mCE 96.80, mRR 80.04",
        Robo3dSet::Nuscenes => "mCE 98.63, mRR 77.48",
    }
}

pub fn to_json(set: Robo3dSet, clean: f64, levels: &[LevelScore]) -> Value {
    let s = scores(set, clean, levels);
    json!({
        "benchmark": Baseline::minkunet18(set).name,
        "clean_miou": clean,
        "levels": levels.iter().map(|l| json!({
            "corruption": l.corruption.name(), "level": l.level.name(), "scans": l.scans, "miou": l.miou,
        })).collect::<Vec<_>>(),
        "corruptions": s.per.iter().map(|p| json!({
            "corruption": p.corruption.name(), "miou": p.miou, "ce": 100.0 * p.ce, "rr": 100.0 * p.rr,
        })).collect::<Vec<_>>(),
        "mce": s.mce.map(|v| 100.0 * v),
        "mrr": s.mrr.map(|v| 100.0 * v),
    })
}
