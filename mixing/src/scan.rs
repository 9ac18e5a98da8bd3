//! The one point-cloud type every crate shares.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// One LiDAR sweep: points with their optional per-point labels.
///
/// Per-point arrays are parallel to `xyzi`: entry `i` of `semantic`, `instance` and row `i` of
/// `extra` belong to point `i`. Every operation that reorders or selects points does so on all
/// of them together ([`Scan::select`], [`Scan::append`]), so labels always travel with points.
///
/// Label space is the loader's choice and is documented where a scan is made: dataset loaders
/// return raw ids (SemanticKITTI's 0..259); `frnet::data::LabelMap` maps them to training ids.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Scan {
    /// x, y, z in metres (sensor frame) and intensity / remission, one row per point.
    pub xyzi: Vec<[f32; 4]>,
    /// Names of extra per-point channels (e.g. `ring` for nuScenes), possibly empty.
    pub extra_names: Vec<String>,
    /// Extra channels, row-major: `extra[i * extra_names.len() + c]`.
    pub extra: Vec<f32>,
    /// Per-point semantic class id.
    pub semantic: Option<Vec<u32>>,
    /// Per-point instance id (0 = no instance, as in SemanticKITTI).
    pub instance: Option<Vec<u32>>,
    /// Per-point "made by an augmentation" flag (RangeInterpolation fills, pasted instances);
    /// `None` means every point is original. A trainer drops the predictions of created points
    /// at evaluation, as the authors slice the logits back to the original point count.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub created: Option<Vec<bool>>,
}

impl Scan {
    /// A scan of bare points without labels or extra channels.
    pub fn from_xyzi(xyzi: Vec<[f32; 4]>) -> Self {
        Self { xyzi, ..Default::default() }
    }

    /// Attaches semantic labels (and optionally instance ids), checking their lengths.
    pub fn with_labels(mut self, semantic: Vec<u32>, instance: Option<Vec<u32>>) -> Result<Self> {
        self.semantic = Some(semantic);
        self.instance = instance;
        self.check_lengths()?;
        Ok(self)
    }

    pub fn len(&self) -> usize {
        self.xyzi.len()
    }

    pub fn is_empty(&self) -> bool {
        self.xyzi.is_empty()
    }

    /// Number of extra channels per point.
    pub fn extra_dim(&self) -> usize {
        self.extra_names.len()
    }

    /// Euclidean distance of point `i` from the sensor.
    pub fn range(&self, i: usize) -> f32 {
        let [x, y, z, _] = self.xyzi[i];
        (x * x + y * y + z * z).sqrt()
    }

    /// The extra channels of point `i`.
    pub fn extra_row(&self, i: usize) -> &[f32] {
        let d = self.extra_dim();
        &self.extra[i * d..(i + 1) * d]
    }

    /// Checks that every per-point array has one entry per point.
    pub fn check_lengths(&self) -> Result<()> {
        let n = self.len();
        let d = self.extra_dim();
        if self.extra.len() != n * d {
            return Err(Error::LengthMismatch {
                what: "extra channels",
                got: self.extra.len(),
                points: n * d,
            });
        }
        if let Some(s) = &self.semantic {
            if s.len() != n {
                return Err(Error::LengthMismatch { what: "semantic labels", got: s.len(), points: n });
            }
        }
        if let Some(s) = &self.instance {
            if s.len() != n {
                return Err(Error::LengthMismatch { what: "instance ids", got: s.len(), points: n });
            }
        }
        if let Some(s) = &self.created {
            if s.len() != n {
                return Err(Error::LengthMismatch { what: "created flags", got: s.len(), points: n });
            }
        }
        Ok(())
    }

    /// Checks lengths and that every coordinate, intensity and extra value is finite.
    ///
    /// Loaders reject scans with NaN/Inf rather than dropping points: a prediction file must
    /// hold one label per input point, so silently removing points would misalign it.
    pub fn validate(&self) -> Result<()> {
        self.check_lengths()?;
        const NAMES: [&str; 4] = ["x", "y", "z", "intensity"];
        for (index, p) in self.xyzi.iter().enumerate() {
            for (c, &value) in p.iter().enumerate() {
                if !value.is_finite() {
                    return Err(Error::NonFinite { index, channel: NAMES[c].to_string(), value });
                }
            }
        }
        let d = self.extra_dim().max(1);
        if let Some(k) = self.extra.iter().position(|v| !v.is_finite()) {
            let channel = self.extra_names.get(k % d).cloned().unwrap_or_else(|| "extra".into());
            return Err(Error::NonFinite { index: k / d, channel, value: self.extra[k] });
        }
        Ok(())
    }

    /// A new scan holding the points at `indices`, in that order, with all their attributes.
    ///
    /// # Panics
    /// If an index is out of bounds (indices are produced by this crate's own operations).
    pub fn select(&self, indices: &[usize]) -> Scan {
        let d = self.extra_dim();
        let mut extra = Vec::with_capacity(indices.len() * d);
        for &i in indices {
            extra.extend_from_slice(&self.extra[i * d..(i + 1) * d]);
        }
        Scan {
            xyzi: indices.iter().map(|&i| self.xyzi[i]).collect(),
            extra_names: self.extra_names.clone(),
            extra,
            semantic: self.semantic.as_ref().map(|s| indices.iter().map(|&i| s[i]).collect()),
            instance: self.instance.as_ref().map(|s| indices.iter().map(|&i| s[i]).collect()),
            created: self.created.as_ref().map(|s| indices.iter().map(|&i| s[i]).collect()),
        }
    }

    /// Whether point `i` was made by an augmentation rather than measured.
    pub fn is_created(&self, i: usize) -> bool {
        self.created.as_ref().is_some_and(|c| c[i])
    }

    /// Number of points made by augmentations.
    pub fn created_count(&self) -> usize {
        self.created.as_ref().map_or(0, |c| c.iter().filter(|&&b| b).count())
    }

    /// Indices of the measured (not created) points, in order: the points whose predictions
    /// count at evaluation.
    pub fn original_indices(&self) -> Vec<usize> {
        (0..self.len()).filter(|&i| !self.is_created(i)).collect()
    }

    /// Marks every point of this scan as created (for points pasted into another scan).
    pub fn mark_created(mut self) -> Self {
        self.created = Some(vec![true; self.len()]);
        self
    }

    /// Checks that the scan can enter an augmentation: non-empty, with consistent arrays.
    pub fn check_input(&self, what: &'static str) -> Result<()> {
        if self.is_empty() {
            return Err(Error::Empty { what });
        }
        self.check_lengths()
    }

    /// Checks that two scans can be mixed: both non-empty and consistent, with the same extra
    /// channels and the same label arrays (a labelled scan mixed with an unlabelled one would
    /// give points without labels).
    pub fn check_pair(a: &Scan, b: &Scan) -> Result<()> {
        a.check_input("scan A")?;
        b.check_input("scan B")?;
        if a.extra_names != b.extra_names {
            return Err(Error::Invalid {
                key: "extra_names",
                value: format!("{:?} vs {:?}", a.extra_names, b.extra_names),
                reason: "scans with different extra channels cannot be mixed",
            });
        }
        let has = |s: &Scan| (s.semantic.is_some(), s.instance.is_some());
        if has(a) != has(b) {
            return Err(Error::Invalid {
                key: "labels",
                value: format!("semantic/instance {:?} vs {:?}", has(a), has(b)),
                reason: "both scans must carry the same label arrays",
            });
        }
        Ok(())
    }

    /// Appends `other`'s points after this scan's points.
    ///
    /// Both scans must have the same extra channels. A label array present on only one side is
    /// filled with 0 (SemanticKITTI's "unlabeled" / "no instance") for the other side's points;
    /// points without created flags count as original.
    pub fn append(&mut self, other: &Scan) -> Result<()> {
        if self.extra_names != other.extra_names {
            return Err(Error::Invalid {
                key: "extra_names",
                value: format!("{:?} vs {:?}", self.extra_names, other.extra_names),
                reason: "scans with different extra channels cannot be joined",
            });
        }
        let (n, m) = (self.len(), other.len());
        fn join(a: &mut Option<Vec<u32>>, b: &Option<Vec<u32>>, n: usize, m: usize) {
            match (a.as_mut(), b) {
                (None, None) => {}
                (Some(a), Some(b)) => a.extend_from_slice(b),
                (Some(a), None) => a.extend(std::iter::repeat_n(0, m)),
                (None, Some(b)) => {
                    let mut v = vec![0; n];
                    v.extend_from_slice(b);
                    *a = Some(v);
                }
            }
        }
        join(&mut self.semantic, &other.semantic, n, m);
        join(&mut self.instance, &other.instance, n, m);
        match (self.created.as_mut(), &other.created) {
            (None, None) => {}
            (Some(a), Some(b)) => a.extend_from_slice(b),
            (Some(a), None) => a.extend(std::iter::repeat_n(false, m)),
            (None, Some(b)) => {
                let mut v = vec![false; n];
                v.extend_from_slice(b);
                self.created = Some(v);
            }
        }
        self.xyzi.extend_from_slice(&other.xyzi);
        self.extra.extend_from_slice(&other.extra);
        Ok(())
    }
}

/// Indices where `mask == want`, in order.
pub(crate) fn where_eq(mask: &[bool], want: bool) -> Vec<usize> {
    let mut idx = Vec::with_capacity(mask.len());
    idx.extend(mask.iter().enumerate().filter(|(_, &m)| m == want).map(|(i, _)| i));
    idx
}

/// `a.select(ia)` with `b.select(ib)` appended ([`Scan::append`]'s rules for label arrays
/// and created flags present on one side only), built in one pass at exact capacity.
///
/// # Panics
/// If an index is out of bounds, or the scans' extra channels differ (callers check the pair).
pub(crate) fn gather(a: &Scan, ia: &[usize], b: &Scan, ib: &[usize]) -> Scan {
    assert_eq!(a.extra_names, b.extra_names, "gather needs scans with the same extra channels");
    fn join<T: Copy>(
        sa: Option<&[T]>,
        ia: &[usize],
        sb: Option<&[T]>,
        ib: &[usize],
        fill: T,
    ) -> Option<Vec<T>> {
        if sa.is_none() && sb.is_none() {
            return None;
        }
        let mut v = Vec::with_capacity(ia.len() + ib.len());
        match sa {
            Some(s) => v.extend(ia.iter().map(|&i| s[i])),
            None => v.resize(ia.len(), fill),
        }
        match sb {
            Some(s) => v.extend(ib.iter().map(|&i| s[i])),
            None => v.resize(ia.len() + ib.len(), fill),
        }
        Some(v)
    }
    let n = ia.len() + ib.len();
    let d = a.extra_dim();
    let mut xyzi = Vec::with_capacity(n);
    xyzi.extend(ia.iter().map(|&i| a.xyzi[i]));
    xyzi.extend(ib.iter().map(|&i| b.xyzi[i]));
    let mut extra = Vec::with_capacity(n * d);
    if d > 0 {
        for &i in ia {
            extra.extend_from_slice(a.extra_row(i));
        }
        for &i in ib {
            extra.extend_from_slice(b.extra_row(i));
        }
    }
    Scan {
        xyzi,
        extra_names: a.extra_names.clone(),
        extra,
        semantic: join(a.semantic.as_deref(), ia, b.semantic.as_deref(), ib, 0),
        instance: join(a.instance.as_deref(), ia, b.instance.as_deref(), ib, 0),
        created: join(a.created.as_deref(), ia, b.created.as_deref(), ib, false),
    }
}

/// Indices of the points whose semantic label is in `classes`: class by class in list order,
/// each class in point order, as the authors' PolarMix paste and FRNet's `InstanceCopy`
/// concatenate them (a class listed twice is taken twice).
pub(crate) fn class_indices(semantic: &[u32], classes: &[u32]) -> Vec<usize> {
    let mut idx = Vec::new();
    for &c in classes {
        idx.extend(semantic.iter().enumerate().filter(|(_, &s)| s == c).map(|(i, _)| i));
    }
    idx
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::synthetic;

    fn scan3() -> Scan {
        let mut s = Scan::from_xyzi(vec![[1.0, 0.0, 0.0, 0.1], [0.0, 2.0, 0.0, 0.2], [0.0, 0.0, 3.0, 0.3]])
            .with_labels(vec![10, 40, 50], Some(vec![1, 0, 0]))
            .unwrap();
        s.extra_names = vec!["ring".into()];
        s.extra = vec![5.0, 6.0, 7.0];
        s
    }

    #[test]
    fn select_keeps_labels_with_points() {
        let s = scan3().select(&[2, 0]);
        assert_eq!(s.xyzi[0], [0.0, 0.0, 3.0, 0.3]);
        assert_eq!(s.semantic.unwrap(), vec![50, 10]);
        assert_eq!(s.instance.unwrap(), vec![0, 1]);
        assert_eq!(s.extra, vec![7.0, 5.0]);
    }

    #[test]
    fn append_fills_missing_labels_with_zero() {
        let mut a = scan3();
        let mut b = scan3();
        b.semantic = None;
        a.append(&b).unwrap();
        assert_eq!(a.len(), 6);
        assert_eq!(a.semantic.as_ref().unwrap()[3..], [0, 0, 0]);
        assert_eq!(a.instance.as_ref().unwrap()[3..], [1, 0, 0]);
        a.validate().unwrap();
    }

    #[test]
    fn created_flags_travel_with_points() {
        let mut a = scan3();
        let b = scan3().select(&[1]).mark_created();
        a.append(&b).unwrap();
        assert_eq!(a.created.as_deref(), Some(&[false, false, false, true][..]));
        assert_eq!(a.created_count(), 1);
        assert_eq!(a.original_indices(), vec![0, 1, 2]);
        let s = a.select(&[3, 0]);
        assert!(s.is_created(0) && !s.is_created(1));
        s.validate().unwrap();
    }

    #[test]
    fn pairs_must_match() {
        let a = scan3();
        assert_eq!(Scan::default().check_input("scan A").unwrap_err().to_string(), "scan A has no points");
        let mut b = scan3();
        b.semantic = None;
        assert!(Scan::check_pair(&a, &b).unwrap_err().to_string().starts_with("invalid labels"));
        let mut b = scan3();
        b.extra_names = vec!["time".into()];
        assert!(Scan::check_pair(&a, &b).is_err());
        Scan::check_pair(&a, &scan3()).unwrap();
    }

    #[test]
    fn validate_rejects_nan_and_bad_lengths() {
        let mut s = scan3();
        s.xyzi[1][2] = f32::NAN;
        let e = s.validate().unwrap_err();
        assert_eq!(e.to_string(), "point 1 has a non-finite value (NaN) in channel z");
        let mut s = scan3();
        s.extra[2] = f32::INFINITY;
        assert_eq!(
            s.validate().unwrap_err().to_string(),
            "point 2 has a non-finite value (inf) in channel ring"
        );
        let e = Scan::from_xyzi(vec![[0.0; 4]; 3]).with_labels(vec![1, 2], None).unwrap_err();
        assert_eq!(e.to_string(), "semantic labels has 2 entries for 3 points");
    }

    #[test]
    fn gather_equals_select_then_append() {
        let (mut a, b) = (synthetic(1, 40), synthetic(2, 30));
        a.created = Some((0..40).map(|i| i % 3 == 0).collect());
        let (ia, ib) = ([3usize, 0, 39, 7], [29usize, 1, 1]);
        let mut want = a.select(&ia);
        want.append(&b.select(&ib)).unwrap();
        assert_eq!(gather(&a, &ia, &b, &ib), want);
        let mut want = b.select(&ib);
        want.append(&a.select(&ia)).unwrap();
        assert_eq!(gather(&b, &ib, &a, &ia), want);
    }
}
