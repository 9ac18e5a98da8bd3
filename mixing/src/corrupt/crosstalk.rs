//! Crosstalk: another LiDAR's pulses are taken for echoes of our own, so a small share of the
//! points land at random near their true position. Robo3D moves ⌊p·N⌋ distinct points by
//! 3·N(0, 1) in x, y, z and intensity (intensity can leave its sensor's range, as there) and
//! labels them ignore (raw 23 / 43); the ring channel is not touched.

use rand_distr::{Distribution, StandardNormal};

use crate::error::{Error, Result};
use crate::pipeline::sample_rng;
use crate::scan::Scan;

pub(super) fn apply(scan: &Scan, seed: u64, count: usize, sigma: f32, label: u32) -> Result<Scan> {
    if count > scan.len() {
        return Err(Error::Invalid {
            key: "crosstalk.count",
            value: count.to_string(),
            reason: "exceeds the scan's point count",
        });
    }
    let mut rng = sample_rng(seed, 0);
    let chosen = rand::seq::index::sample(&mut rng, scan.len(), count).into_vec();
    let mut out = scan.clone();
    let mut semantic = out.semantic.take();
    for &i in &chosen {
        for c in 0..4 {
            let n: f32 = StandardNormal.sample(&mut rng);
            out.xyzi[i][c] += sigma * n;
        }
        if let Some(s) = semantic.as_mut() {
            s[i] = label;
        }
    }
    out.semantic = semantic;
    Ok(out)
}
