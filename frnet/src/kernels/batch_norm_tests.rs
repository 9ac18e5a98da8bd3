//! The fused BatchNorm against candle_nn::BatchNorm followed by the composite activation
//! (forward, running statistics, every gradient) and against central finite differences.

use candle_core::{DType, Device, ModuleT, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::ops::tests::check_grad;

const DEV: Device = Device::Cpu;
const ACTS: [Act; 4] = [Act::None, Act::Relu, Act::HSwish, Act::Sigmoid];
const EPS: f64 = 1e-3;
const MOMENTUM: f64 = 0.1;

/// `scale · U(-1, 1) + offset`, deterministic per seed.
fn rand(shape: &[usize], scale: f64, offset: f64, seed: u64, dtype: DType) -> Tensor {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = shape.iter().product();
    let v: Vec<f64> = (0..n).map(|_| offset + scale * rng.random_range(-1.0..1.0)).collect();
    Tensor::from_vec(v, shape, &DEV).unwrap().to_dtype(dtype).unwrap()
}

fn composite_act(z: &Tensor, act: Act) -> Tensor {
    match act {
        Act::None => z.clone(),
        Act::Relu => z.relu().unwrap(),
        Act::HSwish => (z * ((z + 3.0).unwrap().clamp(0f32, 6f32).unwrap() / 6.0).unwrap()).unwrap(),
        Act::Sigmoid => candle_nn::ops::sigmoid(z).unwrap(),
    }
}

/// `max |a − b| / max |b|`.
fn rel_err(a: &Tensor, b: &Tensor) -> f64 {
    let a: Vec<f64> = a.to_dtype(DType::F64).unwrap().flatten_all().unwrap().to_vec1().unwrap();
    let b: Vec<f64> = b.to_dtype(DType::F64).unwrap().flatten_all().unwrap().to_vec1().unwrap();
    assert_eq!(a.len(), b.len());
    let diff = a.iter().zip(&b).fold(0f64, |m, (x, y)| m.max((x - y).abs()));
    let scale = b.iter().fold(0f64, |m, y| m.max(y.abs()));
    if scale == 0.0 {
        diff
    } else {
        diff / scale
    }
}

fn vec_err(a: &[f64], b: &Tensor) -> f64 {
    rel_err(&Tensor::new(a, &DEV).unwrap(), b)
}

/// One comparison: the fused op and candle's composite on the same inputs, forward and every
/// gradient of `Σ y · w` for random `w`.
fn compare(shape: &[usize], act: Act, residual: bool, train: bool, dtype: DType, tol: f64, seed: u64) {
    let c = shape[1];
    let what = format!("{shape:?} {act:?} residual={residual} train={train} {dtype:?}");
    let x = Var::from_tensor(&rand(shape, 2.0, 1.5, seed, dtype)).unwrap();
    let w = Var::from_tensor(&rand(&[c], 0.5, 1.0, seed + 1, dtype)).unwrap();
    let b = Var::from_tensor(&rand(&[c], 0.5, 0.0, seed + 2, dtype)).unwrap();
    let r = Var::from_tensor(&rand(shape, 1.0, 0.0, seed + 3, dtype)).unwrap();
    let rm = rand(&[c], 0.5, 1.0, seed + 4, dtype);
    let rv = rand(&[c], 0.5, 1.0, seed + 5, dtype);
    let loss_w = rand(shape, 1.0, 0.0, seed + 6, dtype);
    let res = residual.then(|| r.as_tensor());

    let reference = candle_nn::BatchNorm::new_with_momentum(
        c,
        rm.clone(),
        rv.clone(),
        w.as_tensor().clone(),
        b.as_tensor().clone(),
        EPS,
        MOMENTUM,
    )
    .unwrap();
    let z = reference.forward_t(x.as_tensor(), train).unwrap();
    let z = match res {
        Some(r) => (z + r).unwrap(),
        None => z,
    };
    let y_ref = composite_act(&z, act);
    let (y, stats) = if train {
        let (y, mean, var) = batch_norm_train(x.as_tensor(), &w, &b, res, act, EPS).unwrap();
        (y, Some((mean, var)))
    } else {
        (batch_norm_eval(x.as_tensor(), &w, &b, &rm, &rv, res, act, EPS).unwrap(), None)
    };
    assert_eq!(y.dims(), shape, "{what}");
    assert_eq!(y.dtype(), dtype, "{what}");
    let e = rel_err(&y, &y_ref);
    assert!(e <= tol, "{what}: forward error {e}");

    if let Some((mean, var)) = stats {
        let n = (x.elem_count() / c) as f64;
        let m = MOMENTUM;
        let rm0: Vec<f64> = rm.to_dtype(DType::F64).unwrap().to_vec1().unwrap();
        let rv0: Vec<f64> = rv.to_dtype(DType::F64).unwrap().to_vec1().unwrap();
        let new_rm: Vec<f64> = (0..c).map(|j| (1.0 - m) * rm0[j] + m * mean[j]).collect();
        assert!(vec_err(&new_rm, reference.running_mean()) <= tol, "{what}: running mean");
        if n > 1.0 {
            let new_rv: Vec<f64> = (0..c).map(|j| (1.0 - m) * rv0[j] + m * var[j] * n / (n - 1.0)).collect();
            assert!(vec_err(&new_rv, reference.running_var()) <= tol, "{what}: running var");
        } else {
            assert_eq!(var, vec![0.0; c], "{what}: one value per channel");
        }
    }

    let grads = (&y * &loss_w).unwrap().sum_all().unwrap().backward().unwrap();
    let grads_ref = (&y_ref * &loss_w).unwrap().sum_all().unwrap().backward().unwrap();
    let mut vars = vec![("x", &x), ("weight", &w), ("bias", &b)];
    if residual {
        vars.push(("residual", &r));
    }
    for (name, v) in vars {
        let g = grads.get(v.as_tensor()).unwrap_or_else(|| panic!("{what}: no gradient for {name}"));
        let g_ref = grads_ref.get(v.as_tensor()).unwrap();
        assert_eq!(g.dims(), v.dims(), "{what}: {name}");
        let e = rel_err(g, g_ref);
        assert!(e <= tol, "{what}: gradient of {name} off by {e}");
    }
}

#[test]
fn matches_candle_batch_norm_f64() {
    let shapes: [&[usize]; 4] = [&[5, 3], &[257, 16], &[2, 3, 5, 7], &[1, 4, 1, 1]];
    let mut seed = 0;
    for shape in shapes {
        for act in ACTS {
            for residual in [false, true] {
                for train in [true, false] {
                    seed += 10;
                    compare(shape, act, residual, train, DType::F64, 1e-10, seed);
                }
            }
        }
    }
}

#[test]
fn matches_candle_batch_norm_f32() {
    // Larger shapes too, so the elementwise passes split into several tasks with a short last one.
    let shapes: [&[usize]; 5] = [&[5, 3], &[257, 16], &[2, 3, 5, 7], &[3, 40, 10, 100], &[5000, 7]];
    let mut seed = 1000;
    for shape in shapes {
        for act in ACTS {
            for residual in [false, true] {
                for train in [true, false] {
                    seed += 10;
                    compare(shape, act, residual, train, DType::F32, 1e-5, seed);
                }
            }
        }
    }
}

#[test]
fn statistics_survive_a_large_offset() {
    // Values around 1e4 with spread 1e-2: naive Σx² − (Σx)²/n in f32 would lose everything.
    let x = rand(&[300, 2], 1e-2, 1e4, 5, DType::F32);
    let (w, b) = (Tensor::ones(2, DType::F32, &DEV).unwrap(), Tensor::zeros(2, DType::F32, &DEV).unwrap());
    let (_, mean, var) = batch_norm_train(&x, &w, &b, None, Act::None, EPS).unwrap();
    let x64 = x.to_dtype(DType::F64).unwrap();
    let m_ref = x64.mean(0).unwrap();
    let v_ref = x64.broadcast_sub(&m_ref).unwrap().sqr().unwrap().mean(0).unwrap();
    assert!(vec_err(&mean, &m_ref) < 1e-12);
    assert!(vec_err(&var, &v_ref) < 1e-9, "{var:?} vs {v_ref}");
}

#[test]
fn non_contiguous_input_is_accepted() {
    let xt = rand(&[6, 40], 1.0, 0.5, 7, DType::F64);
    let x = xt.t().unwrap(); // [40, 6], strided
    let (w, b) = (rand(&[6], 0.5, 1.0, 8, DType::F64), rand(&[6], 0.5, 0.0, 9, DType::F64));
    let (y, ..) = batch_norm_train(&x, &w, &b, None, Act::HSwish, EPS).unwrap();
    let (y_ref, ..) = batch_norm_train(&x.contiguous().unwrap(), &w, &b, None, Act::HSwish, EPS).unwrap();
    assert_eq!(rel_err(&y, &y_ref), 0.0);
}

#[test]
fn gradients_match_finite_differences() {
    for (k, shape) in [&[7usize, 3][..], &[2, 3, 2, 3]].into_iter().enumerate() {
        let c = shape[1];
        for (j, act) in ACTS.into_iter().enumerate() {
            let seed = 100 * k as u64 + 10 * j as u64;
            let x = rand(shape, 2.0, 0.5, seed, DType::F64);
            let w = rand(&[c], 0.5, 1.0, seed + 1, DType::F64);
            let b = rand(&[c], 0.5, 0.0, seed + 2, DType::F64);
            let r = rand(shape, 1.0, 0.0, seed + 3, DType::F64);
            let bn = |x: &Tensor, w: &Tensor, b: &Tensor, r: &Tensor| {
                batch_norm_train(x, w, b, Some(r), act, EPS).unwrap().0
            };
            check_grad(&x, &|x| bn(x, &w, &b, &r));
            check_grad(&w, &|w| bn(&x, w, &b, &r));
            check_grad(&b, &|b| bn(&x, &w, b, &r));
            check_grad(&r, &|r| bn(&x, &w, &b, r));
            check_grad(&x, &|x| batch_norm_train(x, &w, &b, None, act, EPS).unwrap().0);
        }
    }
}

#[test]
fn eval_gradients_match_finite_differences() {
    let x = rand(&[2, 3, 4], 2.0, 0.5, 50, DType::F64);
    let (w, b) = (rand(&[3], 0.5, 1.0, 51, DType::F64), rand(&[3], 0.5, 0.0, 52, DType::F64));
    let (rm, rv) = (rand(&[3], 0.5, 0.0, 53, DType::F64), rand(&[3], 0.5, 1.0, 54, DType::F64));
    for act in ACTS {
        check_grad(&x, &|x| batch_norm_eval(x, &w, &b, &rm, &rv, None, act, EPS).unwrap());
        check_grad(&w, &|w| batch_norm_eval(&x, w, &b, &rm, &rv, Some(&x), act, EPS).unwrap());
    }
}

#[test]
fn mismatched_inputs_are_errors() {
    let x = rand(&[4, 3, 2], 1.0, 0.0, 60, DType::F32);
    let c3 = Tensor::ones(3, DType::F32, &DEV).unwrap();
    let c2 = Tensor::ones(2, DType::F32, &DEV).unwrap();
    let train = |x: &Tensor, w: &Tensor, b: &Tensor, r: Option<&Tensor>| {
        batch_norm_train(x, w, b, r, Act::Relu, EPS).map(|_| ()).unwrap_err().to_string()
    };
    assert!(train(&x, &c2, &c3, None).contains("weight"));
    assert!(train(&x, &c3, &c2, None).contains("bias"));
    assert!(train(&x, &c3, &c3.to_dtype(DType::F64).unwrap(), None).contains("bias"));
    assert!(train(&x, &c3, &c3, Some(&x.narrow(2, 0, 1).unwrap())).contains("residual"));
    assert!(train(&x.to_dtype(DType::F64).unwrap(), &c3, &c3, None).contains("weight"));
    assert!(train(&c3, &c3, &c3, None).contains("rank"));
    assert!(train(&x.to_dtype(DType::U32).unwrap(), &c3, &c3, None).contains("dtype"));
    assert!(train(&x.narrow(0, 0, 0).unwrap(), &c3, &c3, None).contains("no values"));
    let e = batch_norm_train(&x, &c3, &c3, None, Act::None, -1.0).map(|_| ()).unwrap_err();
    assert!(e.to_string().contains("eps"));
    let e = batch_norm_eval(&x, &c3, &c3, &c2, &c3, None, Act::None, EPS).unwrap_err();
    assert!(e.to_string().contains("running_mean"), "{e}");
    let e = batch_norm_eval(&x, &c3, &c3, &c3, &c2, None, Act::None, EPS).unwrap_err();
    assert!(e.to_string().contains("running_var"), "{e}");
}

#[test]
fn composite_reference_is_what_the_model_used() {
    // The reference activation here must equal the model's HSwish, or the comparison proves little.
    let z = rand(&[50, 2], 5.0, 0.0, 70, DType::F64);
    let model = crate::model::hswish(&z).unwrap();
    assert_eq!(rel_err(&composite_act(&z, Act::HSwish), &model), 0.0);
}
