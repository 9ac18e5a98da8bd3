//! The frustum operators against plain references and central finite differences (f64).

use candle_core::{DType, Device, Result, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;

const DEV: Device = Device::Cpu;

/// The composite `scatter_mean` the custom op replaced: `index_add` sums over counts.
pub(crate) fn reference_scatter_mean(src: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (_, c) = src.dims2()?;
    let m = index.num_cells();
    let src = src.contiguous()?;
    let sums =
        Tensor::zeros((m, c), src.dtype(), src.device())?.index_add(index.point_cell_tensor(), &src, 0)?;
    let counts: Vec<f64> = index.cell_counts().iter().map(|&k| k as f64).collect();
    let counts = Tensor::from_vec(counts, (m, 1), src.device())?.to_dtype(src.dtype())?;
    sums.broadcast_div(&counts)
}

/// The composite `cells_to_image`: pixel-major rows by `index_select`, then a permuted copy.
pub(crate) fn reference_cells_to_image(cells: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (_, c) = cells.dims2()?;
    let pixels = cells.index_select(index.pixel_cell_tensor(), 0)?; // [B·h·w, C]
    pixels.reshape((index.batch_size, index.height, index.width, c))?.permute((0, 3, 1, 2))?.contiguous()
}

/// The composite `gather_points`: a pixel-major copy of the image, then a row `index_select`.
pub(crate) fn reference_gather_points(image: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (b, c, h, w) = image.dims4()?;
    let rows = image.permute((0, 2, 3, 1))?.contiguous()?.reshape((b * h * w, c))?;
    rows.index_select(index.point_pixel_tensor(), 0)
}

/// `scatter_max` from built-ins: the first maximum of every (cell, channel) found on the host,
/// then an `index_select` of those elements, whose backward routes each gradient to them.
pub(crate) fn reference_scatter_max(src: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    let (_, c) = src.dims2()?;
    let v: Vec<f64> = src.to_dtype(DType::F64)?.flatten_all()?.to_vec1()?;
    let mut ids = Vec::with_capacity(index.num_cells() * c);
    for m in 0..index.num_cells() {
        let pts: Vec<usize> =
            (0..index.num_points()).filter(|&p| index.point_cell[p] as usize == m).collect();
        for k in 0..c {
            let best =
                pts.iter().copied().fold(pts[0], |b, p| if v[p * c + k] > v[b * c + k] { p } else { b });
            ids.push((best * c + k) as u32);
        }
    }
    let ids = Tensor::from_vec(ids, index.num_cells() * c, src.device())?;
    src.flatten_all()?.index_select(&ids, 0)?.reshape((index.num_cells(), c))
}

/// The composite `points_to_image_max`: cell rows, then the image.
pub(crate) fn reference_points_to_image_max(src: &Tensor, index: &FrustumIndex) -> Result<Tensor> {
    reference_cells_to_image(&reference_scatter_max(src, index)?, index)
}

/// A random batch of `n` points on a `b × h × w` grid, with some cells crowded.
pub(crate) fn random_points(
    n: usize,
    b: usize,
    h: usize,
    w: usize,
    seed: u64,
) -> (Vec<u32>, Vec<u32>, Vec<u32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut bs = Vec::new();
    let mut rs = Vec::new();
    let mut cs = Vec::new();
    for _ in 0..n {
        bs.push(rng.random_range(0..b as u32));
        // Crowd the first rows so cells hold several points.
        rs.push(if rng.random_bool(0.5) { rng.random_range(0..2) } else { rng.random_range(0..h as u32) });
        cs.push(rng.random_range(0..w as u32));
    }
    (bs, rs, cs)
}

pub(crate) fn random_tensor(shape: (usize, usize), seed: u64) -> Tensor {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let data: Vec<f64> = (0..shape.0 * shape.1).map(|_| rng.random_range(-1.0..1.0)).collect();
    Tensor::from_vec(data, shape, &DEV).unwrap()
}

/// Central finite differences of `sum(f(x) * weights)` against autograd, every input element.
pub(crate) fn check_grad(x0: &Tensor, f: &dyn Fn(&Tensor) -> Tensor) {
    let x = Var::from_tensor(x0).unwrap();
    let y = f(x.as_tensor());
    let weights = Tensor::randn(0f64, 1.0, y.shape(), &DEV).unwrap();
    let loss = (&y * &weights).unwrap().sum_all().unwrap();
    let grads = loss.backward().unwrap();
    let g: Vec<f64> = grads.get(x.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
    let base: Vec<f64> = x0.flatten_all().unwrap().to_vec1().unwrap();
    let eps = 1e-6;
    let eval = |v: &[f64]| -> f64 {
        let t = Tensor::from_slice(v, x0.shape(), &DEV).unwrap();
        (f(&t) * &weights).unwrap().sum_all().unwrap().to_scalar::<f64>().unwrap()
    };
    for i in 0..base.len() {
        let mut plus = base.clone();
        plus[i] += eps;
        let mut minus = base.clone();
        minus[i] -= eps;
        let fd = (eval(&plus) - eval(&minus)) / (2.0 * eps);
        assert!((fd - g[i]).abs() <= 1e-6 * (1.0 + fd.abs()), "element {i}: autograd {} vs fd {fd}", g[i]);
    }
}

#[test]
fn index_is_sorted_unique_with_inverse_and_csr() {
    let (b, r, c) = random_points(300, 2, 8, 16, 1);
    let idx = FrustumIndex::new(&b, &r, &c, 2, (8, 16), 1, &DEV).unwrap();
    let mut expected: Vec<u32> = (0..300).map(|i| b[i] * 128 + r[i] * 16 + c[i]).collect();
    for (i, &e) in expected.iter().enumerate() {
        assert_eq!(idx.point_pixel[i], e);
        assert_eq!(idx.cell_pixel[idx.point_cell[i] as usize], e);
    }
    expected.sort();
    expected.dedup();
    assert_eq!(&idx.cell_pixel[..], &expected[..]);
    for (m, w) in idx.cell_offsets.windows(2).enumerate() {
        let pts = &idx.cell_points[w[0] as usize..w[1] as usize];
        assert!(pts.windows(2).all(|p| p[0] < p[1]), "cell {m} points ascending");
        assert!(pts.iter().all(|&p| idx.point_cell[p as usize] == m as u32));
    }
    let empty = idx.pixel_cell.iter().filter(|&&c| c == u32::MAX).count();
    assert_eq!(empty, 256 - expected.len());
}

#[test]
fn stride_two_cells_divide_coordinates() {
    // Rows 0..5, cols 0..7 at stride 2 on a 5×7 grid: image 3×4, cells (v/2, u/2).
    let rows = [0, 1, 4, 3, 2];
    let cols = [0, 1, 6, 5, 3];
    let idx = FrustumIndex::new(&[0; 5], &rows, &cols, 1, (5, 7), 2, &DEV).unwrap();
    assert_eq!((idx.height, idx.width), (3, 4));
    assert_eq!(&idx.point_pixel[..], &[0, 0, 2 * 4 + 3, 4 + 2, 4 + 1]);
    assert_eq!(idx.num_cells(), 4);
}

#[test]
fn index_rejects_points_outside() {
    let err = FrustumIndex::new(&[0], &[8], &[0], 1, (8, 16), 1, &DEV).unwrap_err();
    assert!(err.to_string().contains("point 0"), "{err}");
}

#[test]
fn scatter_max_matches_brute_force_and_ties_go_first() {
    let (b, r, c) = random_points(400, 2, 8, 16, 2);
    let idx = FrustumIndex::new(&b, &r, &c, 2, (8, 16), 2, &DEV).unwrap();
    let src = random_tensor((400, 5), 3);
    let out: Vec<Vec<f64>> = scatter_max(&src, &idx).unwrap().to_vec2().unwrap();
    let s: Vec<Vec<f64>> = src.to_vec2().unwrap();
    for (m, row) in out.iter().enumerate() {
        for k in 0..5 {
            let best =
                (0..400).filter(|&p| idx.point_cell[p] == m as u32).map(|p| s[p][k]).fold(f64::MIN, f64::max);
            assert_eq!(row[k], best);
        }
    }
    // Ties: two points with equal features in one cell, the gradient goes to the first only.
    let src = Var::from_tensor(&Tensor::new(&[[1f64, 2.], [1., 3.], [0., 3.]], &DEV).unwrap()).unwrap();
    let idx = FrustumIndex::new(&[0; 3], &[0; 3], &[0; 3], 1, (1, 1), 1, &DEV).unwrap();
    let y = scatter_max(src.as_tensor(), &idx).unwrap();
    assert_eq!(y.to_vec2::<f64>().unwrap(), vec![vec![1., 3.]]);
    let g = y.sum_all().unwrap().backward().unwrap();
    let g: Vec<Vec<f64>> = g.get(src.as_tensor()).unwrap().to_vec2().unwrap();
    assert_eq!(g, vec![vec![1., 0.], vec![0., 1.], vec![0., 0.]]);
}

#[test]
fn scatter_max_gradient_matches_finite_differences() {
    let (b, r, c) = random_points(60, 2, 4, 6, 4);
    let idx = FrustumIndex::new(&b, &r, &c, 2, (4, 6), 1, &DEV).unwrap();
    check_grad(&random_tensor((60, 3), 5), &|x| scatter_max(x, &idx).unwrap());
    let idx2 = FrustumIndex::new(&b, &r, &c, 2, (4, 6), 2, &DEV).unwrap();
    check_grad(&random_tensor((60, 3), 6), &|x| points_to_image_max(x, &idx2).unwrap());
}

#[test]
fn scatter_mean_and_gathers_match_references_and_gradients() {
    let (b, r, c) = random_points(80, 2, 5, 7, 7);
    let idx = FrustumIndex::new(&b, &r, &c, 2, (5, 7), 2, &DEV).unwrap();
    let src = random_tensor((80, 3), 8);
    let mean: Vec<Vec<f64>> = scatter_mean(&src, &idx).unwrap().to_vec2().unwrap();
    let s: Vec<Vec<f64>> = src.to_vec2().unwrap();
    for (m, row) in mean.iter().enumerate() {
        let pts: Vec<usize> = (0..80).filter(|&p| idx.point_cell[p] == m as u32).collect();
        for k in 0..3 {
            let expect = pts.iter().map(|&p| s[p][k]).sum::<f64>() / pts.len() as f64;
            assert!((row[k] - expect).abs() < 1e-12);
        }
    }
    check_grad(&src, &|x| scatter_mean(x, &idx).unwrap());
    // cells_to_image puts cell m at its pixel, zeros elsewhere; gather reads pixels back.
    let cells = random_tensor((idx.num_cells(), 3), 9);
    let img = cells_to_image(&cells, &idx).unwrap();
    assert_eq!(img.dims4().unwrap(), (2, 3, 3, 4));
    let flat: Vec<f64> = img.flatten_all().unwrap().to_vec1().unwrap();
    let cv: Vec<Vec<f64>> = cells.to_vec2().unwrap();
    for (pix, &cell) in idx.pixel_cell.iter().enumerate() {
        let (bb, rest) = (pix / 12, pix % 12);
        for k in 0..3 {
            let v = flat[bb * 36 + k * 12 + rest];
            assert_eq!(v, if cell == u32::MAX { 0.0 } else { cv[cell as usize][k] });
        }
    }
    check_grad(&cells, &|x| cells_to_image(x, &idx).unwrap());
    let back: Vec<Vec<f64>> = gather_points(&img, &idx).unwrap().to_vec2().unwrap();
    for p in 0..80 {
        assert_eq!(back[p], cv[idx.point_cell[p] as usize]);
    }
    let img0 = Tensor::randn(0f64, 1.0, (2, 3, 3, 4), &DEV).unwrap();
    check_grad(&img0, &|x| gather_points(x, &idx).unwrap());
}

#[test]
fn empty_cell_set_gives_empty_and_zero_images() {
    let idx = FrustumIndex::new(&[], &[], &[], 1, (4, 8), 1, &DEV).unwrap();
    assert_eq!(idx.num_cells(), 0);
    let src = Tensor::zeros((0, 3), DType::F32, &DEV).unwrap();
    let cells = scatter_max(&src, &idx).unwrap();
    assert_eq!(cells.dims2().unwrap(), (0, 3));
    let img = points_to_image_max(&src, &idx).unwrap();
    assert_eq!(img.dims4().unwrap(), (1, 3, 4, 8));
    assert_eq!(img.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap(), 0.0);
    assert_eq!(scatter_mean(&src, &idx).unwrap().dims2().unwrap(), (0, 3));
}

#[test]
fn bilinear_matches_align_corners_formula_and_gradient() {
    // 1-D: 3 → 5 samples positions 0, .5, 1, 1.5, 2.
    let a: Vec<Vec<f64>> = bilinear_matrix(5, 3, DType::F64, &DEV).unwrap().to_vec2().unwrap();
    assert_eq!(a[1], vec![0.5, 0.5, 0.0]);
    assert_eq!(a[4], vec![0.0, 0.0, 1.0]);
    let x = Tensor::randn(0f64, 1.0, (2, 2, 3, 4), &DEV).unwrap();
    let y = upsample_bilinear(&x, 6, 8).unwrap();
    let xv: Vec<f64> = x.flatten_all().unwrap().to_vec1().unwrap();
    let yv: Vec<f64> = y.flatten_all().unwrap().to_vec1().unwrap();
    // Brute-force bilinear with align_corners=True at every output pixel.
    for bc in 0..4 {
        for i in 0..6 {
            for j in 0..8 {
                let (py, px) = (i as f64 * 2.0 / 5.0, j as f64 * 3.0 / 7.0);
                let (y0, x0) = (py.floor() as usize, px.floor() as usize);
                let (y1, x1) = ((y0 + 1).min(2), (x0 + 1).min(3));
                let (fy, fx) = (py - y0 as f64, px - x0 as f64);
                let at = |r: usize, c: usize| xv[bc * 12 + r * 4 + c];
                let e = (1.0 - fy) * ((1.0 - fx) * at(y0, x0) + fx * at(y0, x1))
                    + fy * ((1.0 - fx) * at(y1, x0) + fx * at(y1, x1));
                assert!((yv[bc * 48 + i * 8 + j] - e).abs() < 1e-12);
            }
        }
    }
    check_grad(&x, &|t| upsample_bilinear(t, 6, 8).unwrap());
}
