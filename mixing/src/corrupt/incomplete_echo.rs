//! Incomplete echo: dark, glossy vehicle paint returns too little light, so most of a car's
//! points go missing. Robo3D deletes ⌊count · r⌋ random points of every vehicle class with more
//! than 10 points in the scan (r = 0.75 / 0.85 / 0.95); other classes are untouched.

use crate::error::{Error, Result};
use crate::pipeline::sample_rng;
use crate::scan::Scan;

pub(super) fn apply(
    scan: &Scan,
    seed: u64,
    ratio: f64,
    min_points: usize,
    classes: &[Vec<u32>],
) -> Result<Scan> {
    if !(0.0..=1.0).contains(&ratio) {
        return Err(Error::Invalid {
            key: "incomplete_echo.ratio",
            value: ratio.to_string(),
            reason: "must lie in [0, 1]",
        });
    }
    let semantic = super::labels(scan, "incomplete_echo", "needs semantic labels to find the vehicles")?;
    let mut rng = sample_rng(seed, 0);
    let mut drop = vec![false; scan.len()];
    for group in classes {
        let members: Vec<usize> = (0..scan.len()).filter(|&i| group.contains(&semantic[i])).collect();
        if members.len() <= min_points {
            continue;
        }
        let k = (members.len() as f64 * ratio) as usize;
        for j in rand::seq::index::sample(&mut rng, members.len(), k) {
            drop[members[j]] = true;
        }
    }
    let kept: Vec<usize> = (0..scan.len()).filter(|&i| !drop[i]).collect();
    Ok(scan.select(&kept))
}
