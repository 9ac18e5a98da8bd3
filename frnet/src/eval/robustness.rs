//! Robo3D's robustness scores (datasets.md §5.1): corruption error CE and resilience rate RR
//! per corruption against the MinkUNet-18 (cr 1.0) baseline, and their means mCE / mRR.
//!
//! With mIoU in % and sums over the three levels l:
//! `CE_i = Σ_l (100 − mIoU_{i,l}) / Σ_l (100 − mIoU^base_{i,l})`,
//! `RR_i = Σ_l mIoU_{i,l} / (3 · mIoU_clean)`. The baseline enters CE only through its
//! per-corruption level sums, so Robo3D's published level averages are enough; its per-level
//! values (SemanticKITTI-C only, `docs/results/MinkUNet-18_cr1.0.md`) are kept for display.

use mixing::corrupt::{Corruption, Level, Robo3dSet};

/// MinkUNet-18 (cr 1.0) on SemanticKITTI-C: light, moderate, heavy per corruption in
/// [`Corruption::ALL`] order (Robo3D `docs/results/MinkUNet-18_cr1.0.md`).
const KITTI_BASE_LEVELS: [[f64; 3]; 8] = [
    [61.71, 58.32, 47.59],
    [58.38, 52.38, 51.21],
    [55.50, 53.70, 50.65],
    [42.78, 31.62, 24.35],
    [60.70, 56.78, 51.47],
    [59.87, 58.47, 56.68],
    [57.89, 54.68, 50.72],
    [57.53, 52.08, 28.53],
];

/// Level averages per corruption and the clean mIoU (Robo3D README / GET_STARTED.md).
const KITTI_BASE_MEAN: [f64; 8] = [55.87, 53.99, 53.28, 32.92, 56.32, 58.34, 54.43, 46.05];
const KITTI_BASE_CLEAN: f64 = 62.76;
const NUSCENES_BASE_MEAN: [f64; 8] = [53.64, 73.91, 40.35, 73.39, 68.54, 26.58, 63.83, 50.95];
const NUSCENES_BASE_CLEAN: f64 = 75.76;

/// FRNet's published rows (Robo3D README): clean, then the eight level averages. Robo3D gives
/// mCE 96.80 / mRR 80.04 (SemanticKITTI-C) and 98.63 / 77.48 (nuScenes-C) for them.
pub const FRNET_KITTI_C: (f64, [f64; 8]) = (67.55, [47.61, 62.15, 57.08, 56.80, 62.54, 40.94, 58.11, 47.30]);
pub const FRNET_NUSCENES_C: (f64, [f64; 8]) =
    (77.65, [69.14, 76.58, 69.49, 54.49, 68.32, 41.43, 58.74, 43.13]);

/// Robo3D's baseline for one benchmark.
#[derive(Debug, Clone, Copy)]
pub struct Baseline {
    pub name: &'static str,
    pub clean: f64,
    /// Level average per corruption, [`Corruption::ALL`] order.
    pub mean: [f64; 8],
    /// Per-level values where Robo3D publishes them.
    pub levels: Option<[[f64; 3]; 8]>,
}

impl Baseline {
    pub fn minkunet18(set: Robo3dSet) -> Self {
        match set {
            Robo3dSet::Semantickitti => Baseline {
                name: "MinkUNet-18 (cr 1.0), SemanticKITTI-C",
                clean: KITTI_BASE_CLEAN,
                mean: KITTI_BASE_MEAN,
                levels: Some(KITTI_BASE_LEVELS),
            },
            Robo3dSet::Nuscenes => Baseline {
                name: "MinkUNet-18 (cr 1.0), nuScenes-C",
                clean: NUSCENES_BASE_CLEAN,
                mean: NUSCENES_BASE_MEAN,
                levels: None,
            },
        }
    }

    /// The baseline's mIoU of one corruption at one level, where published.
    pub fn level(&self, c: Corruption, l: Level) -> Option<f64> {
        self.levels.map(|t| t[c.index()][l as usize])
    }
}

/// One corruption's scores: the model's three levels and CE / RR (fractions; ×100 for %).
#[derive(Debug, Clone, PartialEq)]
pub struct CorruptionScore {
    pub corruption: Corruption,
    pub miou: [f64; 3],
    pub ce: f64,
    pub rr: f64,
}

/// A whole benchmark's scores; `mce` / `mrr` only when all eight corruptions were scored.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustnessScore {
    pub clean: f64,
    pub per: Vec<CorruptionScore>,
    pub mce: Option<f64>,
    pub mrr: Option<f64>,
}

/// CE of one corruption (a fraction): `Σ_l (100 − mIoU_l) / Σ_l (100 − baseline_l)` over the
/// levels scored, mIoU in %; `baseline` is any model's mIoUs at the same levels (Robo3D's
/// MinkUNet-18, or a grid's reference row on data where Robo3D's numbers mean nothing).
pub fn corruption_error(miou: &[f64], baseline: &[f64]) -> f64 {
    debug_assert_eq!(miou.len(), baseline.len(), "the same levels");
    let err = |v: &[f64]| v.iter().map(|m| 100.0 - m).sum::<f64>();
    err(miou) / err(baseline)
}

/// RR of one corruption (a fraction): `Σ_l mIoU_l / (L · clean)` over the L levels scored.
pub fn resilience_rate(miou: &[f64], clean: f64) -> f64 {
    miou.iter().sum::<f64>() / (miou.len() as f64 * clean)
}

/// Scores a model from its clean mIoU and its per-level mIoUs (`%`, light/moderate/heavy) of
/// some corruptions; mCE and mRR need all eight, as Robo3D's means run over N = 8.
pub fn score(baseline: &Baseline, clean: f64, per: &[(Corruption, [f64; 3])]) -> RobustnessScore {
    let per: Vec<CorruptionScore> = per
        .iter()
        .map(|&(corruption, miou)| CorruptionScore {
            corruption,
            miou,
            // Robo3D publishes level averages; three levels at the average have its sums.
            ce: corruption_error(&miou, &[baseline.mean[corruption.index()]; 3]),
            rr: resilience_rate(&miou, clean),
        })
        .collect();
    let complete = Corruption::ALL.iter().all(|c| per.iter().any(|s| s.corruption == *c)) && per.len() == 8;
    let mean = |f: fn(&CorruptionScore) -> f64| complete.then(|| per.iter().map(f).sum::<f64>() / 8.0);
    RobustnessScore { clean, mce: mean(|s| s.ce), mrr: mean(|s| s.rr), per }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Robo3D publishes level averages only; three equal levels have the same sums.
    fn flat(row: &[f64; 8]) -> Vec<(Corruption, [f64; 3])> {
        Corruption::ALL.iter().zip(row).map(|(&c, &m)| (c, [m; 3])).collect()
    }

    #[test]
    fn frnets_published_rows_give_robo3ds_mce_and_mrr() {
        let base = Baseline::minkunet18(Robo3dSet::Semantickitti);
        let (clean, row) = FRNET_KITTI_C;
        let s = score(&base, clean, &flat(&row));
        assert!((s.mce.unwrap() * 100.0 - 96.80).abs() < 0.005, "{:?}", s.mce);
        assert!((s.mrr.unwrap() * 100.0 - 80.04).abs() < 0.005, "{:?}", s.mrr);
        let base = Baseline::minkunet18(Robo3dSet::Nuscenes);
        let (clean, row) = FRNET_NUSCENES_C;
        let s = score(&base, clean, &flat(&row));
        // Robo3D's README rounds 98.624 to 98.63; recomputed it is 98.62.
        assert!((s.mce.unwrap() * 100.0 - 98.62).abs() < 0.005, "{:?}", s.mce);
        assert!((s.mrr.unwrap() * 100.0 - 77.48).abs() < 0.005, "{:?}", s.mrr);
    }

    #[test]
    fn the_baseline_scores_itself_at_100_and_its_levels_average_to_its_means() {
        let base = Baseline::minkunet18(Robo3dSet::Semantickitti);
        let levels = base.levels.unwrap();
        for (i, l) in levels.iter().enumerate() {
            assert!((l.iter().sum::<f64>() / 3.0 - base.mean[i]).abs() < 0.01, "row {i}: {l:?}");
        }
        let per: Vec<_> = Corruption::ALL.iter().zip(levels).map(|(&c, l)| (c, l)).collect();
        let s = score(&base, base.clean, &per);
        assert!((s.mce.unwrap() - 1.0).abs() < 1e-3, "{:?}", s.mce);
        // Robo3D's table gives the baseline mRR 81.90.
        assert!((s.mrr.unwrap() * 100.0 - 81.90).abs() < 0.01, "{:?}", s.mrr);
        assert_eq!(base.level(Corruption::CrossSensor, Level::Heavy), Some(28.53));
        // Fewer than eight corruptions: per-corruption scores, no means.
        let part = score(&base, 60.0, &per[..3]);
        assert_eq!((part.per.len(), part.mce, part.mrr), (3, None, None));
    }

    #[test]
    fn ce_and_rr_against_any_baseline_over_the_levels_scored() {
        // One level: (100 − 40) / (100 − 50); RR 40 / 50.
        assert!((corruption_error(&[40.0], &[50.0]) - 1.2).abs() < 1e-12);
        assert!((resilience_rate(&[40.0], 50.0) - 0.8).abs() < 1e-12);
        // A model against itself is 1 whatever its levels.
        assert!((corruption_error(&[30.0, 20.0, 10.0], &[30.0, 20.0, 10.0]) - 1.0).abs() < 1e-12);
        assert!((resilience_rate(&[30.0, 20.0, 10.0], 40.0) - 0.5).abs() < 1e-12);
    }
}
