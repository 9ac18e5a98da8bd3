//! The CPU loops of the fused BatchNorm, on contiguous `[outer, C, inner]` data.
//!
//! Two layouts matter: images (`inner` = H·W, a channel plane is contiguous per outer index, so
//! reductions run in parallel over channels) and point features (`inner` = 1, a row holds every
//! channel, so reductions run over fixed row blocks with per-block accumulators, reduced in block
//! order so the sums do not depend on the thread count). The activation and the residual are
//! const generics so that each combination compiles to its own branch-free loop.

use candle_core::WithDType;
use rayon::prelude::*;

pub(super) const NONE: u8 = 0;
pub(super) const RELU: u8 = 1;
pub(super) const HSWISH: u8 = 2;
pub(super) const SIGMOID: u8 = 3;

/// Elements per rayon task in the elementwise passes.
const TASK_ELEMS: usize = 1 << 15;
/// Row blocks of the point-layout reductions: at most this many, each at least `MIN_BLOCK_ROWS`.
const MAX_BLOCKS: usize = 64;
const MIN_BLOCK_ROWS: usize = 64;

/// f32 or f64, with the few operations the loops need.
pub(super) trait Real: WithDType {
    fn exp(self) -> Self;
}

impl Real for f32 {
    fn exp(self) -> Self {
        f32::exp(self)
    }
}

impl Real for f64 {
    fn exp(self) -> Self {
        f64::exp(self)
    }
}

/// The contiguous view `[outer, c, inner]` of a tensor with channels on dim 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Dims {
    pub outer: usize,
    pub c: usize,
    pub inner: usize,
}

impl Dims {
    pub fn numel(&self) -> usize {
        self.outer * self.c * self.inner
    }

    /// Elements per channel, the `n` of the statistics.
    pub fn per_channel(&self) -> usize {
        self.outer * self.inner
    }

    fn rows(&self) -> bool {
        self.inner == 1
    }

    fn block_rows(&self) -> usize {
        self.outer.div_ceil(MAX_BLOCKS).max(MIN_BLOCK_ROWS)
    }
}

/// A per-channel parameter: one value for a whole plane, or a row's slice indexed by channel.
trait Chan<T>: Copy {
    fn at(self, i: usize) -> T;
}

#[derive(Clone, Copy)]
struct Bcast<T>(T);

impl<T: Copy> Chan<T> for Bcast<T> {
    #[inline(always)]
    fn at(self, _: usize) -> T {
        self.0
    }
}

impl<T: Copy> Chan<T> for &[T] {
    #[inline(always)]
    fn at(self, i: usize) -> T {
        self[i]
    }
}

#[inline(always)]
fn act<T: Real, const A: u8>(z: T) -> T {
    let zero = T::zero();
    match A {
        RELU => {
            if z > zero {
                z
            } else {
                zero
            }
        }
        HSWISH => z * (hsig_clamped(z) * T::from_f64(1.0 / 6.0)),
        SIGMOID => T::one() / (T::one() + (zero - z).exp()),
        _ => z,
    }
}

/// `clamp(z + 3, 0, 6)`.
#[inline(always)]
fn hsig_clamped<T: Real>(z: T) -> T {
    let t = z + T::from_f64(3.0);
    let six = T::from_f64(6.0);
    if t < T::zero() {
        T::zero()
    } else if t > six {
        six
    } else {
        t
    }
}

/// `dL/dz` from `dy`; `aux` is the output `y` for ReLU and sigmoid, the residual for HSwish
/// (which recomputes `z` from `x`), unused otherwise.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn dz<T: Real, const A: u8, const RES: bool>(x: T, aux: T, dy: T, mu: T, s: T, b: T) -> T {
    let zero = T::zero();
    match A {
        RELU => {
            if aux > zero {
                dy
            } else {
                zero
            }
        }
        SIGMOID => dy * aux * (T::one() - aux),
        HSWISH => {
            let mut z = (x - mu) * s + b;
            if RES {
                z += aux;
            }
            let sixth = T::from_f64(1.0 / 6.0);
            let mut g = hsig_clamped(z) * sixth;
            if z > T::from_f64(-3.0) && z < T::from_f64(3.0) {
                g += z * sixth;
            }
            dy * g
        }
        _ => dy,
    }
}

/// Where a segment of the flat data lies and which channels it covers.
#[derive(Clone, Copy)]
enum Seg {
    /// One channel plane of `inner` elements.
    Plane { ch: usize, start: usize },
    /// One point row of `c` elements.
    Row { start: usize },
}

/// Runs `f` over every segment in parallel with the matching slices of `a` (and `b`).
fn map_segments<T: Send>(
    a: &mut [T],
    b: Option<&mut [T]>,
    d: Dims,
    f: impl Fn(Seg, &mut [T], Option<&mut [T]>) + Sync,
) {
    let seg = if d.rows() { d.c } else { d.inner };
    if seg == 0 || a.is_empty() {
        return;
    }
    let per_task = (TASK_ELEMS / seg).max(1);
    let run = |t: usize, ca: &mut [T], mut cb: Option<&mut [T]>| {
        for k in 0..ca.len() / seg {
            let p = t * per_task + k;
            let s = if d.rows() {
                Seg::Row { start: p * d.c }
            } else {
                Seg::Plane { ch: p % d.c, start: p * seg }
            };
            let sb = cb.as_deref_mut().map(|b| &mut b[k * seg..(k + 1) * seg]);
            f(s, &mut ca[k * seg..(k + 1) * seg], sb);
        }
    };
    match b {
        None => a.par_chunks_mut(per_task * seg).enumerate().for_each(|(t, ca)| run(t, ca, None)),
        Some(b) => a
            .par_chunks_mut(per_task * seg)
            .zip(b.par_chunks_mut(per_task * seg))
            .enumerate()
            .for_each(|(t, (ca, cb))| run(t, ca, Some(cb))),
    }
}

/// Sums of two per-element quantities of `(a[i], b[i], c[i])`, in eight f64 lanes so the adds
/// need not wait on each other.
#[inline(always)]
fn sum_lanes<T: Copy>(a: &[T], b: &[T], c: &[T], f: impl Fn(T, T, T) -> (f64, f64)) -> (f64, f64) {
    let (mut s, mut q) = ([0f64; 8], [0f64; 8]);
    let (ca, cb, cc) = (a.chunks_exact(8), b.chunks_exact(8), c.chunks_exact(8));
    let (ta, tb, tc) = (ca.remainder(), cb.remainder(), cc.remainder());
    for ((a, b), c) in ca.zip(cb).zip(cc) {
        for l in 0..8 {
            let (p, r) = f(a[l], b[l], c[l]);
            s[l] += p;
            q[l] += r;
        }
    }
    for ((&a, &b), &c) in ta.iter().zip(tb).zip(tc) {
        let (p, r) = f(a, b, c);
        s[0] += p;
        q[0] += r;
    }
    (s.iter().sum(), q.iter().sum())
}

/// Per-channel sums of two quantities: `plane(ch, start)` sums one channel plane, `row(start,
/// s1, s2)` adds one point row into per-channel accumulators.
fn channel_sums(
    d: Dims,
    plane: impl Fn(usize, usize) -> (f64, f64) + Sync,
    row: impl Fn(usize, &mut [f64], &mut [f64]) + Sync,
) -> (Vec<f64>, Vec<f64>) {
    if d.rows() {
        let rows = d.block_rows();
        let blocks: Vec<(Vec<f64>, Vec<f64>)> = (0..d.outer.div_ceil(rows))
            .into_par_iter()
            .map(|blk| {
                let (mut s1, mut s2) = (vec![0f64; d.c], vec![0f64; d.c]);
                for r in blk * rows..((blk + 1) * rows).min(d.outer) {
                    row(r * d.c, &mut s1, &mut s2);
                }
                (s1, s2)
            })
            .collect();
        let (mut s1, mut s2) = (vec![0f64; d.c], vec![0f64; d.c]);
        for (b1, b2) in blocks {
            s1.iter_mut().zip(b1).for_each(|(s, v)| *s += v);
            s2.iter_mut().zip(b2).for_each(|(s, v)| *s += v);
        }
        (s1, s2)
    } else {
        (0..d.c)
            .into_par_iter()
            .map(|ch| {
                (0..d.outer).fold((0.0, 0.0), |(a, b), o| {
                    let (p, q) = plane(ch, (o * d.c + ch) * d.inner);
                    (a + p, b + q)
                })
            })
            .unzip()
    }
}

/// Batch mean and biased variance per channel, as shifted sums in f64 (shift = the channel's
/// first value, so the sums stay small for data far from zero).
pub(super) fn moments<T: Real>(x: &[T], d: Dims) -> (Vec<f64>, Vec<f64>) {
    let n = d.per_channel();
    if n == 0 {
        return (vec![0.0; d.c], vec![0.0; d.c]);
    }
    let k: Vec<f64> = (0..d.c).map(|ch| x[ch * d.inner].to_f64()).collect();
    let (s1, s2) = channel_sums(
        d,
        |ch, start| {
            let (kc, p) = (k[ch], &x[start..start + d.inner]);
            sum_lanes(p, p, p, |v, _, _| {
                let v = v.to_f64() - kc;
                (v, v * v)
            })
        },
        |start, s1, s2| {
            let p = &x[start..start + d.c];
            for j in 0..d.c {
                let v = p[j].to_f64() - k[j];
                s1[j] += v;
                s2[j] += v * v;
            }
        },
    );
    let nf = n as f64;
    let mean = (0..d.c).map(|j| k[j] + s1[j] / nf).collect();
    let var = (0..d.c).map(|j| ((s2[j] - s1[j] * s1[j] / nf) / nf).max(0.0)).collect();
    (mean, var)
}

/// Per-channel parameters in the data's dtype: mean, scale = weight·invstd, bias, invstd.
pub(super) struct Params<T> {
    pub mu: Vec<T>,
    pub s: Vec<T>,
    pub b: Vec<T>,
    pub istd: Vec<T>,
}

/// `y = act((x − μ)·s + b [+ r])`.
pub(super) fn forward<T: Real, const A: u8>(x: &[T], r: Option<&[T]>, d: Dims, p: &Params<T>) -> Vec<T> {
    let mut out = vec![T::zero(); d.numel()];
    map_segments(&mut out, None, d, |seg, o, _| {
        let (start, n) = match seg {
            Seg::Plane { start, .. } | Seg::Row { start } => (start, o.len()),
        };
        let (x, r) = (&x[start..start + n], r.map(|r| &r[start..start + n]));
        match seg {
            Seg::Plane { ch, .. } => {
                fwd_seg::<T, A, _>(x, r, o, Bcast(p.mu[ch]), Bcast(p.s[ch]), Bcast(p.b[ch]))
            }
            Seg::Row { .. } => fwd_seg::<T, A, _>(x, r, o, &p.mu[..n], &p.s[..n], &p.b[..n]),
        }
    });
    out
}

#[inline(always)]
fn fwd_seg<T: Real, const A: u8, P: Chan<T>>(x: &[T], r: Option<&[T]>, o: &mut [T], mu: P, s: P, b: P) {
    match r {
        Some(r) => {
            for i in 0..o.len() {
                o[i] = act::<T, A>((x[i] - mu.at(i)) * s.at(i) + b.at(i) + r[i]);
            }
        }
        None => {
            for i in 0..o.len() {
                o[i] = act::<T, A>((x[i] - mu.at(i)) * s.at(i) + b.at(i));
            }
        }
    }
}

/// Backward pass 1: per channel `(Σ dz·x̂, Σ dz)`, i.e. `(dweight, dbias)`.
pub(super) fn grad_sums<T: Real, const A: u8, const RES: bool>(
    x: &[T],
    aux: &[T],
    dy: &[T],
    d: Dims,
    p: &Params<T>,
) -> (Vec<f64>, Vec<f64>) {
    channel_sums(
        d,
        |ch, start| {
            let n = d.inner;
            let (x, aux, dy) = (&x[start..start + n], &aux[start..start + n], &dy[start..start + n]);
            let (mu, s, b, istd) = (p.mu[ch], p.s[ch], p.b[ch], p.istd[ch]);
            sum_lanes(x, aux, dy, |x, aux, dy| {
                let g = dz::<T, A, RES>(x, aux, dy, mu, s, b);
                ((g * ((x - mu) * istd)).to_f64(), g.to_f64())
            })
        },
        |start, s1, s2| {
            let n = d.c;
            let (x, aux, dy) = (&x[start..start + n], &aux[start..start + n], &dy[start..start + n]);
            let (mu, s, b, istd) = (&p.mu[..n], &p.s[..n], &p.b[..n], &p.istd[..n]);
            for j in 0..n {
                let g = dz::<T, A, RES>(x[j], aux[j], dy[j], mu[j], s[j], b[j]);
                s1[j] += (g * ((x[j] - mu[j]) * istd[j])).to_f64();
                s2[j] += g.to_f64();
            }
        },
    )
}

/// Backward pass 2: `dx = s·(dz − m1 − x̂·m2)` (m1 = mean dz, m2 = mean dz·x̂ in training, zero
/// in evaluation), and `dz` itself after it when `want_dz` (the residual's gradient).
#[allow(clippy::too_many_arguments)]
pub(super) fn grad_input<T: Real, const A: u8, const RES: bool>(
    x: &[T],
    aux: &[T],
    dy: &[T],
    d: Dims,
    p: &Params<T>,
    m1: &[T],
    m2: &[T],
    want_dz: bool,
) -> Vec<T> {
    let numel = d.numel();
    let mut out = vec![T::zero(); if want_dz { 2 * numel } else { numel }];
    let (dx, dzs) = out.split_at_mut(numel);
    let dzs = if want_dz { Some(dzs) } else { None };
    map_segments(dx, dzs, d, |seg, o, o2| {
        let n = o.len();
        let start = match seg {
            Seg::Plane { start, .. } | Seg::Row { start } => start,
        };
        let (x, aux, dy) = (&x[start..start + n], &aux[start..start + n], &dy[start..start + n]);
        match seg {
            Seg::Plane { ch, .. } => {
                let c = |v: &[T]| Bcast(v[ch]);
                dx_seg::<T, A, RES, _>(
                    x,
                    aux,
                    dy,
                    o,
                    o2,
                    [c(&p.mu), c(&p.s), c(&p.b), c(&p.istd), c(m1), c(m2)],
                )
            }
            Seg::Row { .. } => dx_seg::<T, A, RES, _>(
                x,
                aux,
                dy,
                o,
                o2,
                [&p.mu[..n], &p.s[..n], &p.b[..n], &p.istd[..n], &m1[..n], &m2[..n]],
            ),
        }
    });
    out
}

#[inline(always)]
fn dx_seg<T: Real, const A: u8, const RES: bool, P: Chan<T>>(
    x: &[T],
    aux: &[T],
    dy: &[T],
    o: &mut [T],
    o2: Option<&mut [T]>,
    [mu, s, b, istd, m1, m2]: [P; 6],
) {
    let grad = |i: usize| {
        let g = dz::<T, A, RES>(x[i], aux[i], dy[i], mu.at(i), s.at(i), b.at(i));
        let xh = (x[i] - mu.at(i)) * istd.at(i);
        (s.at(i) * (g - m1.at(i) - xh * m2.at(i)), g)
    };
    match o2 {
        Some(o2) => {
            for i in 0..o.len() {
                (o[i], o2[i]) = grad(i);
            }
        }
        None => {
            for (i, o) in o.iter_mut().enumerate() {
                *o = grad(i).0;
            }
        }
    }
}
