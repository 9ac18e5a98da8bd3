//! Segmentation metrics: a confusion matrix and the two mean-IoU conventions that papers'
//! numbers come from (datasets.md §1.3 semantic-kitti-api, §1.4 mmdet3d `SegMetric`).
//!
//! Labels are training ids (classes `0..C`, ignore = `C`, as [`crate::data::LabelMap`]).
//! - A point whose ground truth is not a real class (the ignore id, or anything ≥ C) never
//!   counts, in either convention.
//! - A prediction outside `0..C` (FRNet's 20-logit head can output the ignore id 19) goes to an
//!   extra column: a false negative of its ground-truth class and a false positive of no class.
//!   SK-API does the same (a prediction mapped to its ignore class 0 is a FN, §1.3); mmdet3d
//!   aliases it into the next row's column 0 (§1.4 quirk), which a clean evaluator does not copy.
//!
//! The two means differ only in classes with no ground truth and no prediction:
//! SK-API gives them IoU 0 and keeps them in the mean over all C classes; mmdet3d's `nanmean`
//! leaves them out. Both are in [`SegReport`], named as such.

use serde::{Deserialize, Serialize};

/// A metrics input that cannot be used; one line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MetricsError {
    /// Ground truth and prediction of one scan differ in length.
    #[error("{gt} ground-truth labels but {pred} predictions")]
    LengthMismatch { gt: usize, pred: usize },
    /// Two matrices over different class counts.
    #[error("cannot merge a {other}-class confusion matrix into a {this}-class one")]
    ClassCountMismatch { this: usize, other: usize },
    /// A deserialised matrix whose counts do not fit its class count.
    #[error("a {num_classes}-class confusion matrix holds {expected} counts (C x (C+1)), got {got}")]
    BadShape { num_classes: usize, expected: usize, got: usize },
}

/// Confusion matrix over `num_classes` real classes (training ids `0..C`); rows = ground truth,
/// columns = prediction, plus an extra last column for predictions outside `0..C` (counted as
/// false negatives of their row). Points whose ground truth is not a real class never count.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "MatrixData")]
pub struct ConfusionMatrix {
    num_classes: usize,
    /// Row-major, C rows × (C + 1) columns.
    counts: Vec<u64>,
}

/// The serialised form, checked by `TryFrom` so a loaded matrix always has its shape.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MatrixData {
    num_classes: usize,
    counts: Vec<u64>,
}

impl TryFrom<MatrixData> for ConfusionMatrix {
    type Error = MetricsError;

    fn try_from(d: MatrixData) -> Result<Self, MetricsError> {
        let expected = d.num_classes * (d.num_classes + 1);
        if d.counts.len() != expected {
            return Err(MetricsError::BadShape { num_classes: d.num_classes, expected, got: d.counts.len() });
        }
        Ok(Self { num_classes: d.num_classes, counts: d.counts })
    }
}

impl ConfusionMatrix {
    /// An all-zero matrix over `num_classes` real classes.
    pub fn new(num_classes: usize) -> Self {
        Self { num_classes, counts: vec![0; num_classes * (num_classes + 1)] }
    }

    /// Number of real classes C.
    pub fn num_classes(&self) -> usize {
        self.num_classes
    }

    fn cols(&self) -> usize {
        self.num_classes + 1
    }

    /// Counts one scan: `gt[i]` against `pred[i]`. Ground truth ≥ C (ignore) is skipped; a
    /// prediction ≥ C goes to the extra column. Different lengths are an error and count nothing.
    pub fn update(&mut self, gt: &[u32], pred: &[u32]) -> Result<(), MetricsError> {
        if gt.len() != pred.len() {
            return Err(MetricsError::LengthMismatch { gt: gt.len(), pred: pred.len() });
        }
        let (c, cols) = (self.num_classes, self.cols());
        for (&g, &p) in gt.iter().zip(pred) {
            let g = g as usize;
            if g < c {
                self.counts[g * cols + (p as usize).min(c)] += 1;
            }
        }
        Ok(())
    }

    /// Adds another matrix's counts (e.g. one scan's, from a parallel loop).
    pub fn merge(&mut self, other: &ConfusionMatrix) -> Result<(), MetricsError> {
        if other.num_classes != self.num_classes {
            return Err(MetricsError::ClassCountMismatch {
                this: self.num_classes,
                other: other.num_classes,
            });
        }
        self.counts.iter_mut().zip(&other.counts).for_each(|(a, b)| *a += b);
        Ok(())
    }

    /// Points with ground truth `gt` predicted as `pred`; `pred ≥ C` reads the extra column.
    /// `gt ≥ C` is 0 (such points are never counted).
    pub fn get(&self, gt: usize, pred: usize) -> u64 {
        if gt >= self.num_classes {
            return 0;
        }
        self.counts[gt * self.cols() + pred.min(self.num_classes)]
    }

    /// Row `gt`: C + 1 counts, the last for predictions outside the classes.
    pub fn row(&self, gt: usize) -> &[u64] {
        let cols = self.cols();
        self.counts.get(gt * cols..(gt + 1) * cols).unwrap_or(&[])
    }

    /// All rows (for JSON): C rows of C + 1 counts.
    pub fn rows(&self) -> Vec<Vec<u64>> {
        (0..self.num_classes).map(|g| self.row(g).to_vec()).collect()
    }

    /// Counted points (ground truth a real class).
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// Scores per class and the means of both conventions. `class_names[i]` names class `i`;
    /// classes past its end are called `class <i>`.
    pub fn report(&self, class_names: &[&str]) -> SegReport {
        let c = self.num_classes;
        let classes: Vec<ClassScore> = (0..c)
            .map(|i| {
                let tp = self.get(i, i);
                let gt_points: u64 = self.row(i).iter().sum();
                let pred_points: u64 = (0..c).map(|g| self.get(g, i)).sum();
                let union = gt_points + pred_points - tp;
                ClassScore {
                    name: class_names.get(i).map_or_else(|| format!("class {i}"), |n| n.to_string()),
                    iou: ratio(tp, union),
                    acc: ratio(tp, gt_points),
                    gt_points,
                    pred_points,
                }
            })
            .collect();
        let points = self.total();
        let correct: u64 = (0..c).map(|i| self.get(i, i)).sum();
        let pred_outside: u64 = (0..c).map(|g| self.get(g, c)).sum();
        let ious: Vec<Option<f64>> = classes.iter().map(|s| s.iou).collect();
        let accs: Vec<Option<f64>> = classes.iter().map(|s| s.acc).collect();
        SegReport {
            miou_sk_api: mean_all(&ious),
            macc_sk_api: mean_all(&accs),
            miou_present: mean_present(&ious),
            macc_present: mean_present(&accs),
            classes_present: ious.iter().flatten().count(),
            classes_in_gt: accs.iter().flatten().count(),
            overall_acc: ratio(correct, points).unwrap_or(0.0),
            acc_sk_api: ratio(correct, points - pred_outside).unwrap_or(0.0),
            points,
            pred_outside,
            classes,
        }
    }
}

/// `a / b`, `None` for 0/0.
fn ratio(a: u64, b: u64) -> Option<f64> {
    (b > 0).then(|| a as f64 / b as f64)
}

/// SK-API: 0/0 counts as 0 and every class is in the mean (0 for no classes).
fn mean_all(v: &[Option<f64>]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.iter().map(|x| x.unwrap_or(0.0)).sum::<f64>() / v.len() as f64
}

/// mmdet3d `nanmean`: the mean over defined values; 0 (not NaN) when none is defined.
fn mean_present(v: &[Option<f64>]) -> f64 {
    let defined: Vec<f64> = v.iter().flatten().copied().collect();
    if defined.is_empty() {
        return 0.0;
    }
    defined.iter().sum::<f64>() / defined.len() as f64
}

/// One class's scores; `None` where the ratio is 0/0.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassScore {
    pub name: String,
    /// TP / (TP + FP + FN); `None` when the class is in neither ground truth nor prediction.
    pub iou: Option<f64>,
    /// TP / (TP + FN) (recall); `None` when the class is not in the ground truth.
    pub acc: Option<f64>,
    /// Points of this class in the ground truth (TP + FN, FN including predictions of ignore).
    pub gt_points: u64,
    /// Points predicted as this class whose ground truth is a real class (TP + FP).
    pub pred_points: u64,
}

/// Per-class scores and the means of both conventions (fractions in 0..1, never NaN).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegReport {
    pub classes: Vec<ClassScore>,
    /// semantic-kitti-api: IoU_c = TP/(TP+FP+FN) with 0/0 → 0, mean over ALL C classes (a class
    /// absent from ground truth and prediction counts as 0). datasets.md §1.3 step 5; SK-API's
    /// `+1e-15` in the denominator changes values by ≤ 1e-15 and is left out.
    pub miou_sk_api: f64,
    /// Mean per-class accuracy TP/(TP+FN) with 0/0 → 0 over all C classes. SK-API itself prints
    /// no per-class accuracy; this is mAcc in SK-API's convention (absent classes count 0).
    pub macc_sk_api: f64,
    /// mmdet3d `SegMetric`: `nanmean` of IoU over the classes with a defined IoU (present in
    /// ground truth or prediction). datasets.md §1.4.
    pub miou_present: f64,
    /// mmdet3d `acc_cls`: `nanmean` of TP/(TP+FN) over the classes present in the ground truth.
    pub macc_present: f64,
    /// Classes in the mean of `miou_present`.
    pub classes_present: usize,
    /// Classes in the mean of `macc_present`.
    pub classes_in_gt: usize,
    /// mmdet3d `acc`: correct / points; a prediction outside the classes counts as wrong.
    pub overall_acc: f64,
    /// SK-API `acc` (§1.3 step 6): correct / (points predicted as a real class). Points predicted
    /// as ignore are left out of the denominator, so this is ≥ `overall_acc`.
    pub acc_sk_api: f64,
    /// Counted points: ground truth a real class.
    pub points: u64,
    /// Of those, points predicted outside the classes (the ignore id).
    pub pred_outside: u64,
}

impl SegReport {
    /// A text table: one row per class (name, IoU %, Acc %, gt and predicted points; `-` where
    /// undefined), then the summary lines, each saying which mean it is.
    pub fn to_table(&self) -> String {
        use std::fmt::Write;
        let c = self.classes.len();
        let width = self.classes.iter().map(|s| s.name.len()).max().unwrap_or(0).max(5);
        let pct = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |x| format!("{:.2}", 100.0 * x));
        let mut t = String::new();
        let _ = writeln!(
            t,
            "{:<width$}  {:>7}  {:>7}  {:>12}  {:>12}",
            "class", "IoU %", "Acc %", "gt points", "pred points"
        );
        for s in &self.classes {
            let _ = writeln!(
                t,
                "{:<width$}  {:>7}  {:>7}  {:>12}  {:>12}",
                s.name,
                pct(s.iou),
                pct(s.acc),
                s.gt_points,
                s.pred_points
            );
        }
        let lines = [
            (format!("mIoU (SK-API, all {c} classes)"), self.miou_sk_api),
            (format!("mIoU (present classes, mmdet3d, {} of {c})", self.classes_present), self.miou_present),
            (format!("mAcc (SK-API convention, all {c} classes)"), self.macc_sk_api),
            (format!("mAcc (classes in gt, mmdet3d, {} of {c})", self.classes_in_gt), self.macc_present),
            ("acc (overall, mmdet3d: correct / points)".to_string(), self.overall_acc),
            ("acc (SK-API: ignore predictions left out)".to_string(), self.acc_sk_api),
        ];
        let lw = lines.iter().map(|(l, _)| l.len()).max().unwrap_or(0) + 1;
        for (label, v) in lines {
            let _ = writeln!(t, "{:<lw$} {:>6.2} %", format!("{label}:"), 100.0 * v);
        }
        let _ =
            writeln!(t, "points: {} scored, {} of them predicted as ignore", self.points, self.pred_outside);
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-6
    }

    /// datasets.md §1.3 test vector (a): n = 2, ignore = [] on 7×7 grids, gt = 1 on [2:4, 2:4],
    /// pred = 1 on [3:5, 3:5] (np_ioueval.py's self-test). With no ignored class, SK-API ids
    /// and ours coincide and C = 2.
    #[test]
    fn sk_api_test_vector_a() {
        let grid = |lo: usize, hi: usize| -> Vec<u32> {
            (0..49).map(|i| u32::from((lo..hi).contains(&(i / 7)) && (lo..hi).contains(&(i % 7)))).collect()
        };
        let mut m = ConfusionMatrix::new(2);
        m.update(&grid(2, 4), &grid(3, 5)).unwrap();
        let r = m.report(&["zero", "one"]);
        assert!(close(r.classes[0].iou.unwrap(), 0.875), "{r:?}");
        assert!(close(r.classes[1].iou.unwrap(), 0.142857), "{r:?}");
        assert!(close(r.miou_sk_api, 0.508929) && close(r.miou_present, 0.508929), "{r:?}");
        assert!(close(r.acc_sk_api, 0.877551) && close(r.overall_acc, 0.877551), "{r:?}");
        assert_eq!((r.points, m.get(0, 0), m.get(1, 1), m.get(0, 1), m.get(1, 0)), (49, 42, 1, 3, 3));
    }

    /// datasets.md §1.3 test vector (b): n = 3, ignore = [0], gt = [0,1,1,2,2,0],
    /// pred = [1,1,0,2,1,2]. SK-API's ignored class 0 is its id 0 and classes are 1..=2; ours
    /// puts classes first and ignore last: ours = sk − 1, sk 0 → ignore = 2 (C = 2), exactly
    /// `LabelMap::from_sk_api`. So gt = [2,0,0,1,1,2], pred = [0,0,2,1,0,1].
    #[test]
    fn sk_api_test_vector_b() {
        let sk = |v: &[u32]| -> Vec<u32> { v.iter().map(|&s| if s == 0 { 2 } else { s - 1 }).collect() };
        let (gt, pred) = (sk(&[0, 1, 1, 2, 2, 0]), sk(&[1, 1, 0, 2, 1, 2]));
        assert_eq!(
            (gt.as_slice(), pred.as_slice()),
            ([2, 0, 0, 1, 1, 2].as_slice(), [0, 0, 2, 1, 0, 1].as_slice())
        );
        let mut m = ConfusionMatrix::new(2);
        m.update(&gt, &pred).unwrap();
        let r = m.report(&[]);
        assert!(close(r.classes[0].iou.unwrap(), 1.0 / 3.0), "{r:?}");
        assert!(close(r.classes[1].iou.unwrap(), 0.5), "{r:?}");
        assert!(close(r.miou_sk_api, 0.416667) && close(r.miou_present, 0.416667), "{r:?}");
        // SK-API's acc leaves the point predicted ignore (sk 0) out of its denominator: 2 / 3.
        assert!(close(r.acc_sk_api, 2.0 / 3.0), "{r:?}");
        // mmdet3d-style overall accuracy counts it as wrong: 2 / 4.
        assert!(close(r.overall_acc, 0.5), "{r:?}");
        assert_eq!((r.points, r.pred_outside, m.get(0, 2)), (4, 1, 1));
        assert_eq!(r.classes[0].name, "class 0");
    }

    /// Absent classes: SK-API counts them as 0, mmdet3d leaves them out; a gt-ignore point never
    /// counts; a class only predicted has IoU 0 in both and no accuracy.
    #[test]
    fn absent_and_prediction_only_classes() {
        // C = 4, ignore = 4. Class 3 is absent everywhere; class 2 is only predicted.
        let gt = [0, 0, 1, 1, 4, 4];
        let pred = [0, 2, 1, 4, 3, 0];
        let mut m = ConfusionMatrix::new(4);
        m.update(&gt, &pred).unwrap();
        let r = m.report(&["a", "b", "c", "d"]);
        // class 0: tp 1, fn 1 (pred 2) → 1/2; class 1: tp 1, fn 1 (pred ignore) → 1/2;
        // class 2: fp 1 → 0; class 3: nothing (the gt-ignore point predicted 3 does not count).
        let ious: Vec<_> = r.classes.iter().map(|s| s.iou).collect();
        assert_eq!(ious, [Some(0.5), Some(0.5), Some(0.0), None]);
        let accs: Vec<_> = r.classes.iter().map(|s| s.acc).collect();
        assert_eq!(accs, [Some(0.5), Some(0.5), None, None]);
        assert!(close(r.miou_sk_api, 1.0 / 4.0) && close(r.miou_present, 1.0 / 3.0), "{r:?}");
        assert!(close(r.macc_sk_api, 1.0 / 4.0) && close(r.macc_present, 0.5), "{r:?}");
        assert_eq!((r.classes_present, r.classes_in_gt, r.points, r.pred_outside), (3, 2, 4, 1));
        assert!(close(r.overall_acc, 0.5) && close(r.acc_sk_api, 2.0 / 3.0), "{r:?}");
        assert_eq!(m.get(1, 4), 1);
        assert_eq!(m.get(1, 99), 1, "any id ≥ C reads the extra column");
        assert_eq!(m.get(4, 0), 0);
        let table = r.to_table();
        assert!(table.contains("mIoU (SK-API, all 4 classes):"), "{table}");
        assert!(table.contains("mIoU (present classes, mmdet3d, 3 of 4):"), "{table}");
        assert!(table.lines().any(|l| l.starts_with('d') && l.contains(" - ")), "{table}");
    }

    #[test]
    fn errors_and_merge() {
        let mut m = ConfusionMatrix::new(3);
        let e = m.update(&[0, 1], &[0]).unwrap_err();
        assert_eq!(e.to_string(), "2 ground-truth labels but 1 predictions");
        assert_eq!(m.total(), 0, "a failed update counts nothing");
        m.update(&[0, 1, 2], &[0, 1, 3]).unwrap();
        let mut sum = ConfusionMatrix::new(3);
        sum.merge(&m).unwrap();
        sum.merge(&m).unwrap();
        assert_eq!((sum.get(2, 3), sum.total()), (2, 6));
        let e = sum.merge(&ConfusionMatrix::new(2)).unwrap_err().to_string();
        assert!(e.contains("2-class") && e.contains("3-class"), "{e}");
        assert_eq!(sum.rows(), vec![vec![2, 0, 0, 0], vec![0, 2, 0, 0], vec![0, 0, 0, 2]]);
        // Empty matrix: every figure is 0, never NaN.
        let r = ConfusionMatrix::new(3).report(&[]);
        assert_eq!((r.miou_sk_api, r.miou_present, r.overall_acc, r.acc_sk_api), (0.0, 0.0, 0.0, 0.0));
    }

    #[test]
    fn serde_roundtrip_checks_shape() {
        let mut m = ConfusionMatrix::new(2);
        m.update(&[0, 1, 1], &[1, 1, 2]).unwrap();
        let json = serde_json::to_string(&m).unwrap();
        assert_eq!(serde_json::from_str::<ConfusionMatrix>(&json).unwrap(), m);
        let e = serde_json::from_str::<ConfusionMatrix>(r#"{"num_classes":2,"counts":[1,2,3]}"#).unwrap_err();
        assert!(e.to_string().contains("holds 6 counts (C x (C+1)), got 3"), "{e}");
    }

    /// Property: on random labels, the matrix agrees with per-class counting done plainly, and
    /// with mmdet3d's `bincount` construction when no prediction is outside the classes.
    #[test]
    fn random_labels_match_a_naive_count() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for case in 0..50 {
            let c = rng.random_range(1..6usize);
            let n = rng.random_range(0..200usize);
            let outside = case % 2 == 0;
            let gt: Vec<u32> = (0..n).map(|_| rng.random_range(0..=c as u32)).collect();
            let top = if outside { c as u32 } else { c as u32 - 1 };
            let pred: Vec<u32> = (0..n).map(|_| rng.random_range(0..=top)).collect();
            let mut m = ConfusionMatrix::new(c);
            m.update(&gt, &pred).unwrap();
            let r = m.report(&[]);
            let valid: Vec<(u32, u32)> =
                gt.iter().zip(&pred).filter(|(g, _)| (**g as usize) < c).map(|(g, p)| (*g, *p)).collect();
            assert_eq!(r.points as usize, valid.len());
            let (mut sum_all, mut sum_present, mut present) = (0.0, 0.0, 0);
            for k in 0..c as u32 {
                let tp = valid.iter().filter(|&&(g, p)| g == k && p == k).count();
                let fp = valid.iter().filter(|&&(g, p)| g != k && p == k).count();
                let fn_ = valid.iter().filter(|&&(g, p)| g == k && p != k).count();
                let iou = r.classes[k as usize].iou;
                if tp + fp + fn_ == 0 {
                    assert_eq!(iou, None);
                } else {
                    let want = tp as f64 / (tp + fp + fn_) as f64;
                    assert!(close(iou.unwrap(), want), "case {case} class {k}");
                    sum_all += want;
                    sum_present += want;
                    present += 1;
                }
            }
            assert!(close(r.miou_sk_api, sum_all / c as f64), "case {case}");
            if present > 0 {
                assert!(close(r.miou_present, sum_present / present as f64), "case {case}");
            }
            if !outside {
                // mmdet3d: hist = bincount(C * gt + pred), rows = gt.
                let mut hist = vec![0u64; c * c];
                for &(g, p) in &valid {
                    hist[c * g as usize + p as usize] += 1;
                }
                for g in 0..c {
                    assert_eq!(&m.row(g)[..c], &hist[g * c..(g + 1) * c]);
                }
            }
        }
    }
}
