//! Speed of the frustum operators (points ↔ cells ↔ pixels), the custom ops beside the composite
//! versions they replaced (`composite_*`, copied here as they were).
//!
//! `cargo bench -p frnet --bench frustum_ops`. Input: the shared SemanticKITTI scan 00/000000
//! (124,668 points, `frnet::bench::reference_scan`), or the synthetic kitti64 scan (seed 0)
//! with a notice when that file is absent; cells from
//! `Batch::new` with the `frnet` preset (64×512 grid). C = 128 channels, f32, B = 1.
//!
//! Rows are `<op>/s<stride>/<fwd|fwd_bwd>/<custom|composite>`: every op at stride 1, and
//! `gather_points` and `points_to_image_max` also at stride 8 (the last stage). `fwd_bwd` is the
//! forward plus `backward()` from a ones gradient. Throughput is `Throughput::Bytes` = the bytes
//! of the op's input plus its output (the forward's traffic lower bound; the same figure for
//! `fwd_bwd`), so GiB/s compares directly with memory bandwidth.
//!
//! The bench runs on the allocator of the `experiments` binary (`frnet::alloc`).

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, CustomOp3, Device, Layout, Result, Shape, Tensor, Var, WithDType};
use criterion::{criterion_group, criterion_main, Criterion, SamplingMode, Throughput};
use frnet::batch::Batch;
use frnet::data::DatasetKind;
use frnet::model::ModelConfig;
use frnet::ops::{
    cells_to_image, gather_points, points_to_image_max, scatter_max, scatter_mean, FrustumIndex,
};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

#[global_allocator]
static GLOBAL: frnet::alloc::MiMalloc = frnet::alloc::MiMalloc;

const CHANNELS: usize = 128;

type Op = fn(&Tensor, &FrustumIndex) -> Result<Tensor>;

fn composite_scatter_mean(src: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (_, c) = src.dims2()?;
    let m = index.num_cells();
    let src = src.contiguous()?;
    let sums =
        Tensor::zeros((m, c), src.dtype(), src.device())?.index_add(index.point_cell_tensor(), &src, 0)?;
    let counts: Vec<f64> = index.cell_counts().iter().map(|&k| k as f64).collect();
    let counts = Tensor::from_vec(counts, (m, 1), src.device())?.to_dtype(src.dtype())?;
    sums.broadcast_div(&counts)
}

fn composite_cells_to_image(cells: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (_, c) = cells.dims2()?;
    let pixels = cells.index_select(index.pixel_cell_tensor(), 0)?;
    pixels.reshape((index.batch_size, index.height, index.width, c))?.permute((0, 3, 1, 2))?.contiguous()
}

fn composite_gather_points(image: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (b, c, h, w) = image.dims4()?;
    let rows = image.permute((0, 2, 3, 1))?.contiguous()?.reshape((b * h * w, c))?;
    rows.index_select(index.point_pixel_tensor(), 0)
}

fn composite_points_to_image_max(src: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    composite_cells_to_image(&composite_scatter_max(src, index)?, index)
}

/// The previous `scatter_max`: a cell-parallel forward, a backward that searches for the argmax
/// again and rebuilds point → cell.
fn composite_scatter_max(src: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    src.contiguous()?
        .apply_op1(OldScatterMax { offsets: index.cell_offsets.clone(), points: index.cell_points.clone() })
}

const CELLS_PER_TASK: usize = 256;

struct OldScatterMax {
    offsets: Arc<[u32]>,
    points: Arc<[u32]>,
}

fn slice<'a, T>(data: &'a [T], layout: &Layout) -> &'a [T] {
    let (a, b) = layout.contiguous_offsets().expect("contiguous");
    &data[a..b]
}

fn old_forward<T: WithDType>(src: &[T], c: usize, offsets: &[u32], points: &[u32]) -> Vec<T> {
    let mut out = vec![T::zero(); (offsets.len() - 1) * c];
    out.par_chunks_mut(c * CELLS_PER_TASK).enumerate().for_each(|(task, chunk)| {
        for (j, row) in chunk.chunks_mut(c).enumerate() {
            let cell = task * CELLS_PER_TASK + j;
            let pts = &points[offsets[cell] as usize..offsets[cell + 1] as usize];
            row.copy_from_slice(&src[pts[0] as usize * c..][..c]);
            for &p in &pts[1..] {
                for (o, &v) in row.iter_mut().zip(&src[p as usize * c..][..c]) {
                    if v > *o {
                        *o = v;
                    }
                }
            }
        }
    });
    out
}

impl CustomOp1 for OldScatterMax {
    fn name(&self) -> &'static str {
        "old-scatter-max"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let (_, c) = layout.shape().dims2()?;
        let out = match storage {
            CpuStorage::F32(v) => {
                CpuStorage::F32(old_forward(slice(v, layout), c, &self.offsets, &self.points))
            }
            s => candle_core::bail!("old scatter_max: dtype {:?}", s.dtype()),
        };
        Ok((out, Shape::from((self.offsets.len() - 1, c))))
    }

    fn bwd(&self, arg: &Tensor, res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let op = OldScatterMaxBwd { offsets: self.offsets.clone(), points: self.points.clone() };
        Ok(Some(arg.apply_op3_no_bwd(&res.contiguous()?, &grad.contiguous()?, &op)?))
    }
}

struct OldScatterMaxBwd {
    offsets: Arc<[u32]>,
    points: Arc<[u32]>,
}

fn old_backward<T: WithDType>(
    src: &[T],
    max: &[T],
    grad: &[T],
    c: usize,
    offsets: &[u32],
    points: &[u32],
) -> Vec<T> {
    let (n, m) = (src.len() / c, offsets.len() - 1);
    let mut argmax = vec![u32::MAX; m * c];
    argmax.par_chunks_mut(c * CELLS_PER_TASK).enumerate().for_each(|(task, chunk)| {
        for (j, row) in chunk.chunks_mut(c).enumerate() {
            let cell = task * CELLS_PER_TASK + j;
            let best = &max[cell * c..cell * c + c];
            for &p in &points[offsets[cell] as usize..offsets[cell + 1] as usize] {
                let r = &src[p as usize * c..p as usize * c + c];
                for k in 0..c {
                    if row[k] == u32::MAX && r[k] == best[k] {
                        row[k] = p;
                    }
                }
            }
        }
    });
    let mut point_cell = vec![0u32; n];
    for cell in 0..m {
        for &p in &points[offsets[cell] as usize..offsets[cell + 1] as usize] {
            point_cell[p as usize] = cell as u32;
        }
    }
    let mut out = vec![T::zero(); n * c];
    out.par_chunks_mut(c * 1024).enumerate().for_each(|(task, chunk)| {
        for (j, row) in chunk.chunks_mut(c).enumerate() {
            let p = (task * 1024 + j) as u32;
            let cell = point_cell[p as usize] as usize;
            let (am, g) = (&argmax[cell * c..cell * c + c], &grad[cell * c..cell * c + c]);
            for k in 0..c {
                if am[k] == p {
                    row[k] = g[k];
                }
            }
        }
    });
    out
}

impl CustomOp3 for OldScatterMaxBwd {
    fn name(&self) -> &'static str {
        "old-scatter-max-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (n, c) = l1.shape().dims2()?;
        let out =
            match (s1, s2, s3) {
                (CpuStorage::F32(a), CpuStorage::F32(b), CpuStorage::F32(g)) => CpuStorage::F32(
                    old_backward(slice(a, l1), slice(b, l2), slice(g, l3), c, &self.offsets, &self.points),
                ),
                _ => candle_core::bail!("old scatter_max backward: dtypes"),
            };
        Ok((out, Shape::from((n, c))))
    }
}

/// The benchmark scan's batch: the shared KITTI scan, else the synthetic one.
fn batch(dev: &Device) -> Batch {
    let cfg = ModelConfig::preset("frnet", DatasetKind::SemanticKitti).expect("frnet preset");
    let (raw, _) = frnet::bench::reference_scan();
    let map = frnet::data::LabelMap::semantic_kitti();
    let scan = frnet::bench::with_train_labels(raw, map, cfg.num_classes, cfg.ignore_index);
    let batch = Batch::new(std::slice::from_ref(&scan), &cfg, dev).expect("batch");
    let (c1, c8) = (batch.cells(1), batch.cells(8));
    eprintln!(
        "frustum_ops: {} points; stride 1: {} cells on {}x{}; stride 8: {} cells on {}x{}",
        batch.num_points(),
        c1.num_cells(),
        c1.height,
        c1.width,
        c8.num_cells(),
        c8.height,
        c8.width
    );
    batch
}

fn random_var(shape: &[usize], dev: &Device) -> Var {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let n: usize = shape.iter().product();
    let data: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    Var::from_tensor(&Tensor::from_vec(data, shape, dev).unwrap()).unwrap()
}

fn frustum_ops(c: &mut Criterion) {
    frnet::alloc::tune();
    let dev = Device::Cpu;
    let batch = batch(&dev);
    let mut group = c.benchmark_group("frustum_ops");
    group
        .sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    let cases: [(&str, Op, Op, usize, &str); 7] = [
        ("gather_points", gather_points, composite_gather_points, 1, "image"),
        ("cells_to_image", cells_to_image, composite_cells_to_image, 1, "cells"),
        ("points_to_image_max", points_to_image_max, composite_points_to_image_max, 1, "points"),
        ("scatter_max", scatter_max, composite_scatter_max, 1, "points"),
        ("scatter_mean", scatter_mean, composite_scatter_mean, 1, "points"),
        ("gather_points", gather_points, composite_gather_points, 8, "image"),
        ("points_to_image_max", points_to_image_max, composite_points_to_image_max, 8, "points"),
    ];
    for (name, custom, composite, stride, input) in cases {
        let index = batch.cells(stride);
        let (n, m, b, h, w) =
            (index.num_points(), index.num_cells(), index.batch_size, index.height, index.width);
        let x = match input {
            "image" => random_var(&[b, CHANNELS, h, w], &dev),
            "cells" => random_var(&[m, CHANNELS], &dev),
            _ => random_var(&[n, CHANNELS], &dev),
        };
        let out = custom(x.as_tensor(), index).unwrap().elem_count();
        group.throughput(Throughput::Bytes((4 * (x.as_tensor().elem_count() + out)) as u64));
        for pass in ["fwd", "fwd_bwd"] {
            for (label, op) in [("custom", custom), ("composite", composite)] {
                group.bench_function(format!("{name}/s{stride}/{pass}/{label}"), |bench| {
                    bench.iter(|| {
                        let y = op(x.as_tensor(), index).unwrap();
                        if pass == "fwd_bwd" {
                            black_box(y.backward().unwrap());
                        }
                        black_box(y)
                    })
                });
            }
        }
    }
    group.finish();
}

criterion_group!(benches, frustum_ops);
criterion_main!(benches);
