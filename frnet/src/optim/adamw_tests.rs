use super::*;
use candle_core::Module;
use candle_nn::{VarBuilder, VarMap};

/// `torch.optim.AdamW` in plain f64, written from the textbook form (bias-corrected moments),
/// independent of the kernel's operation order.
struct Reference {
    p: Vec<f64>,
    m: Vec<f64>,
    v: Vec<f64>,
    t: i32,
}

impl Reference {
    fn new(p: &[f32]) -> Self {
        let n = p.len();
        Self { p: p.iter().map(|&x| f64::from(x)).collect(), m: vec![0.0; n], v: vec![0.0; n], t: 0 }
    }

    fn step(&mut self, g: &[f64], lr: f64, c: &AdamWConfig) {
        self.t += 1;
        let (bc1, bc2) = (1.0 - c.beta1.powi(self.t), 1.0 - c.beta2.powi(self.t));
        for (i, &g) in g.iter().enumerate() {
            self.p[i] *= 1.0 - lr * c.weight_decay;
            self.m[i] = c.beta1 * self.m[i] + (1.0 - c.beta1) * g;
            self.v[i] = c.beta2 * self.v[i] + (1.0 - c.beta2) * g * g;
            let (m_hat, v_hat) = (self.m[i] / bc1, self.v[i] / bc2);
            self.p[i] -= lr * m_hat / (v_hat.sqrt() + c.eps);
        }
    }
}

fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

fn assert_close(got: &[f32], want: &[f64], rel: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let err = (f64::from(g) - w).abs();
        assert!(err <= rel * w.abs().max(1e-30), "{what}[{i}]: {g} vs {w} (rel {:.2e})", err / w.abs());
    }
}

/// Gradient of parameter `k` at step `s`: smooth, sign-changing values; parameter 2 gets tiny
/// gradients (so eps matters) and none at steps 1 and 2.
fn grad_values(k: usize, s: usize, n: usize) -> Option<Vec<f64>> {
    let scale = [1.0, 0.3, 2e-6][k];
    if k == 2 && (s == 1 || s == 2) {
        return None;
    }
    Some((0..n).map(|i| scale * (1.3 * i as f64 + 0.7 * s as f64 + k as f64).sin()).collect())
}

fn check_against_reference(tensor_ops: bool) {
    let dev = Device::Cpu;
    let cfg = AdamWConfig { weight_decay: 0.1, ..Default::default() };
    let mut vm = VarMap::new();
    let shapes: [&[usize]; 3] = [&[5], &[2, 3], &[4]];
    let names = ["a", "b", "c"];
    let mut refs = Vec::new();
    for (k, (name, shape)) in names.iter().zip(shapes).enumerate() {
        let n: usize = shape.iter().product();
        let init: Vec<f32> = (0..n).map(|i| 0.5 - 0.37 * i as f32 + k as f32).collect();
        let t = vm.get(shape, name, candle_nn::Init::Const(0.0), DType::F32, &dev).unwrap();
        vm.set_one(name, Tensor::from_vec(init.clone(), shape, &dev).unwrap()).unwrap();
        assert_eq!(values(&t), init);
        refs.push(Reference::new(&init));
    }
    let mut opt = AdamW::build(&vm, cfg, tensor_ops).unwrap();
    assert_eq!(opt.params().iter().map(|p| p.0.as_str()).collect::<Vec<_>>(), names);
    let lrs = [0.01, 0.05, 0.002, 0.03, 0.1];
    for (s, &lr) in lrs.iter().enumerate() {
        let mut grads = GradStore::default();
        for (k, (_, p)) in opt.params().iter().enumerate() {
            if let Some(g) = grad_values(k, s, p.elem_count()) {
                let g32: Vec<f32> = g.iter().map(|&x| x as f32).collect();
                // The reference sees the same (f32-rounded) gradient.
                let g64: Vec<f64> = g32.iter().map(|&x| f64::from(x)).collect();
                refs[k].step(&g64, lr, &cfg);
                grads.insert(p.as_tensor(), Tensor::from_vec(g32, p.shape(), &dev).unwrap());
            }
        }
        opt.step(&grads, lr).unwrap();
        for (k, (name, p)) in opt.params().iter().enumerate() {
            assert_close(&values(p.as_tensor()), &refs[k].p, 1e-6, &format!("step {s} {name}"));
        }
    }
    assert_eq!(opt.step_count(), 5);
    let state = opt.state_tensors().unwrap();
    for (k, name) in names.iter().enumerate() {
        assert_close(&values(&state[&format!("exp_avg.{name}")]), &refs[k].m, 1e-5, "exp_avg");
        assert_close(&values(&state[&format!("exp_avg_sq.{name}")]), &refs[k].v, 1e-5, "exp_avg_sq");
        let steps = state[&format!("step.{name}")].to_vec1::<i64>().unwrap();
        assert_eq!(steps, vec![refs[k].t as i64], "{name}");
    }
    assert_eq!(state["step"].to_vec1::<i64>().unwrap(), vec![5]);
    assert_eq!(state.len(), 3 * 3 + 1);
}

#[test]
fn fused_cpu_step_matches_torch_reference() {
    check_against_reference(false);
}

#[test]
fn tensor_op_step_matches_torch_reference() {
    check_against_reference(true);
}

#[test]
fn fused_kernel_chunks_match_single_pass() {
    // Above CHUNK the kernel runs in parallel chunks; the result must equal the serial loop.
    let n = 2 * CHUNK + 123;
    let g: Vec<f32> = (0..n).map(|i| ((i % 97) as f32 - 48.0) / 10.0).collect();
    let c = Coeffs::new(&AdamWConfig::default(), 0.01, 3);
    let (mut p1, mut m1, mut v1) = (vec![1.0f32; n], vec![0.1f32; n], vec![0.2f32; n]);
    let (mut p2, mut m2, mut v2) = (p1.clone(), m1.clone(), v1.clone());
    fused_update(&mut p1, &g, &mut m1, &mut v1, &c);
    for i in (0..n).step_by(CHUNK / 2) {
        let j = (i + CHUNK / 2).min(n);
        fused_update(&mut p2[i..j], &g[i..j], &mut m2[i..j], &mut v2[i..j], &c);
    }
    assert!(p1 == p2 && m1 == m2 && v1 == v2);
}

#[test]
fn reduces_a_quadratic_loss() {
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
    let lin = candle_nn::linear(4, 2, vb.pp("fc")).unwrap();
    let x = Tensor::from_vec((0..32).map(|i| (i as f32 * 0.37).sin()).collect(), (8, 4), &dev).unwrap();
    let target = Tensor::from_vec((0..16).map(|i| (i as f32 * 0.11).cos()).collect(), (8, 2), &dev).unwrap();
    let loss = || lin.forward(&x).unwrap().sub(&target).unwrap().sqr().unwrap().mean_all().unwrap();
    let mut opt = AdamW::new(&vm, AdamWConfig { weight_decay: 0.0, ..Default::default() }).unwrap();
    let first = loss().to_scalar::<f32>().unwrap();
    for _ in 0..300 {
        let grads = loss().backward().unwrap();
        opt.step(&grads, 0.05).unwrap();
    }
    let last = loss().to_scalar::<f32>().unwrap();
    // The best linear fit of 8 points is far from zero loss, but far below the start.
    assert!(last < 0.5 * first && last.is_finite(), "{first} -> {last}");
}

#[test]
fn running_stats_are_not_parameters_and_no_grad_means_no_change() {
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
    let _bn = candle_nn::batch_norm(3, candle_nn::BatchNormConfig::default(), vb.pp("bn")).unwrap();
    let _fc = candle_nn::linear(3, 3, vb.pp("fc")).unwrap();
    let mut opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    let names: Vec<&str> = opt.params().iter().map(|p| p.0.as_str()).collect();
    assert_eq!(names, ["bn.bias", "bn.weight", "fc.bias", "fc.weight"]);
    // An empty GradStore: nothing moves, not even by weight decay.
    let before: Vec<Vec<f32>> = opt.params().iter().map(|p| values(p.1.as_tensor())).collect();
    opt.step(&GradStore::default(), 0.01).unwrap();
    let after: Vec<Vec<f32>> = opt.params().iter().map(|p| values(p.1.as_tensor())).collect();
    assert_eq!(before, after);
    assert_eq!(opt.step_count(), 1);
    assert!(opt.step(&GradStore::default(), f64::NAN).is_err());
    // A gradient of the wrong shape is refused before anything moves.
    let mut grads = GradStore::default();
    for (_, p) in opt.params() {
        grads.insert(p.as_tensor(), p.ones_like().unwrap());
    }
    let fc_w = opt.params()[3].1.as_tensor().clone();
    grads.insert(&fc_w, Tensor::ones(9, DType::F32, &dev).unwrap());
    let e = opt.step(&grads, 0.01).unwrap_err().to_string();
    assert!(e.contains("adamw: gradient of fc.weight is f32 [9], the parameter f32 [3, 3]"), "{e}");
    let after_err: Vec<Vec<f32>> = opt.params().iter().map(|p| values(p.1.as_tensor())).collect();
    assert_eq!(before, after_err);
    assert_eq!(opt.step_count(), 1);
}

#[test]
fn state_roundtrip_and_load_errors() {
    let dev = Device::Cpu;
    let vm = VarMap::new();
    vm.get((2, 2), "w", candle_nn::Init::Const(1.0), DType::F32, &dev).unwrap();
    vm.get(3, "b", candle_nn::Init::Const(0.5), DType::F32, &dev).unwrap();
    let mut opt = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    let mut grads = GradStore::default();
    for (_, p) in opt.params() {
        grads.insert(p.as_tensor(), p.ones_like().unwrap());
    }
    opt.step(&grads, 0.01).unwrap();
    let state = opt.state_tensors().unwrap();

    let mut other = AdamW::new(&vm, AdamWConfig::default()).unwrap();
    other.load_state(&state).unwrap();
    assert_eq!(other.step_count(), 1);
    let again = other.state_tensors().unwrap();
    for (k, t) in &state {
        assert_eq!(
            t.to_dtype(DType::F64).unwrap().flatten_all().unwrap().to_vec1::<f64>().unwrap(),
            again[k].to_dtype(DType::F64).unwrap().flatten_all().unwrap().to_vec1::<f64>().unwrap(),
            "{k}"
        );
    }

    let mut err = |s: &HashMap<String, Tensor>| other.load_state(s).unwrap_err().to_string();
    let mut s = state.clone();
    s.remove("exp_avg_sq.w");
    assert_eq!(err(&s), "optimizer state: missing tensor exp_avg_sq.w");
    let mut s = state.clone();
    s.insert("exp_avg.w".into(), Tensor::zeros((4, 1), DType::F32, &dev).unwrap());
    assert_eq!(err(&s), "optimizer state: tensor exp_avg.w has shape [4, 1], the model expects [2, 2]");
    let mut s = state.clone();
    s.insert("exp_avg.b".into(), Tensor::zeros(3, DType::F64, &dev).unwrap());
    assert_eq!(err(&s), "optimizer state: tensor exp_avg.b has dtype f64, the model expects f32");
    let mut s = state.clone();
    s.insert("exp_avg.gone".into(), Tensor::zeros(3, DType::F32, &dev).unwrap());
    assert_eq!(err(&s), "optimizer state: unexpected tensor exp_avg.gone (the model has no such variable)");
    let mut s = state.clone();
    s.insert("step".into(), Tensor::new(&[-3i64], &dev).unwrap());
    assert_eq!(err(&s), "optimizer state: tensor step: negative step count -3");
    // Failed loads changed nothing.
    assert_eq!(other.step_count(), 1);
}

#[test]
fn config_validation_and_serde() {
    assert_eq!(AdamWConfig::default().validate(), Ok(()));
    let e = AdamWConfig { beta2: 1.0, ..Default::default() }.validate().unwrap_err();
    assert_eq!(e.to_string(), "invalid adamw.beta2 = 1: needs 0 <= beta2 < 1");
    let e = AdamWConfig { lr: -1.0, ..Default::default() }.validate().unwrap_err();
    assert_eq!(e.field, "adamw.lr");
    let e = AdamWConfig { weight_decay: f64::INFINITY, ..Default::default() }.validate().unwrap_err();
    assert_eq!(e.field, "adamw.weight_decay");
    let vm = VarMap::new();
    let msg = AdamW::new(&vm, AdamWConfig { eps: -1.0, ..Default::default() }).err().unwrap().to_string();
    assert!(msg.contains("adamw.eps"), "{msg}");
    let c: AdamWConfig = serde_json::from_str(r#"{"weight_decay": 0.05}"#).unwrap();
    assert_eq!(c, AdamWConfig { weight_decay: 0.05, ..Default::default() });
    assert!(serde_json::from_str::<AdamWConfig>(r#"{"amsgrad": true}"#).is_err());
}

/// ms per AdamW step on ~10M parameters in ~300 tensors, both paths:
/// `cargo test -p frnet --lib adamw_step_timing -- --ignored --nocapture`.
#[test]
#[ignore = "timing, run by hand"]
fn adamw_step_timing() {
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let mut shapes: Vec<Vec<usize>> = vec![vec![128, 128, 3, 3]; 66];
    shapes.extend(vec![vec![64, 64, 3, 3]; 10]);
    shapes.extend(vec![vec![128]; 230]);
    for (i, s) in shapes.iter().enumerate() {
        vm.get(
            s.as_slice(),
            &format!("p{i:03}"),
            candle_nn::Init::Randn { mean: 0.0, stdev: 0.1 },
            DType::F32,
            &dev,
        )
        .unwrap();
    }
    let total: usize = vm.all_vars().iter().map(|v| v.elem_count()).sum();
    for tensor_ops in [false, true] {
        let mut opt = AdamW::build(&vm, AdamWConfig::default(), tensor_ops).unwrap();
        let mut grads = GradStore::default();
        for (_, p) in opt.params() {
            grads.insert(p.as_tensor(), p.randn_like(0.0, 1.0).unwrap());
        }
        let mut ms = Vec::new();
        for _ in 0..7 {
            let t0 = std::time::Instant::now();
            opt.step(&grads, 0.01).unwrap();
            ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        let mut norm_ms = Vec::new();
        let mut norm = 0.0;
        for _ in 0..7 {
            let t0 = std::time::Instant::now();
            norm = super::super::grad_norm(&grads, opt.params()).unwrap();
            norm_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        norm_ms.sort_by(f64::total_cmp);
        let norm_ms = norm_ms[3];
        ms.sort_by(f64::total_cmp);
        println!(
            "adamw {} path: {total} params in {} tensors, median {:.1} ms/step (min {:.1}, max {:.1}); \
             grad_norm median {norm_ms:.1} ms (norm {norm:.1}); {} rayon threads",
            if tensor_ops { "tensor-op" } else { "fused host" },
            shapes.len(),
            ms[3],
            ms[0],
            ms[6],
            rayon::current_num_threads()
        );
    }
}
