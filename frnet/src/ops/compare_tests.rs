//! The custom frustum ops against the composite references in `tests.rs`: values and gradients on
//! odd grids, B = 2 (one scan empty in some cases), strides 1/2/4, C = 1, 3, 17, f64 and f32;
//! finite differences; empty indices; ties.

use candle_core::{DType, Device, Result, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::tests::{
    check_grad, random_points, random_tensor, reference_cells_to_image, reference_gather_points,
    reference_points_to_image_max, reference_scatter_max, reference_scatter_mean,
};
use super::*;

const DEV: Device = Device::Cpu;

type Op = fn(&Tensor, &FrustumIndex) -> Result<Tensor>;

fn uniform(shape: &[usize], dtype: DType, seed: u64) -> Tensor {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n: usize = shape.iter().product();
    let data: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    Tensor::from_vec(data, shape, &DEV).unwrap().to_dtype(dtype).unwrap()
}

fn values(t: &Tensor) -> Vec<f64> {
    t.to_dtype(DType::F64).unwrap().flatten_all().unwrap().to_vec1().unwrap()
}

fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= tol * y.abs().max(1.0), "{what}[{i}]: {x} vs reference {y}");
    }
}

/// `op(x)` and `reference(x)`, and their gradients of one random weighted sum, agree to `tol`.
fn compare(x: &Tensor, index: &FrustumIndex, op: Op, reference: Op, tol: f64, what: &str) {
    let x = Var::from_tensor(x).unwrap();
    let (y, y_ref) = (op(x.as_tensor(), index).unwrap(), reference(x.as_tensor(), index).unwrap());
    assert_eq!(y.dims(), y_ref.dims(), "{what}: shape");
    assert!(y.is_contiguous(), "{what}: contiguous output");
    assert_close(&values(&y), &values(&y_ref), tol, what);
    let w = uniform(y.dims(), x.dtype(), 99);
    let grad = |y: &Tensor| {
        let g = (y * &w).unwrap().sum_all().unwrap().backward().unwrap();
        values(g.get(x.as_tensor()).expect("a gradient"))
    };
    assert_close(&grad(&y), &grad(&y_ref), tol, &format!("{what} gradient"));
}

/// Every op against its reference on one index.
fn compare_all(index: &FrustumIndex, c: usize, dtype: DType, tol: f64, seed: u64, what: &str) {
    let (n, m) = (index.num_points(), index.num_cells());
    let (b, h, w) = (index.batch_size, index.height, index.width);
    let points = uniform(&[n, c], dtype, seed);
    let what = format!("{what} C={c} {dtype:?}");
    compare(&points, index, scatter_max, reference_scatter_max, tol, &format!("scatter_max {what}"));
    compare(&points, index, scatter_mean, reference_scatter_mean, tol, &format!("scatter_mean {what}"));
    compare(
        &points,
        index,
        points_to_image_max,
        reference_points_to_image_max,
        tol,
        &format!("max image {what}"),
    );
    let cells = uniform(&[m, c], dtype, seed + 1);
    compare(&cells, index, cells_to_image, reference_cells_to_image, tol, &format!("cells_to_image {what}"));
    let image = uniform(&[b, c, h, w], dtype, seed + 2);
    compare(&image, index, gather_points, reference_gather_points, tol, &format!("gather_points {what}"));
}

#[test]
fn ops_match_composites_on_odd_grids_strides_and_channels() {
    let (bs, rs, cs) = random_points(151, 2, 7, 13, 11);
    let one_scan = vec![0u32; bs.len()];
    for stride in [1, 2, 4] {
        let both = FrustumIndex::new(&bs, &rs, &cs, 2, (7, 13), stride, &DEV).unwrap();
        // Scan 1 of the batch has no points: its planes stay zero and get no gradient.
        let empty_second = FrustumIndex::new(&one_scan, &rs, &cs, 2, (7, 13), stride, &DEV).unwrap();
        let plane = (empty_second.height * empty_second.width) as u32;
        assert!(empty_second.cell_pixel.iter().all(|&p| p < plane));
        for c in [1, 3, 17] {
            for (dtype, tol) in [(DType::F64, 1e-12), (DType::F32, 1e-5)] {
                compare_all(&both, c, dtype, tol, c as u64, &format!("B=2 s={stride}"));
                compare_all(
                    &empty_second,
                    c,
                    dtype,
                    tol,
                    50 + c as u64,
                    &format!("B=2 one empty s={stride}"),
                );
            }
        }
    }
}

#[test]
fn many_channels_and_points_use_every_block_and_task() {
    // 1,000 points (several row tasks), 37 channels (a partial channel block).
    let (bs, rs, cs) = random_points(1000, 3, 9, 23, 12);
    let index = FrustumIndex::new(&bs, &rs, &cs, 3, (9, 23), 1, &DEV).unwrap();
    compare_all(&index, 37, DType::F32, 1e-5, 7, "B=3 N=1000");
}

#[test]
fn rows_longer_than_a_block_and_many_tasks() {
    // 128 channels: exactly one 128-element block per row; 130: a block and a tail. 3,000 rows
    // of points split into several rayon tasks, some starting mid-row.
    let (bs, rs, cs) = random_points(3000, 2, 11, 17, 19);
    let index = FrustumIndex::new(&bs, &rs, &cs, 2, (11, 17), 2, &DEV).unwrap();
    for c in [128, 130] {
        compare_all(&index, c, DType::F32, 1e-5, 8, "B=2 N=3000");
    }
}

#[test]
fn strided_inputs_are_read_as_their_values() {
    let (bs, rs, cs) = random_points(40, 2, 5, 7, 13);
    let index = FrustumIndex::new(&bs, &rs, &cs, 2, (5, 7), 1, &DEV).unwrap();
    let t = random_tensor((3, 40), 14).t().unwrap(); // [40, 3], not contiguous
    let dense = t.contiguous().unwrap();
    for op in [scatter_max as Op, scatter_mean, points_to_image_max] {
        assert_eq!(values(&op(&t, &index).unwrap()), values(&op(&dense, &index).unwrap()));
    }
    let img = Tensor::randn(0f64, 1.0, (2, 5, 7, 3), &DEV).unwrap().permute((0, 3, 1, 2)).unwrap();
    assert_eq!(
        values(&gather_points(&img, &index).unwrap()),
        values(&reference_gather_points(&img, &index).unwrap())
    );
}

#[test]
fn every_op_matches_finite_differences_with_an_empty_scan() {
    let (_, rs, cs) = random_points(50, 1, 7, 13, 15);
    let bs: Vec<u32> = (0..50).map(|i| if i % 3 == 0 { 2 } else { 0 }).collect(); // scan 1 empty
    let index = FrustumIndex::new(&bs, &rs, &cs, 3, (7, 13), 2, &DEV).unwrap();
    let points = random_tensor((50, 3), 16);
    check_grad(&points, &|x| scatter_max(x, &index).unwrap());
    check_grad(&points, &|x| scatter_mean(x, &index).unwrap());
    check_grad(&points, &|x| points_to_image_max(x, &index).unwrap());
    check_grad(&random_tensor((index.num_cells(), 3), 17), &|x| cells_to_image(x, &index).unwrap());
    let image = Tensor::randn(0f64, 1.0, (3, 3, 4, 7), &DEV).unwrap();
    check_grad(&image, &|x| gather_points(x, &index).unwrap());
}

#[test]
fn empty_index_gives_empty_rows_zero_images_and_zero_gradients() {
    for batch in [1, 2] {
        let idx = FrustumIndex::new(&[], &[], &[], batch, (7, 13), 2, &DEV).unwrap();
        assert_eq!((idx.num_points(), idx.num_cells()), (0, 0));
        for dtype in [DType::F32, DType::F64] {
            let src = Var::from_tensor(&Tensor::zeros((0, 3), dtype, &DEV).unwrap()).unwrap();
            for op in [scatter_max as Op, scatter_mean] {
                let y = op(src.as_tensor(), &idx).unwrap();
                assert_eq!(y.dims2().unwrap(), (0, 3));
                let g = y.sum_all().unwrap().backward().unwrap();
                assert_eq!(g.get(src.as_tensor()).unwrap().dims2().unwrap(), (0, 3));
            }
            let img = points_to_image_max(src.as_tensor(), &idx).unwrap();
            assert_eq!(img.dims4().unwrap(), (batch, 3, 4, 7));
            assert!(values(&img).iter().all(|&v| v == 0.0));
            let g = img.sum_all().unwrap().backward().unwrap();
            assert_eq!(g.get(src.as_tensor()).unwrap().dims2().unwrap(), (0, 3));
            let cells = cells_to_image(src.as_tensor(), &idx).unwrap();
            assert_eq!(cells.dims4().unwrap(), (batch, 3, 4, 7));
            assert!(values(&cells).iter().all(|&v| v == 0.0));
            let image = Var::from_tensor(&Tensor::ones((batch, 3, 4, 7), dtype, &DEV).unwrap()).unwrap();
            let rows = gather_points(image.as_tensor(), &idx).unwrap();
            assert_eq!(rows.dims2().unwrap(), (0, 3));
            let g = rows.sum_all().unwrap().backward().unwrap();
            let g = g.get(image.as_tensor()).unwrap();
            assert_eq!(g.dims4().unwrap(), (batch, 3, 4, 7));
            assert!(values(g).iter().all(|&v| v == 0.0));
        }
    }
}

#[test]
fn ties_route_the_gradient_to_the_first_point_only() {
    // Cells (scan 0, pixel 0): points 0, 2, 3; (scan 1, pixel 5): points 1, 4. Channel 0 ties in
    // both cells, channel 1 ties between points 2 and 3 below point 0's value, so point 0 wins.
    let src =
        Tensor::new(&[[2f64, 5., 1.], [7., 0., 3.], [2., 4., 1.], [2., 4., 0.], [7., 1., 3.]], &DEV).unwrap();
    let (bs, rows, cols) = ([0, 1, 0, 0, 1], [0, 1, 0, 0, 1], [0, 2, 0, 0, 2]);
    let idx = FrustumIndex::new(&bs, &rows, &cols, 2, (2, 3), 1, &DEV).unwrap();
    let expect = vec![
        vec![1., 1., 1.], // point 0: first of the 2-tie, the 5, first of the 1-tie
        vec![1., 0., 1.], // point 1: first of the 7-tie, loses 1 to point 4, first of the 3-tie
        vec![0., 0., 0.],
        vec![0., 0., 0.],
        vec![0., 1., 0.],
    ];
    for op in [scatter_max as Op, points_to_image_max] {
        for dtype in [DType::F64, DType::F32] {
            let x = Var::from_tensor(&src.to_dtype(dtype).unwrap()).unwrap();
            let g = op(x.as_tensor(), &idx).unwrap().sum_all().unwrap().backward().unwrap();
            let g: Vec<Vec<f64>> =
                g.get(x.as_tensor()).unwrap().to_dtype(DType::F64).unwrap().to_vec2().unwrap();
            assert_eq!(g, expect, "{dtype:?}");
        }
    }
    let img = values(&points_to_image_max(&src, &idx).unwrap()); // [2, 3, 2, 3]
    assert_eq!((img[0], img[6], img[12]), (2., 5., 1.));
    assert_eq!((img[18 + 5], img[18 + 6 + 5], img[18 + 12 + 5]), (7., 1., 3.));
}

#[test]
fn bad_inputs_are_errors() {
    let (bs, rs, cs) = random_points(20, 1, 4, 5, 18);
    let idx = FrustumIndex::new(&bs, &rs, &cs, 1, (4, 5), 1, &DEV).unwrap();
    let ints = Tensor::zeros((20, 2), DType::U32, &DEV).unwrap();
    for op in [scatter_max as Op, scatter_mean, points_to_image_max] {
        let err = op(&ints, &idx).unwrap_err().to_string();
        assert!(err.contains("unsupported dtype"), "{err}");
        assert!(op(&Tensor::zeros((19, 2), DType::F32, &DEV).unwrap(), &idx).is_err());
    }
    assert!(
        cells_to_image(&Tensor::zeros((idx.num_cells() + 1, 2), DType::F32, &DEV).unwrap(), &idx).is_err()
    );
    assert!(gather_points(&Tensor::zeros((1, 2, 4, 4), DType::F32, &DEV).unwrap(), &idx).is_err());
    let mut broken = idx.clone();
    broken.cell_offsets = broken.cell_offsets[1..].into();
    assert!(scatter_max(&Tensor::zeros((20, 2), DType::F32, &DEV).unwrap(), &broken).is_err());
}
