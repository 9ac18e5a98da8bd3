//! The shifted-GEMM convolution against a direct-loop f64 reference, candle's own conv2d and
//! central finite differences.

use candle_core::{DType, Device, Tensor, Var};

use super::*;

const DEV: Device = Device::Cpu;

#[derive(Debug, Clone, Copy)]
struct Case {
    b: usize,
    cin: usize,
    cout: usize,
    h: usize,
    w: usize,
    k: usize,
    s: usize,
    p: usize,
}

impl Case {
    fn out(&self) -> (usize, usize) {
        ((self.h + 2 * self.p - self.k) / self.s + 1, (self.w + 2 * self.p - self.k) / self.s + 1)
    }
}

/// Direct loops in f64: the output, and `dx`, `dW` of `sum(y · gy)`.
fn reference(x: &[f64], wt: &[f64], gy: &[f64], c: &Case) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (ho, wo) = c.out();
    let mut y = vec![0.0; c.b * c.cout * ho * wo];
    let mut dx = vec![0.0; x.len()];
    let mut dw = vec![0.0; wt.len()];
    for b in 0..c.b {
        for o in 0..c.cout {
            for oy in 0..ho {
                for ox in 0..wo {
                    let yi = ((b * c.cout + o) * ho + oy) * wo + ox;
                    for ci in 0..c.cin {
                        for ky in 0..c.k {
                            for kx in 0..c.k {
                                let iy = (oy * c.s + ky) as isize - c.p as isize;
                                let ix = (ox * c.s + kx) as isize - c.p as isize;
                                if iy < 0 || ix < 0 || iy >= c.h as isize || ix >= c.w as isize {
                                    continue;
                                }
                                let xi = ((b * c.cin + ci) * c.h + iy as usize) * c.w + ix as usize;
                                let wi = ((o * c.cin + ci) * c.k + ky) * c.k + kx;
                                y[yi] += wt[wi] * x[xi];
                                dx[xi] += wt[wi] * gy[yi];
                                dw[wi] += x[xi] * gy[yi];
                            }
                        }
                    }
                }
            }
        }
    }
    (y, dx, dw)
}

fn randn(shape: &[usize]) -> Tensor {
    Tensor::randn(0f64, 1.0, shape, &DEV).unwrap()
}

fn values(t: &Tensor) -> Vec<f64> {
    t.to_dtype(DType::F64).unwrap().flatten_all().unwrap().to_vec1().unwrap()
}

/// max |a − b| / max |b|.
fn rel(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0f64, |m, v| m.max(v.abs())).max(1e-300);
    a.iter().zip(b).fold(0f64, |m, (p, q)| m.max((p - q).abs())) / scale
}

/// Every k ∈ {1..5}, stride 1–3, padding 0, k/2 and k, over odd, even and tiny images (down to
/// 1×1, and smaller than the kernel where padding allows), plus two wide images that split into
/// several tasks per direction.
fn cases() -> Vec<Case> {
    let mut out = Vec::new();
    for k in [1, 2, 3, 5] {
        for s in [1, 2, 3] {
            let mut pads = vec![0, k / 2, k];
            pads.dedup();
            for p in pads {
                for (h, w) in [(1, 1), (2, 3), (5, 7), (6, 8), (7, 4)] {
                    if h + 2 * p >= k && w + 2 * p >= k {
                        out.push(Case { b: 2, cin: 3, cout: 4, h, w, k, s, p });
                    }
                }
            }
        }
    }
    out.push(Case { b: 1, cin: 5, cout: 6, h: 40, w: 600, k: 3, s: 1, p: 1 });
    out.push(Case { b: 2, cin: 6, cout: 5, h: 41, w: 301, k: 3, s: 2, p: 1 });
    out
}

#[test]
fn matches_direct_loops_and_candle_f64() {
    for c in cases() {
        let (ho, wo) = c.out();
        let x = Var::from_tensor(&randn(&[c.b, c.cin, c.h, c.w])).unwrap();
        let wt = Var::from_tensor(&randn(&[c.cout, c.cin, c.k, c.k])).unwrap();
        let gy = randn(&[c.b, c.cout, ho, wo]);
        let (ry, rdx, rdw) = reference(&values(&x), &values(&wt), &values(&gy), &c);

        let y = conv2d(&x, &wt, c.s, c.p).unwrap();
        assert_eq!(y.dims(), &[c.b, c.cout, ho, wo], "{c:?}");
        let grads = (&y * &gy).unwrap().sum_all().unwrap().backward().unwrap();
        let (dx, dw) = (grads.get(&x).unwrap(), grads.get(&wt).unwrap());
        for (what, got, want) in [("y", &y, &ry), ("dx", dx, &rdx), ("dW", dw, &rdw)] {
            let e = rel(&values(got), want);
            assert!(e <= 1e-10, "{c:?}: {what} differs from the direct loops by {e:e}");
        }
        // The plain kernels are what the backward runs; check them directly too.
        let dx2 = conv2d_grad_input(&gy, &wt, (c.h, c.w), c.s, c.p).unwrap();
        let dw2 = conv2d_grad_weight(&x, &gy, c.k, c.s, c.p).unwrap();
        assert_eq!(values(&dx2), values(dx));
        assert_eq!(values(&dw2), values(dw));

        // candle's conv2d: the forward always, its backward at stride 1 (at stride > 1 it
        // errors or panics on many of these sizes; the direct loops cover those).
        let stock = x.conv2d(&wt, c.p, c.s, 1, 1).unwrap();
        let e = rel(&values(&y), &values(&stock));
        assert!(e <= 1e-10, "{c:?}: y differs from candle by {e:e}");
        if c.s == 1 {
            let sg = (&stock * &gy).unwrap().sum_all().unwrap().backward().unwrap();
            let ex = rel(&values(dx), &values(sg.get(&x).unwrap()));
            let ew = rel(&values(dw), &values(sg.get(&wt).unwrap()));
            assert!(ex <= 1e-10 && ew <= 1e-10, "{c:?}: gradients differ from candle by {ex:e}, {ew:e}");
        }
    }
}

#[test]
fn gradients_match_finite_differences() {
    for c in [
        Case { b: 1, cin: 2, cout: 3, h: 5, w: 7, k: 3, s: 2, p: 1 },
        Case { b: 2, cin: 3, cout: 2, h: 4, w: 5, k: 3, s: 1, p: 1 },
        Case { b: 1, cin: 2, cout: 2, h: 5, w: 5, k: 1, s: 2, p: 0 },
        Case { b: 1, cin: 2, cout: 3, h: 6, w: 5, k: 4, s: 3, p: 2 },
    ] {
        let x = randn(&[c.b, c.cin, c.h, c.w]);
        let wt = randn(&[c.cout, c.cin, c.k, c.k]);
        crate::ops::tests::check_grad(&x, &|t| conv2d(t, &wt, c.s, c.p).unwrap());
        crate::ops::tests::check_grad(&wt, &|t| conv2d(&x, t, c.s, c.p).unwrap());
    }
}

/// The f32 path (gemm's f32 kernels) against the f64 one at the model's layer size.
#[test]
fn f32_matches_f64() {
    for s in [1, 2] {
        let c = Case { b: 1, cin: 128, cout: 128, h: 32, w: 64, k: 3, s, p: 1 };
        let (ho, wo) = c.out();
        let x = randn(&[c.b, c.cin, c.h, c.w]);
        let wt = (randn(&[c.cout, c.cin, c.k, c.k]) * 0.03).unwrap();
        let gy = randn(&[c.b, c.cout, ho, wo]);
        let f = |t: &Tensor| t.to_dtype(DType::F32).unwrap();
        let pairs = [
            (conv2d(&f(&x), &f(&wt), s, 1).unwrap(), conv2d(&x, &wt, s, 1).unwrap()),
            (
                conv2d_grad_input(&f(&gy), &f(&wt), (c.h, c.w), s, 1).unwrap(),
                conv2d_grad_input(&gy, &wt, (c.h, c.w), s, 1).unwrap(),
            ),
            (
                conv2d_grad_weight(&f(&x), &f(&gy), 3, s, 1).unwrap(),
                conv2d_grad_weight(&x, &gy, 3, s, 1).unwrap(),
            ),
        ];
        for (what, (a, b)) in ["y", "dx", "dW"].iter().zip(pairs) {
            assert_eq!(a.dtype(), DType::F32);
            let e = rel(&values(&a), &values(&b));
            assert!(e <= 1e-5, "stride {s}: f32 {what} differs from f64 by {e:e}");
        }
    }
}

#[test]
fn strided_views_are_accepted() {
    let x = randn(&[2, 3, 7, 5]).transpose(2, 3).unwrap();
    let wt = randn(&[4, 3, 3, 3]);
    let a = conv2d(&x, &wt, 2, 1).unwrap();
    let b = conv2d(&x.contiguous().unwrap(), &wt, 2, 1).unwrap();
    assert_eq!(values(&a), values(&b));
}

#[test]
fn bad_inputs_are_errors() {
    let x = randn(&[1, 3, 5, 5]);
    let wt = randn(&[4, 3, 3, 3]);
    let f32x = x.to_dtype(DType::F32).unwrap();
    let errors = [
        ("rank-3 x", conv2d(&x.squeeze(0).unwrap(), &wt, 1, 1)),
        ("rank-3 weight", conv2d(&x, &randn(&[4, 3, 9]), 1, 1)),
        ("channel mismatch", conv2d(&x, &randn(&[4, 2, 3, 3]), 1, 1)),
        ("non-square kernel", conv2d(&x, &randn(&[4, 3, 3, 1]), 1, 1)),
        ("empty output", conv2d(&x, &randn(&[4, 3, 7, 7]), 1, 0)),
        ("stride 0", conv2d(&x, &wt, 0, 1)),
        ("dtype mismatch", conv2d(&f32x, &wt, 1, 1)),
        ("integer dtype", conv2d(&x.to_dtype(DType::U32).unwrap(), &wt.to_dtype(DType::U32).unwrap(), 1, 1)),
        ("f16", conv2d(&x.to_dtype(DType::F16).unwrap(), &wt.to_dtype(DType::F16).unwrap(), 1, 1)),
        ("grad_input size", conv2d_grad_input(&randn(&[1, 4, 4, 5]), &wt, (5, 5), 1, 1)),
        ("grad_input channels", conv2d_grad_input(&randn(&[1, 3, 5, 5]), &wt, (5, 5), 1, 1)),
        ("grad_weight size", conv2d_grad_weight(&x, &randn(&[1, 4, 3, 3]), 3, 1, 1)),
        ("grad_weight batch", conv2d_grad_weight(&x, &randn(&[2, 4, 5, 5]), 3, 1, 1)),
    ];
    for (what, r) in errors {
        assert!(r.is_err(), "{what}: expected an error");
    }
}
