//! A step's `plans` rebuild the scans it trained on: the labeled and unlabeled scans from their
//! files through the run's replay pipelines, the mixes from the two scans and the logged plan.

use std::collections::BTreeMap;

use frnet::train::{labeled_scans, ScanFiles, ScanPlan, StepPlans, TrainStep};
use mixing::{Mixer, Pipeline, Scan};

use super::tests::run_cfg;

fn load(kind: frnet::data::DatasetKind, f: &ScanFiles) -> Scan {
    let mut scan = frnet::data::load_scan(kind, &f.points, f.labels.as_deref()).unwrap();
    if let Some(sem) = scan.semantic.as_mut() {
        *sem = kind.label_map().to_train_slice(sem);
    }
    if f.labels.is_none() {
        scan.instance = None;
    }
    scan
}

/// Through JSON, as `events.jsonl` holds it.
fn logged<T: serde::Serialize + serde::de::DeserializeOwned>(v: &T) -> T {
    serde_json::from_str(&serde_json::to_string(v).unwrap()).unwrap()
}

fn replayed(replay: &BTreeMap<&str, Pipeline>, kind: frnet::data::DatasetKind, r: &ScanPlan) -> Scan {
    let r = logged(r);
    let others: Vec<Scan> = r.others.iter().map(|f| load(kind, f)).collect();
    replay[r.pipeline.as_str()].apply(&r.plan, &load(kind, &r.input), &others).unwrap()
}

fn mix<M: Mixer>(m: &M, plan: &serde_json::Value, a: &Scan, b: &Scan) -> Scan {
    m.apply(&serde_json::from_value(plan.clone()).unwrap(), a, b).unwrap()
}

#[test]
fn a_steps_plans_rebuild_the_scans_it_trained_on() {
    use frnet::train::BudgetAt;
    let runs =
        [("laser_mix", BudgetAt::Input), ("frustum_mix", BudgetAt::Input), ("polar_mix", BudgetAt::Input)];
    // The output budget (after the pipelines) replays too, on both roles.
    for (mixer, at) in runs.into_iter().chain([("frustum_mix", BudgetAt::Output)]) {
        let dir = tempfile::tempdir().unwrap();
        // The authors' training pipeline on the labeled scans, so that their records hold
        // FrustumMix and InstanceCopy partners.
        let mut cfg = run_cfg(dir.path(), mixer, "");
        cfg.augment.train = "authors-train".into();
        cfg.dataset.max_points_at = at;
        let kind = cfg.kind().unwrap();
        let mut mt = super::protocol_tests::step_of(&cfg, true);
        let replay: BTreeMap<&str, Pipeline> =
            mt.replay_pipelines().into_iter().map(|(role, c)| (role, Pipeline::new(c).unwrap())).collect();
        let k = 1;
        let (lab, lab_rec) = labeled_scans(&mt.labeled, &mt.pipeline, &mt.lp, mt.budget, k).unwrap();
        let super::step::Unlabeled { scans: unl, plans: unl_rec, .. } = mt.unlabeled_built(k).unwrap();
        for (scan, r) in lab.iter().zip(&lab_rec).chain(unl.iter().zip(&unl_rec)) {
            assert_eq!(&replayed(&replay, kind, r), scan, "{mixer}: {}", r.input.points.display());
            if at == BudgetAt::Output {
                assert_eq!(
                    scan.len(),
                    cfg.dataset.max_points.unwrap(),
                    "{mixer}: the output budget is exact"
                );
            }
        }
        assert!(unl_rec.iter().all(|r| r.input.labels.is_none()), "the view runs on points alone");

        // Any pseudo-labels: the mixes replay from the two scans the step mixed.
        let classes = mt.model_cfg.num_classes as u32;
        let pseudo: Vec<Scan> = unl
            .iter()
            .map(|s| Scan { semantic: Some((0..s.len() as u32).map(|i| i % classes).collect()), ..s.clone() })
            .collect();
        let (mixed, records) = mt.mixed_scans(k, &lab, &pseudo).unwrap();
        assert_eq!(records.len(), pseudo.len());
        for (i, r) in records.iter().enumerate() {
            let r = logged(r);
            assert_eq!(r.op, mixer);
            let (a, b) = (Scan { instance: None, ..lab[r.labeled].clone() }, &pseudo[r.unlabeled]);
            let both = |m1: Scan, m2: Scan| assert!(m1 == mixed[2 * i] && m2 == mixed[2 * i + 1], "{mixer}");
            match mixer {
                "laser_mix" => {
                    both(mix(&mt.mixers.laser, &r.plan, &a, b), mix(&mt.mixers.laser, &r.plan, b, &a))
                }
                "frustum_mix" => {
                    both(mix(&mt.mixers.frustum, &r.plan, &a, b), mix(&mt.mixers.frustum, &r.plan, b, &a))
                }
                _ => both(mix(&mt.mixers.polar, &r.plan, &a, b), mix(&mt.mixers.polar, &r.plan, b, &a)),
            }
        }

        // The step logs exactly these records (its mixes: its own pseudo-labels' plans).
        let stats = mt.train_step(k, 1e-3).unwrap();
        let StepPlans { labeled, unlabeled, mixed } = stats.plans.unwrap();
        assert_eq!((labeled, unlabeled), (lab_rec, unl_rec), "{mixer}");
        assert_eq!(mixed.len(), pseudo.len(), "{mixer}");
    }
}
