//! RangeNet++ KNN post-processing (Milioto et al., IROS 2019, §III-D; datasets.md §6.2,
//! BONNETAL `train/tasks/semantic/postproc/KNN.py`): every point re-votes its class among the
//! `k` range-nearest pixels of an `S×S` window around its own pixel of the range image, so points
//! hidden behind a pixel's nearest point stop inheriting its class.
//!
//! Exact to the reference, step for step:
//! 1. The window is zero-padded outside the image (range 0; padding is not "empty", so it keeps
//!    range 0 and is a candidate at distance `r_p·(1 − G)`). Entries < 0 (empty pixels) become
//!    +∞; the centre entry becomes the point's own range `r_p`.
//! 2. `d_j = |r_j − r_p| · (1 − G_j)`, `G` the normalised `S×S` Gaussian ([`gaussian_kernel`]).
//! 3. The `k` smallest `d_j` vote with the window's classes; with `cutoff > 0`, a neighbour with
//!    `d_j > cutoff` is invalid and does not vote.
//! 4. The most voted real class wins; ties go to the lowest class id (CPU torch `argmax`).
//!
//! Adaptation to our training ids: upstream, class 0 is "unlabeled", padding carries class 0
//! and the vote is `argmax(bins[1..C]) + 1`. Here the ignore class is the `ignore` argument
//! (the last id: 19 of FRNet's 20 logits), padding carries `ignore`, and neither ignore nor
//! invalid votes (nor a class id ≥ `num_classes`) can win. Quirk kept: when no real class got a
//! vote (all neighbours ignore or invalid), upstream's argmax over zeros returns its first real
//! class (1); here that is the lowest real class id (0 when ignore is the last id).
//!
//! Choices where the reference is unspecified: torch's `topk(sorted=False)` picks among equal
//! distances in no documented order; here ties go to the lowest row-major window index. A NaN
//! in `proj_range` is treated as an empty pixel (the reference would produce NaN distances).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// KNN search parameters (the `post.KNN.params` block of RangeNet++'s arch yaml).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KnnConfig {
    /// Side S of the square search window; odd. RangeNet++ 5.
    pub search: usize,
    /// Neighbours that vote, `1..=S²` (yaml key `knn`). RangeNet++ 5.
    #[serde(alias = "knn")]
    pub k: usize,
    /// Standard deviation of the Gaussian, in pixels. RangeNet++ 1.0.
    pub sigma: f32,
    /// Maximum weighted range difference of a voting neighbour, metres; 0 disables. RangeNet++ 1.0.
    pub cutoff: f32,
}

impl Default for KnnConfig {
    /// RangeNet++'s defaults (BONNETAL config/arch/*.yaml: knn 5, search 5, sigma 1.0, cutoff 1.0).
    fn default() -> Self {
        Self { search: 5, k: 5, sigma: 1.0, cutoff: 1.0 }
    }
}

impl KnnConfig {
    /// CENet's SemanticKITTI setting (CENET config/arch/senet-*.yml: 7, 7, 1.0, 2.0).
    pub fn cenet() -> Self {
        Self { search: 7, k: 7, sigma: 1.0, cutoff: 2.0 }
    }

    /// CENet's SemanticPOSS setting (CENET config/arch/poss.yml: 11, 11, 1.0, 5.0).
    pub fn cenet_poss() -> Self {
        Self { search: 11, k: 11, sigma: 1.0, cutoff: 5.0 }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), KnnError> {
        let bad = |field, value: String, reason| Err(KnnError::Config { field, value, reason });
        if self.search == 0 || self.search.is_multiple_of(2) {
            return bad("search", self.search.to_string(), "must be odd and at least 1");
        }
        if self.k == 0 || self.k > self.search * self.search {
            return bad("k", self.k.to_string(), "must be in 1..=search²");
        }
        if !(self.sigma.is_finite() && self.sigma > 0.0) {
            return bad("sigma", self.sigma.to_string(), "must be finite and > 0");
        }
        if !(self.cutoff.is_finite() && self.cutoff >= 0.0) {
            return bad("cutoff", self.cutoff.to_string(), "must be finite and >= 0 (0 disables)");
        }
        Ok(())
    }
}

/// A bad configuration or input; one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KnnError {
    #[error("invalid knn.{field} = {value}: {reason}")]
    Config { field: &'static str, value: String, reason: &'static str },
    #[error("{what} has {got} entries, expected {expected}")]
    Length { what: &'static str, got: usize, expected: usize },
    #[error("point {index}: pixel (row {row}, col {col}) is outside the {height}x{width} range image")]
    PixelOutside { index: usize, row: u32, col: u32, height: usize, width: usize },
    #[error("point {index} has a non-finite range ({range})")]
    NonFiniteRange { index: usize, range: f32 },
    #[error("no real class among {num_classes} class ids with ignore = {ignore}")]
    NoClass { num_classes: usize, ignore: u32 },
}

/// The `S×S` Gaussian `exp(−((x−m)² + (y−m)²) / (2σ²))`, `m = (S−1)/2`, normalised to sum 1,
/// row-major (BONNETAL `get_gaussian_kernel`; its `1/(2πσ²)` factor cancels in the
/// normalisation). Computed in f64, returned as the reference's f32.
pub fn gaussian_kernel(search: usize, sigma: f32) -> Vec<f32> {
    let m = (search as f64 - 1.0) / 2.0;
    let var = f64::from(sigma) * f64::from(sigma);
    let g: Vec<f64> = (0..search * search)
        .map(|i| {
            let (y, x) = ((i / search) as f64 - m, (i % search) as f64 - m);
            (-(x * x + y * y) / (2.0 * var)).exp()
        })
        .collect();
    let sum: f64 = g.iter().sum();
    g.iter().map(|v| (v / sum) as f32).collect()
}

/// Re-labels every point by a KNN vote in the range image (see the module doc).
///
/// - `proj_range`: H·W row-major ranges, < 0 = empty pixel.
/// - `proj_class`: H·W predicted class per pixel (training ids; `ignore` = the ignore id).
/// - `point_rowcol`, `point_range`: per point its (row, col) pixel and its own range.
/// - `num_classes`: class ids the head outputs (FRNet SemanticKITTI: 20, ignore 19). Ids ≥ it
///   and `ignore` never vote.
///
/// Returns one real class per point (never `ignore`). Parallel over points.
#[allow(clippy::too_many_arguments)]
pub fn knn_postprocess(
    cfg: &KnnConfig,
    height: usize,
    width: usize,
    proj_range: &[f32],
    proj_class: &[u32],
    point_rowcol: &[(u32, u32)],
    point_range: &[f32],
    num_classes: usize,
    ignore: u32,
) -> Result<Vec<u32>, KnnError> {
    cfg.validate()?;
    let pixels = height * width;
    let len = |what, got: usize, expected| {
        if got == expected {
            Ok(())
        } else {
            Err(KnnError::Length { what, got, expected })
        }
    };
    len("proj_range", proj_range.len(), pixels)?;
    len("proj_class", proj_class.len(), pixels)?;
    len("point_range", point_range.len(), point_rowcol.len())?;
    let lowest_real =
        (0..num_classes as u32).find(|&c| c != ignore).ok_or(KnnError::NoClass { num_classes, ignore })?;
    for (index, (&(row, col), &range)) in point_rowcol.iter().zip(point_range).enumerate() {
        if row as usize >= height || col as usize >= width {
            return Err(KnnError::PixelOutside { index, row, col, height, width });
        }
        if !range.is_finite() {
            return Err(KnnError::NonFiniteRange { index, range });
        }
    }

    let s = cfg.search;
    let (n, pad, centre) = (s * s, (s / 2) as isize, (s * s) / 2);
    // [S²] weights 1 − G, as the reference's `inv_gauss_k`.
    let inv_gauss: Vec<f32> = gaussian_kernel(s, cfg.sigma).iter().map(|g| 1.0 - g).collect();
    let out = point_rowcol
        .par_iter()
        .zip(point_range.par_iter())
        .map_init(
            || (Vec::with_capacity(n), vec![0u32; num_classes]),
            |(cand, bins): &mut (Vec<(f32, usize, u32)>, Vec<u32>), (&(row, col), &r)| {
                cand.clear();
                for (j, &inv_g) in inv_gauss.iter().enumerate() {
                    let y = row as isize + (j / s) as isize - pad;
                    let x = col as isize + (j % s) as isize - pad;
                    let inside = (0..height as isize).contains(&y) && (0..width as isize).contains(&x);
                    // Zero padding outside the image: range 0, class ignore.
                    let (rj, cj) = if inside {
                        let p = y as usize * width + x as usize;
                        (proj_range[p], proj_class[p])
                    } else {
                        (0.0, ignore)
                    };
                    let rj = if j == centre {
                        r
                    } else if rj < 0.0 || rj.is_nan() {
                        f32::INFINITY
                    } else {
                        rj
                    };
                    cand.push(((rj - r).abs() * inv_g, j, cj));
                }
                let k = cfg.k;
                if k < n {
                    cand.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                }
                bins.fill(0);
                for &(d, _, c) in &cand[..k] {
                    let invalid = cfg.cutoff > 0.0 && d > cfg.cutoff;
                    if !invalid && c != ignore && (c as usize) < num_classes {
                        bins[c as usize] += 1;
                    }
                }
                // argmax over the real classes; first maximum wins, all-zero gives lowest_real.
                let mut best = lowest_real;
                for c in 0..num_classes as u32 {
                    if c != ignore && bins[c as usize] > bins[best as usize] {
                        best = c;
                    }
                }
                best
            },
        )
        .collect();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The plain reference: pad the images like `F.unfold` (range 0, class ignore), gather each
    /// point's window, sort all S² candidates by (distance, index), vote into C + 1 bins with the
    /// invalid bin last, argmax over the real classes.
    #[allow(clippy::too_many_arguments)]
    fn brute_force(
        cfg: &KnnConfig,
        h: usize,
        w: usize,
        range: &[f32],
        class: &[u32],
        rowcol: &[(u32, u32)],
        prange: &[f32],
        c: usize,
        ignore: u32,
    ) -> Vec<u32> {
        let s = cfg.search;
        let p = s / 2;
        let (ph, pw) = (h + 2 * p, w + 2 * p);
        let mut pr = vec![0.0f32; ph * pw];
        let mut pc = vec![ignore; ph * pw];
        for y in 0..h {
            for x in 0..w {
                pr[(y + p) * pw + x + p] = range[y * w + x];
                pc[(y + p) * pw + x + p] = class[y * w + x];
            }
        }
        let g = gaussian_kernel(s, cfg.sigma);
        let mut out = Vec::new();
        for (i, &(row, col)) in rowcol.iter().enumerate() {
            let mut cands = Vec::new();
            for dy in 0..s {
                for dx in 0..s {
                    let j = dy * s + dx;
                    let q = (row as usize + dy) * pw + col as usize + dx;
                    let mut rj = pr[q];
                    if rj < 0.0 {
                        rj = f32::INFINITY;
                    }
                    if j == (s * s - 1) / 2 {
                        rj = prange[i];
                    }
                    let d = (rj - prange[i]).abs() * (1.0 - g[j]);
                    cands.push((d, j, pc[q]));
                }
            }
            cands.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap().then(a.1.cmp(&b.1)));
            let mut bins = vec![0; c + 1];
            for &(d, _, cls) in cands.iter().take(cfg.k) {
                let cls = if cfg.cutoff > 0.0 && d > cfg.cutoff { c as u32 } else { cls };
                bins[cls as usize] += 1;
            }
            let mut best: Option<u32> = None;
            for k in 0..c as u32 {
                if k == ignore {
                    continue;
                }
                if best.is_none() || bins[k as usize] > bins[best.unwrap() as usize] {
                    best = Some(k);
                }
            }
            out.push(best.unwrap());
        }
        out
    }

    #[test]
    fn gaussian_centre_row() {
        // datasets.md §6.2: S = 5, σ = 1 → [0.02194, 0.09832, 0.16210, 0.09832, 0.02194].
        let g = gaussian_kernel(5, 1.0);
        let want = [0.02194, 0.09832, 0.16210, 0.09832, 0.02194];
        for (got, want) in g[10..15].iter().zip(want) {
            assert!((got - want).abs() < 5e-6, "{:?}", &g[10..15]);
        }
        assert!((g.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert_eq!(gaussian_kernel(1, 1.0), vec![1.0]);
    }

    #[test]
    fn config_defaults_presets_and_validation() {
        assert_eq!(KnnConfig::default(), KnnConfig { search: 5, k: 5, sigma: 1.0, cutoff: 1.0 });
        assert_eq!(KnnConfig::cenet(), KnnConfig { search: 7, k: 7, sigma: 1.0, cutoff: 2.0 });
        let c: KnnConfig = toml::from_str("knn = 3\nsearch = 3").unwrap();
        assert_eq!(c, KnnConfig { search: 3, k: 3, ..KnnConfig::default() });
        assert!(toml::from_str::<KnnConfig>("neighbours = 3").is_err());
        let bad = |c: KnnConfig| c.validate().unwrap_err().to_string();
        assert_eq!(
            bad(KnnConfig { search: 4, ..Default::default() }),
            "invalid knn.search = 4: must be odd and at least 1"
        );
        assert!(bad(KnnConfig { k: 26, ..Default::default() }).starts_with("invalid knn.k = 26"));
        assert!(bad(KnnConfig { k: 0, ..Default::default() }).starts_with("invalid knn.k = 0"));
        assert!(bad(KnnConfig { sigma: 0.0, ..Default::default() }).starts_with("invalid knn.sigma"));
        assert!(bad(KnnConfig { cutoff: f32::NAN, ..Default::default() }).starts_with("invalid knn.cutoff"));
        KnnConfig::cenet_poss().validate().unwrap();
    }

    const IGN: u32 = 19;
    const ROAD: u32 = 8;
    const SIDEWALK: u32 = 10;
    const CAR: u32 = 0;
    const VEG: u32 = 14;
    const BUILDING: u32 = 12;

    /// A 5×7 image: road at 20 m everywhere, with the hand-placed pixels below.
    fn image() -> (Vec<f32>, Vec<u32>) {
        let (mut r, mut c) = (vec![20.0f32; 35], vec![ROAD; 35]);
        let mut set = |row: usize, col: usize, range: f32, class: u32| {
            r[row * 7 + col] = range;
            c[row * 7 + col] = class;
        };
        // Around (2, 3): a car pixel owning a point at 20.3 m behind it.
        set(1, 2, 20.0, ROAD);
        set(1, 3, 10.2, CAR);
        set(1, 4, -1.0, ROAD); // empty
        set(2, 2, 21.5, VEG);
        set(2, 3, 10.0, CAR);
        set(2, 4, 20.6, ROAD);
        set(3, 2, 19.0, ROAD);
        set(3, 3, 20.1, SIDEWALK);
        set(3, 4, 25.0, BUILDING);
        // (4, 6), the bottom-right corner: a pixel predicted ignore among far pixels.
        set(4, 6, 5.0, IGN);
        set(3, 5, 40.0, BUILDING);
        set(3, 6, 40.0, BUILDING);
        set(4, 5, 40.0, BUILDING);
        (r, c)
    }

    #[test]
    fn hand_made_5x7() {
        // S = 3, σ = 1: 1 − G is 0.924886 at corners, 0.876159 at edges, 0.795820 at the centre.
        let cfg = KnnConfig { search: 3, k: 5, sigma: 1.0, cutoff: 1.0 };
        let (range, class) = image();
        // Point A at (2, 3), range 20.3, its pixel's class car (owned by the 10 m point):
        //   (1,2) road  |20.0−20.3|·0.924886 = 0.2775    (1,3) car   10.1·0.876 = 8.85 (far)
        //   (1,4) empty +inf                              (2,2) veg   1.2·0.876159 = 1.0514
        //   (2,3) centre: 0, car                          (2,4) road  0.3·0.876159 = 0.2628
        //   (3,2) road  1.3·0.924886 = 1.2024             (3,3) sdw   0.2·0.876159 = 0.1752
        //   (3,4) bldg  4.7·0.924886 = 4.347
        // 5 smallest: centre car 0, sidewalk 0.175, road 0.263, road 0.278, veg 1.051 (> cutoff:
        // invalid) → car 1, sidewalk 1, road 2 → road.
        // Point B at (0, 0), range 20.2: 5 padding entries at d = 20.2·(1 − G) ≈ 18 (> cutoff),
        // 3 road pixels at 0.2·(1 − G) ≤ 0.185 and its own road pixel → road 4.
        // Point C at (4, 6), range 5.0, own pixel ignore: padding at 5·(1 − G) > 1, buildings at
        // 35·(1 − G) > 1: no valid real vote → the lowest real class, 0 (car).
        // Point D at (2, 3) again with range 10.0 (the car point itself): centre car 0,
        // (1,3) car 0.2·0.876 = 0.175; the rest > 1 → car.
        let rowcol = [(2, 3), (0, 0), (4, 6), (2, 3)];
        let prange = [20.3, 20.2, 5.0, 10.0];
        let got = knn_postprocess(&cfg, 5, 7, &range, &class, &rowcol, &prange, 20, IGN).unwrap();
        assert_eq!(got, [ROAD, ROAD, CAR, CAR]);
        assert_eq!(got, brute_force(&cfg, 5, 7, &range, &class, &rowcol, &prange, 20, IGN));
    }

    #[test]
    fn cutoff_excludes_far_neighbours() {
        let (range, class) = image();
        // Point at (2, 3), range 10.1 (a car point). Weighted distances in its 3×3 window:
        //   centre car 0, (1,3) car 0.1·0.876159 = 0.088, (3,2) road 8.9·0.924886 = 8.23,
        //   (3,3) sidewalk 10.0·0.876159 = 8.76, (1,2) road 9.9·0.924886 = 9.16,
        //   (2,4) road 10.5·0.876159 = 9.20, (2,2) veg 11.4·0.876159 = 9.99, (3,4) building 13.8,
        //   (1,4) empty +inf.
        let rowcol = [(2u32, 3u32)];
        let run =
            |cfg: KnnConfig| knn_postprocess(&cfg, 5, 7, &range, &class, &rowcol, &[10.1], 20, IGN).unwrap();
        let cfg = |k, cutoff| KnnConfig { search: 3, k, sigma: 1.0, cutoff };
        // cutoff 1: only the two car entries are valid → car, whatever k.
        assert_eq!(run(cfg(5, 1.0)), [CAR]);
        assert_eq!(run(cfg(7, 1.0)), [CAR]);
        // No cutoff, k = 5: car 2, road 2, sidewalk 1 → the tie goes to the lowest id, car.
        assert_eq!(run(cfg(5, 0.0)), [CAR]);
        // No cutoff, k = 7: car 2, road 3, sidewalk 1, veg 1 → road.
        assert_eq!(run(cfg(7, 0.0)), [ROAD]);
        // No cutoff at the corner (4, 6), range 5, own pixel ignore: the 7 nearest are the centre
        // (ignore), the 5 padding entries (4.38–4.62 m, ignore) and one building at 35·0.876159:
        // padding votes count as ignore and never win → building.
        let corner = knn_postprocess(&cfg(7, 0.0), 5, 7, &range, &class, &[(4, 6)], &[5.0], 20, IGN).unwrap();
        assert_eq!(corner, [BUILDING]);
    }

    #[test]
    fn search_one_is_the_plain_lookup() {
        let (range, class) = image();
        let cfg = KnnConfig { search: 1, k: 1, sigma: 1.0, cutoff: 1.0 };
        let rowcol: Vec<(u32, u32)> = (0..35).map(|i| (i / 7, i % 7)).collect();
        let prange = vec![3.0; 35];
        let got = knn_postprocess(&cfg, 5, 7, &range, &class, &rowcol, &prange, 20, IGN).unwrap();
        let want: Vec<u32> = class.iter().map(|&c| if c == IGN { 0 } else { c }).collect();
        assert_eq!(got, want);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let cfg = KnnConfig::default();
        let (range, class) = image();
        let e = knn_postprocess(&cfg, 5, 7, &range[1..], &class, &[], &[], 20, IGN).unwrap_err();
        assert_eq!(e.to_string(), "proj_range has 34 entries, expected 35");
        let e = knn_postprocess(&cfg, 5, 7, &range, &class, &[(5, 0)], &[1.0], 20, IGN).unwrap_err();
        assert_eq!(e.to_string(), "point 0: pixel (row 5, col 0) is outside the 5x7 range image");
        let e = knn_postprocess(&cfg, 5, 7, &range, &class, &[(0, 0)], &[f32::NAN], 20, IGN).unwrap_err();
        assert!(e.to_string().contains("non-finite range"), "{e}");
        let e = knn_postprocess(&cfg, 5, 7, &range, &class, &[(0, 0)], &[1.0], 1, 0).unwrap_err();
        assert!(e.to_string().contains("no real class"), "{e}");
        let e = knn_postprocess(&KnnConfig { k: 0, ..cfg }, 5, 7, &range, &class, &[], &[], 20, IGN);
        assert!(e.unwrap_err().to_string().contains("knn.k"));
    }

    /// Property: random images (with empty pixels, repeated ranges for ties, ignore pixels,
    /// ids ≥ num_classes) agree with the plain reference for every configuration.
    #[test]
    fn random_inputs_match_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for case in 0..200 {
            let (h, w) = (rng.random_range(1..9usize), rng.random_range(1..12usize));
            let search = [1, 3, 5, 7][rng.random_range(0..4)];
            let k = rng.random_range(1..=search * search);
            let cutoff = [0.0, 0.5, 1.0, 3.0][rng.random_range(0..4)];
            let sigma = [0.5, 1.0, 2.0][rng.random_range(0..3)];
            let cfg = KnnConfig { search, k, sigma, cutoff };
            let c = rng.random_range(2..8usize);
            let ignore = if case % 3 == 0 { 0 } else { c as u32 - 1 };
            let range: Vec<f32> = (0..h * w)
                .map(|_| if rng.random_bool(0.2) { -1.0 } else { rng.random_range(0..8) as f32 * 0.5 })
                .collect();
            let class: Vec<u32> = (0..h * w).map(|_| rng.random_range(0..=c as u32)).collect();
            let n = rng.random_range(0..30);
            let rowcol: Vec<(u32, u32)> =
                (0..n).map(|_| (rng.random_range(0..h as u32), rng.random_range(0..w as u32))).collect();
            let prange: Vec<f32> = (0..n).map(|_| rng.random_range(0..8) as f32 * 0.5).collect();
            let got = knn_postprocess(&cfg, h, w, &range, &class, &rowcol, &prange, c, ignore).unwrap();
            let want = brute_force(&cfg, h, w, &range, &class, &rowcol, &prange, c, ignore);
            assert_eq!(got, want, "case {case}: {cfg:?} {h}x{w} c {c} ignore {ignore}");
            assert!(got.iter().all(|&g| g != ignore && (g as usize) < c));
        }
    }
}
