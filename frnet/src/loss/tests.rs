//! Finite-difference gradient checks (f64) for every loss, and a timing probe at paper scale.

use super::*;
use candle_core::{DType, Device, Result, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const EPS: f64 = 1e-6;

/// Compares autograd's gradient of `f` at `x0` with central differences, element by element.
/// Also requires a non-trivial gradient, so a cut graph cannot pass.
fn check_grad(name: &str, x0: &[f64], shape: &[usize], f: impl Fn(&Tensor) -> Result<Tensor>) {
    let dev = Device::Cpu;
    let var = Var::from_tensor(&Tensor::from_vec(x0.to_vec(), shape, &dev).unwrap()).unwrap();
    let loss = f(var.as_tensor()).unwrap();
    assert_eq!(loss.rank(), 0, "{name}: loss must be rank 0");
    let grads = loss.backward().unwrap();
    let g = grads.get(var.as_tensor()).unwrap_or_else(|| panic!("{name}: no gradient (graph cut?)"));
    let g = g.flatten_all().unwrap().to_vec1::<f64>().unwrap();
    let eval =
        |x: Vec<f64>| f(&Tensor::from_vec(x, shape, &dev).unwrap()).unwrap().to_scalar::<f64>().unwrap();
    let mut max_abs: f64 = 0.0;
    for i in 0..x0.len() {
        let (mut xp, mut xm) = (x0.to_vec(), x0.to_vec());
        xp[i] += EPS;
        xm[i] -= EPS;
        let num = (eval(xp) - eval(xm)) / (2.0 * EPS);
        let tol = 1e-5 * num.abs().max(1e-1);
        assert!((g[i] - num).abs() <= tol, "{name}: d/dx[{i}] autograd {} vs numeric {num}", g[i]);
        max_abs = max_abs.max(g[i].abs());
    }
    assert!(max_abs > 1e-3, "{name}: gradient is (nearly) zero everywhere: {max_abs}");
}

fn randn(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(-2.0..2.0)).collect()
}

fn labels(rng: &mut ChaCha8Rng, n: usize, classes: u32, ignore: u32, p_ignore: f64) -> Vec<u32> {
    (0..n).map(|_| if rng.random_bool(p_ignore) { ignore } else { rng.random_range(0..classes) }).collect()
}

#[test]
fn cross_entropy_gradients() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (n, c) = (7, 4);
    let x0 = randn(&mut rng, n * c);
    // ignore_index = C-1: FRNet's head; the ignore channel must still get softmax gradient.
    let t = Tensor::new(labels(&mut rng, n, 3, 3, 0.3), &Device::Cpu).unwrap();
    for r in [CeReduction::AllElements, CeReduction::NonIgnored] {
        check_grad(&format!("ce {r:?}"), &x0, &[n, c], |x| cross_entropy(x, &t, 3, r));
    }
    let (b, h, w) = (2, 3, 2);
    let x0 = randn(&mut rng, b * c * h * w);
    let t = Tensor::from_vec(labels(&mut rng, b * h * w, 4, 255, 0.3), (b, h, w), &Device::Cpu).unwrap();
    for r in [CeReduction::AllElements, CeReduction::NonIgnored] {
        check_grad(&format!("ce2d {r:?}"), &x0, &[b, c, h, w], |x| cross_entropy_2d(x, &t, 255, r));
    }
}

#[test]
fn lovasz_gradients() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let (b, c, h, w) = (2, 4, 3, 3);
    for ignore in [3, 255] {
        let x0 = randn(&mut rng, b * c * h * w);
        let t =
            Tensor::from_vec(labels(&mut rng, b * h * w, 3, ignore, 0.25), (b, h, w), &Device::Cpu).unwrap();
        check_grad(&format!("lovasz ign {ignore}"), &x0, &[b, c, h, w], |x| lovasz_softmax(x, &t, ignore));
    }
}

#[test]
fn boundary_gradients() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let (b, c, h, w) = (2, 3, 4, 5);
    let x0 = randn(&mut rng, b * c * h * w);
    let t = Tensor::from_vec(labels(&mut rng, b * h * w, 3, 0, 0.0), (b, h, w), &Device::Cpu).unwrap();
    check_grad("boundary", &x0, &[b, c, h, w], |x| boundary_loss(x, &t));
}

/// All-ignored input through the NCHW losses: finite zeros, and backward still works.
#[test]
fn all_ignored_inputs() {
    let v = Var::from_tensor(&Tensor::ones((2, 20, 3, 4), DType::F32, &Device::Cpu).unwrap()).unwrap();
    let t = Tensor::full(19u32, (2, 3, 4), &Device::Cpu).unwrap();
    let ce = cross_entropy_2d(v.as_tensor(), &t, 19, CeReduction::NonIgnored).unwrap();
    let lz = lovasz_softmax(v.as_tensor(), &t, 19).unwrap();
    for (name, l) in [("ce", &ce), ("lovasz", &lz)] {
        assert_eq!(l.to_scalar::<f32>().unwrap(), 0.0, "{name}");
        let g = l.backward().unwrap();
        let g = g.get(v.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!(g.iter().all(|v| *v == 0.0), "{name}: gradient must be 0");
    }
    // The boundary loss has no ignore: the all-19 map is a uniform map, loss exactly 1.
    let bl = boundary_loss(v.as_tensor(), &t).unwrap().to_scalar::<f32>().unwrap();
    assert!(bl.is_finite() && (bl - 1.0).abs() < 1e-6, "{bl}");
}

/// Forward + backward time of each loss on one [4, 20, 64, 512] f32 batch (the paper's
/// SemanticKITTI aux-head size, ~30% ignored pixels). Run with `--ignored --nocapture`.
#[test]
#[ignore]
fn timing_paper_scale() {
    let (b, c, h, w) = (4, 20, 64, 512);
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let x: Vec<f32> = (0..b * c * h * w).map(|_| rng.random_range(-3.0f32..3.0)).collect();
    let var = Var::from_tensor(&Tensor::from_vec(x, (b, c, h, w), &Device::Cpu).unwrap()).unwrap();
    let t = Tensor::from_vec(labels(&mut rng, b * h * w, 19, 19, 0.3), (b, h, w), &Device::Cpu).unwrap();
    let lab: Vec<u32> = t.flatten_all().unwrap().to_vec1().unwrap();
    let pix: Vec<u32> = (0..500_000u64).map(|i| ((i * 2_654_435_761) % (b * h * w) as u64) as u32).collect();
    let time = |name: &str, f: &dyn Fn() -> Tensor| {
        let mut times = Vec::new();
        for _ in 0..4 {
            let t0 = std::time::Instant::now();
            let loss = f();
            let t1 = t0.elapsed();
            let grads = loss.backward().unwrap();
            assert!(grads.get(var.as_tensor()).is_some());
            times.push((t1.as_secs_f64(), t0.elapsed().as_secs_f64()));
        }
        let (fw, tot) = times[1..].iter().fold((f64::MAX, f64::MAX), |a, b| (a.0.min(b.0), a.1.min(b.1)));
        println!(
            "{name:<16} forward {:7.1} ms   forward+backward {:7.1} ms (best of 3)",
            fw * 1e3,
            tot * 1e3
        );
    };
    time("cross_entropy_2d", &|| {
        cross_entropy_2d(var.as_tensor(), &t, 19, CeReduction::AllElements).unwrap()
    });
    time("lovasz_softmax", &|| lovasz_softmax(var.as_tensor(), &t, 19).unwrap());
    time("boundary_loss", &|| boundary_loss(var.as_tensor(), &t).unwrap());
    let xp: Vec<f32> = (0..131_072 * c).map(|i| (i % 7) as f32).collect();
    let vp = Var::from_tensor(&Tensor::from_vec(xp, (131_072, c), &Device::Cpu).unwrap()).unwrap();
    let tp = Tensor::from_vec(lab.clone(), 131_072, &Device::Cpu).unwrap();
    let t0 = std::time::Instant::now();
    let l = cross_entropy(vp.as_tensor(), &tp, 19, CeReduction::AllElements).unwrap();
    l.backward().unwrap();
    println!("cross_entropy [131072, 20] forward+backward {:7.1} ms", t0.elapsed().as_secs_f64() * 1e3);
    let t0 = std::time::Instant::now();
    let point_labels: Vec<u32> = (0..pix.len()).map(|i| (i * 7 % 20) as u32).collect();
    let out = frustum_pseudo_labels(&point_labels, &pix, b * h * w, c, 19);
    let dt = t0.elapsed().as_secs_f64();
    println!("frustum_pseudo_labels 500k points -> {} px: {:7.1} ms", out.len(), dt * 1e3);
}
