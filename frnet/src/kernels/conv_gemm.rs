//! The three convolution kernels as sums of shifted GEMMs over a zero-padded, polyphase-split
//! copy of one image, so that no im2col buffer is ever built (cpu-performance.md "Convs").
//!
//! Stride `s` splits the padded image into phase images `P[φy][φx][c, i, j] = xpad[c, s·i + φy,
//! s·j + φx]`. Tap `(ky, kx)` then reads phase `(ky % s, kx % s)` shifted by `(ky / s, kx / s)`,
//! so each tap is one GEMM over a contiguous run of a phase plane whose rows are `wq` wide; the
//! `wq − wo` extra columns per row are junk, dropped from outputs and zero in inputs. Stride 1
//! is the one-phase case. Work is split by hand over rayon tasks, each calling `gemm`
//! single-threaded on a block it owns.

use candle_core::WithDType;
use gemm::Parallelism;
use rayon::prelude::*;

/// Wide columns (output pixels, junk included) per forward / input-gradient task: enough for
/// gemm to amortise its packing, few enough that the task's accumulator stays in L2.
const TASK_COLS: usize = 2048;

/// The sizes of one convolution call; built (and validated) by the public functions.
#[derive(Debug, Clone, Copy)]
pub(super) struct Geom {
    pub b: usize,
    pub cin: usize,
    pub cout: usize,
    pub h: usize,
    pub w: usize,
    pub k: usize,
    pub s: usize,
    pub p: usize,
    pub ho: usize,
    pub wo: usize,
}

/// How an image `[c, h, w]` is laid out as phase planes: `nph²` phases of `c` planes, each
/// `hq × wq` (plus a zero tail so the last row's shifted reads stay in bounds) and `plane` long.
#[derive(Debug, Clone, Copy)]
struct Split {
    s: usize,
    pad: usize,
    nph: usize,
    hq: usize,
    wq: usize,
    plane: usize,
}

impl Geom {
    /// Phases per axis that some tap reads (all `s` unless the kernel is smaller than the stride).
    fn nph(&self) -> usize {
        self.s.min(self.k)
    }

    /// The largest tap shift in phase coordinates.
    fn a(&self) -> usize {
        (self.k - 1) / self.s
    }

    /// The phase split of the padded input: exactly the rows and columns some output reads.
    fn input_split(&self) -> Split {
        let (a, nph) = (self.a(), self.nph());
        let (hq, wq) = (self.ho + a, self.wo + a);
        Split { s: self.s, pad: self.p, nph, hq, wq, plane: hq * wq + a }
    }

    /// Tap `t = ky·k + kx` → (phase index, row shift, column shift).
    fn tap(&self, t: usize) -> (usize, usize, usize) {
        let (ky, kx) = (t / self.k, t % self.k);
        ((ky % self.s) * self.nph() + kx % self.s, ky / self.s, kx / self.s)
    }
}

/// A raw output pointer shared by tasks that write disjoint elements.
#[derive(Clone, Copy)]
struct SharedMut<T>(*mut T);
// SAFETY: every use writes a set of elements no other task touches.
unsafe impl<T: Send> Send for SharedMut<T> {}
unsafe impl<T: Send> Sync for SharedMut<T> {}

impl<T> SharedMut<T> {
    /// A method (not field access) so closures capture the `Sync` wrapper, not the pointer.
    fn at(self, i: usize) -> *mut T {
        self.0.wrapping_add(i)
    }
}

/// A read-only matrix operand: pointer, row stride, column stride.
struct Mat<T> {
    ptr: *const T,
    rs: usize,
    cs: usize,
}

/// `dst [m×n] (+)= lhs [m×k] · rhs [k×n]`, single-threaded; `dst` is (pointer, row stride,
/// column stride).
///
/// # Safety
/// Every element the strides address must lie inside live allocations, and `dst` must not be
/// written by anyone else meanwhile.
unsafe fn gemm_into<T: WithDType>(
    (m, n, k): (usize, usize, usize),
    (dst, dst_rs, dst_cs): (*mut T, usize, usize),
    accumulate: bool,
    lhs: Mat<T>,
    rhs: Mat<T>,
) {
    gemm::gemm(
        m,
        n,
        k,
        dst,
        dst_cs as isize,
        dst_rs as isize,
        accumulate,
        lhs.ptr,
        lhs.cs as isize,
        lhs.rs as isize,
        rhs.ptr,
        rhs.cs as isize,
        rhs.rs as isize,
        T::one(),
        T::one(),
        false,
        false,
        false,
        Parallelism::None,
    )
}

/// `weight [O, C, k²]` → one contiguous matrix per tap, `[k², O, C]` (`[k², C, O]` transposed).
fn tap_matrices<T: WithDType>(wgt: &[T], g: &Geom, transpose: bool) -> Vec<T> {
    let kk = g.k * g.k;
    let mut out = vec![T::zero(); wgt.len()];
    for o in 0..g.cout {
        for c in 0..g.cin {
            for t in 0..kk {
                let at = if transpose { (t * g.cin + c) * g.cout + o } else { (t * g.cout + o) * g.cin + c };
                out[at] = wgt[(o * g.cin + c) * kk + t];
            }
        }
    }
    out
}

/// Writes the in-image entries of the phase planes of `src [c, h, w]` (read at offset `−pad`);
/// the rest keeps the zeros it was allocated with, which are the same for every image.
fn fill<T: WithDType>(dst: &mut [T], src: &[T], c: usize, (h, w): (usize, usize), sp: Split) {
    dst.par_chunks_mut(sp.plane).enumerate().for_each(|(idx, plane)| {
        let (ph, ch) = (idx / c, idx % c);
        let (fy, fx) = (ph / sp.nph, ph % sp.nph);
        let img = &src[ch * h * w..(ch + 1) * h * w];
        // Columns j whose source column s·j + fx − pad lies in [0, w).
        let j0 = sp.pad.saturating_sub(fx).div_ceil(sp.s);
        let j1 = (w + sp.pad).saturating_sub(fx).div_ceil(sp.s).min(sp.wq);
        if j0 >= j1 {
            return;
        }
        let x0 = sp.s * j0 + fx - sp.pad;
        for i in 0..sp.hq {
            let Some(y) = (sp.s * i + fy).checked_sub(sp.pad).filter(|&y| y < h) else { continue };
            let row = &img[y * w..(y + 1) * w];
            let out = &mut plane[i * sp.wq + j0..i * sp.wq + j1];
            if sp.s == 1 {
                out.copy_from_slice(&row[x0..x0 + out.len()]);
            } else {
                for (jj, o) in out.iter_mut().enumerate() {
                    *o = row[x0 + sp.s * jj];
                }
            }
        }
    });
}

/// The phase planes of successive same-size images: a reused buffer, or the image itself where
/// the split is the identity (stride 1, no padding, 1×1 kernel).
struct Planes<T> {
    buf: Vec<T>,
    sp: Split,
    c: usize,
    hw: (usize, usize),
}

impl<T: WithDType> Planes<T> {
    fn new(sp: Split, c: usize, hw: (usize, usize)) -> Self {
        let identity = sp.s == 1 && sp.pad == 0 && (sp.hq, sp.wq) == hw && sp.plane == hw.0 * hw.1;
        let buf = if identity { Vec::new() } else { vec![T::zero(); sp.nph * sp.nph * c * sp.plane] };
        Self { buf, sp, c, hw }
    }

    fn load<'a>(&'a mut self, src: &'a [T]) -> &'a [T] {
        if self.buf.is_empty() {
            return src;
        }
        fill(&mut self.buf, src, self.c, self.hw, self.sp);
        &self.buf
    }
}

/// Rows per task when `rows` rows of `width` wide columns are split into GEMM blocks.
fn rows_per_task(rows: usize, width: usize) -> usize {
    let by_size = (TASK_COLS / width.max(1)).max(1);
    // At least two tasks per thread, so a slow thread does not hold the others up.
    by_size.min(rows.div_ceil(2 * rayon::current_num_threads())).max(1)
}

/// `x [B, Cin, H, W]`, `weight [Cout, Cin, k, k]` → `[B, Cout, Ho, Wo]`.
pub(super) fn forward<T: WithDType>(x: &[T], wgt: &[T], g: &Geom) -> Vec<T> {
    let taps = tap_matrices(wgt, g, false);
    let sp = g.input_split();
    let mut planes = Planes::new(sp, g.cin, (g.h, g.w));
    let out_len = g.cout * g.ho * g.wo;
    let mut out = vec![T::zero(); g.b * out_len];
    let rows = rows_per_task(g.ho, sp.wq);
    for (xb, ob) in x.chunks_exact(g.cin * g.h * g.w).zip(out.chunks_exact_mut(out_len)) {
        let phases = planes.load(xb);
        let dst = SharedMut(ob.as_mut_ptr());
        (0..g.ho.div_ceil(rows)).into_par_iter().for_each(|blk| {
            let (i0, i1) = (blk * rows, ((blk + 1) * rows).min(g.ho));
            let n = (i1 - i0) * sp.wq;
            let mut acc = vec![T::zero(); g.cout * n];
            for t in 0..g.k * g.k {
                let (ph, ay, ax) = g.tap(t);
                let rhs = &phases[ph * g.cin * sp.plane + (i0 + ay) * sp.wq + ax..];
                // SAFETY: rows i0+ay .. i1+ay (+ax ≤ a columns) of each plane end within
                // hq·wq + a = plane; `acc` is this task's own.
                unsafe {
                    gemm_into(
                        (g.cout, n, g.cin),
                        (acc.as_mut_ptr(), n, 1),
                        t > 0,
                        Mat { ptr: taps[t * g.cout * g.cin..].as_ptr(), rs: g.cin, cs: 1 },
                        Mat { ptr: rhs.as_ptr(), rs: sp.plane, cs: 1 },
                    )
                };
            }
            for o in 0..g.cout {
                for i in i0..i1 {
                    let src = &acc[o * n + (i - i0) * sp.wq..][..g.wo];
                    // SAFETY: output rows i0..i1 belong to this task alone.
                    unsafe {
                        std::ptr::copy_nonoverlapping(src.as_ptr(), dst.at((o * g.ho + i) * g.wo), g.wo)
                    };
                }
            }
        });
    }
    out
}

/// `grad [B, Cout, Ho, Wo]`, `weight` → `dx [B, Cin, H, W]`: the gradient of each input phase
/// plane is a stride-1 correlation of the zero-padded grad with that phase's taps (transposed,
/// shifts reversed), scattered back into the image.
pub(super) fn grad_input<T: WithDType>(grad: &[T], wgt: &[T], g: &Geom) -> Vec<T> {
    let taps = tap_matrices(wgt, g, true);
    let (a, sp) = (g.a(), g.input_split());
    // grad zero-padded by `a` on every side, so every shifted read is a non-negative offset.
    let gs = {
        let (hq, wq) = (g.ho + 2 * a, g.wo + 2 * a);
        Split { s: 1, pad: a, nph: 1, hq, wq, plane: hq * wq + a }
    };
    let mut planes = Planes::new(gs, g.cout, (g.ho, g.wo));
    let in_len = g.cin * g.h * g.w;
    let mut dx = vec![T::zero(); g.b * in_len];
    // Tasks: (phase, block of phase rows that land inside the image). Phase rows past `hq`, or
    // phases no tap reads, get no gradient: those pixels reach no output.
    let mut jobs = Vec::new();
    for ph in 0..sp.nph * sp.nph {
        let fy = ph / sp.nph;
        let lo = g.p.saturating_sub(fy).div_ceil(g.s);
        let hi = (g.h + g.p).saturating_sub(fy).div_ceil(g.s).min(sp.hq);
        let rows = rows_per_task(hi.saturating_sub(lo), gs.wq);
        jobs.extend((lo..hi).step_by(rows).map(|i0| (ph, i0, (i0 + rows).min(hi))));
    }
    for (gb, db) in grad.chunks_exact(g.cout * g.ho * g.wo).zip(dx.chunks_exact_mut(in_len)) {
        let gpad = planes.load(gb);
        let dst = SharedMut(db.as_mut_ptr());
        jobs.par_iter().for_each(|&(ph, i0, i1)| {
            let n = (i1 - i0) * gs.wq;
            let mut acc = vec![T::zero(); g.cin * n];
            let mut first = true;
            for t in (0..g.k * g.k).filter(|&t| g.tap(t).0 == ph) {
                let (_, ay, ax) = g.tap(t);
                let rhs = &gpad[(i0 + a - ay) * gs.wq + a - ax..];
                // SAFETY: rows up to i1 + a ≤ ho + 2a (+ a − ax ≤ a columns) end within the
                // plane; `acc` is this task's own.
                unsafe {
                    gemm_into(
                        (g.cin, n, g.cout),
                        (acc.as_mut_ptr(), n, 1),
                        !first,
                        Mat { ptr: taps[t * g.cin * g.cout..].as_ptr(), rs: g.cout, cs: 1 },
                        Mat { ptr: rhs.as_ptr(), rs: gs.plane, cs: 1 },
                    )
                };
                first = false;
            }
            let (fy, fx) = (ph / sp.nph, ph % sp.nph);
            let j0 = g.p.saturating_sub(fx).div_ceil(g.s);
            let j1 = (g.w + g.p).saturating_sub(fx).div_ceil(g.s).min(sp.wq);
            for c in 0..g.cin {
                for i in i0..i1 {
                    let y = g.s * i + fy - g.p;
                    let src = &acc[c * n + (i - i0) * gs.wq..][..j1];
                    let row = (c * g.h + y) * g.w;
                    // SAFETY: pixel (y, s·j + fx − p) comes from phase `ph`, row i, column j
                    // only, and row i of this phase belongs to this task alone.
                    if g.s == 1 {
                        unsafe {
                            std::ptr::copy_nonoverlapping(src[j0..].as_ptr(), dst.at(row + j0 - g.p), j1 - j0)
                        };
                    } else {
                        for (j, &v) in src.iter().enumerate().skip(j0) {
                            unsafe { *dst.at(row + g.s * j + fx - g.p) = v };
                        }
                    }
                }
            }
        });
    }
    dx
}

/// `x [B, Cin, H, W]`, `grad [B, Cout, Ho, Wo]` → `dW [Cout, Cin, k, k]`. The reduction over
/// output pixels is long and the result small, so tasks split the pixels, each summing all taps
/// into its own partial `dW`. The grad goes pixel-major (channels last) so that gemm's
/// left operand is column-major and packs by plain copies, not transposes.
pub(super) fn grad_weight<T: WithDType>(x: &[T], grad: &[T], g: &Geom) -> Vec<T> {
    let (kk, sp) = (g.k * g.k, g.input_split());
    let mut planes = Planes::new(sp, g.cin, (g.h, g.w));
    // grad as [Ho·wq, Cout], the phase planes' row width with zero junk pixels.
    let mut gt = vec![T::zero(); g.ho * sp.wq * g.cout];
    let threads = rayon::current_num_threads();
    let chunks = (2 * threads).min((g.ho * sp.wq).div_ceil(4 * TASK_COLS)).clamp(1, g.ho);
    let rows = g.ho.div_ceil(chunks);
    // Per chunk, per tap: dW_tᵀ as [Cin, Cout].
    let mut partials = vec![vec![T::zero(); kk * g.cout * g.cin]; g.ho.div_ceil(rows)];
    let grad_len = g.cout * g.ho * g.wo;
    for (b, (xb, gb)) in x.chunks_exact(g.cin * g.h * g.w).zip(grad.chunks_exact(grad_len)).enumerate() {
        let phases = planes.load(xb);
        transpose_rows(&mut gt, gb, g.cout, (g.ho, g.wo), sp.wq);
        partials.par_iter_mut().enumerate().for_each(|(ci, part)| {
            let (r0, r1) = (ci * rows, ((ci + 1) * rows).min(g.ho));
            let n = (r1 - r0) * sp.wq;
            for t in 0..kk {
                let (ph, ay, ax) = g.tap(t);
                let rhs = &phases[ph * g.cin * sp.plane + (r0 + ay) * sp.wq + ax..];
                // SAFETY: as in `forward`; `part` is this task's own.
                unsafe {
                    gemm_into(
                        (g.cout, g.cin, n),
                        (part[t * g.cout * g.cin..].as_mut_ptr(), 1, g.cout),
                        b > 0,
                        Mat { ptr: gt[r0 * sp.wq * g.cout..].as_ptr(), rs: 1, cs: g.cout },
                        Mat { ptr: rhs.as_ptr(), rs: 1, cs: sp.plane },
                    )
                };
            }
        });
    }
    // Sum the partials and reorder [k², Cin, Cout] → [Cout, Cin, k²].
    let mut dw = vec![T::zero(); kk * g.cout * g.cin];
    for part in &partials {
        for t in 0..kk {
            for c in 0..g.cin {
                for o in 0..g.cout {
                    dw[(o * g.cin + c) * kk + t] += part[(t * g.cin + c) * g.cout + o];
                }
            }
        }
    }
    dw
}

/// `src [c, h, w]` → `dst [h·wq, c]` (pixel-major, rows `wq` wide, pixels `w..wq` left zero).
fn transpose_rows<T: WithDType>(dst: &mut [T], src: &[T], c: usize, (h, w): (usize, usize), wq: usize) {
    // Blocks of pixels whose `block × c` outputs stay in L1 while every channel is read.
    const BLOCK: usize = 16;
    dst.par_chunks_mut(wq * c).enumerate().for_each(|(i, out)| {
        for j0 in (0..w).step_by(BLOCK) {
            let j1 = (j0 + BLOCK).min(w);
            for ch in 0..c {
                let row = &src[(ch * h + i) * w..][j0..j1];
                for (j, &v) in (j0..j1).zip(row) {
                    out[j * c + ch] = v;
                }
            }
        }
    });
}
