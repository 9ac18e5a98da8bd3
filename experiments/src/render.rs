//! Range-image pictures of a scan before and after an augmentation, as in the FRNet paper's
//! Figs. 5 (FrustumMix) and 6 (RangeInterpolation).
//!
//! Each panel is the one-point-per-pixel range image of a scan on an H×W grid (the nearest point
//! owns a pixel, [`RangeImage`]), drawn W pixels wide and H·s tall (every row repeated
//! s = [`row_scale`] times, so a 64×2048 image is not a thin strip). Panels, top to bottom:
//!
//! 1. depth before: the owner's range through [`depth_rgb`], near yellow to far purple;
//! 2. classes before (only with labels): [`LabelMap::color_rgb`] of the owner's training id,
//!    ignore in dark grey [`IGNORE_RGB`] so it differs from an empty pixel;
//! 3. depth after; 4. classes after (only with labels);
//! 5. created points: a pixel holding at least one point made by the augmentation (a
//!    RangeInterpolation fill, a pasted instance) is white [`CREATED_RGB`], one holding only
//!    measured points dark grey [`MEASURED_RGB`].
//!
//! Empty pixels are black everywhere; panels are separated by [`GAP`] rows of [`GAP_RGB`].
//! Everything here is a pure function of its inputs; [`encode_png`] makes the file's bytes.

use frnet::data::LabelMap;
use mixing::{FrustumGrid, RangeImage, Scan};

/// An 8-bit RGB image, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<[u8; 3]>,
}

impl RgbImage {
    /// The pixel at column `x`, row `y`.
    #[cfg(test)]
    pub fn get(&self, x: usize, y: usize) -> [u8; 3] {
        self.pixels[y * self.width + x]
    }

    /// Each row repeated `s` times.
    pub fn scale_rows(&self, s: usize) -> Self {
        let pixels =
            self.pixels.chunks_exact(self.width.max(1)).flat_map(|row| std::iter::repeat_n(row, s)).flatten();
        Self { width: self.width, height: self.height * s, pixels: pixels.copied().collect() }
    }
}

/// Colour of an empty pixel.
pub const EMPTY_RGB: [u8; 3] = [0, 0, 0];
/// Colour of a point whose training id is the ignore index, in a class panel.
pub const IGNORE_RGB: [u8; 3] = [64, 64, 64];
/// Created-points panel: a pixel holding at least one created point.
pub const CREATED_RGB: [u8; 3] = [255, 255, 255];
/// Created-points panel: a pixel holding only measured points.
pub const MEASURED_RGB: [u8; 3] = [56, 56, 56];
/// Separator rows between panels and their colour.
pub const GAP: usize = 2;
pub const GAP_RGB: [u8; 3] = [128, 128, 128];
/// Ranges mapped to the two ends of the depth colour map (metres, log scale in between).
pub const NEAR_M: f32 = 1.0;
pub const FAR_M: f32 = 100.0;

/// Anchors of the depth colour map at t = 0, ¼, ½, ¾, 1: a five-stop piecewise-linear
/// approximation of viridis (dark purple → blue → teal → green → yellow), perceptually ordered
/// and readable in greyscale.
const STOPS: [[f32; 3]; 5] =
    [[68.0, 1.0, 84.0], [59.0, 82.0, 139.0], [33.0, 145.0, 140.0], [94.0, 201.0, 98.0], [253.0, 231.0, 37.0]];

/// The colour map at `t` in [0, 1] (clamped; NaN is 0): dark purple at 0, yellow at 1.
pub fn colormap(t: f32) -> [u8; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (STOPS.len() - 1) as f32;
    let k = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - k as f32;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    std::array::from_fn(|c| (a[c] + f * (b[c] - a[c])).round() as u8)
}

/// Colour of a range in metres: yellow at [`NEAR_M`] and nearer, purple at [`FAR_M`] and beyond,
/// log-spaced in between (near detail matters more than far).
pub fn depth_rgb(range: f32) -> [u8; 3] {
    let t = (range.max(NEAR_M) / NEAR_M).ln() / (FAR_M / NEAR_M).ln();
    colormap(1.0 - t)
}

/// Rows are repeated s = W / 4H times, at least once and, where that allows, so that a panel is
/// at most [`MAX_PANEL_ROWS`] tall (64×512 → 2, 64×2048 → 4, 32×480 → 3, 32×1920 → 8).
pub fn row_scale(grid: &FrustumGrid) -> usize {
    let cap = (MAX_PANEL_ROWS / grid.height).max(1);
    (grid.width / (4 * grid.height)).clamp(1, cap)
}

/// Height a panel is scaled up to at most.
pub const MAX_PANEL_ROWS: usize = 256;

/// A scan's range image, one pixel per cell (not yet row-scaled).
struct View<'a> {
    grid: &'a FrustumGrid,
    scan: &'a Scan,
    image: RangeImage,
    cells: Vec<mixing::Cell>,
}

impl<'a> View<'a> {
    fn new(grid: &'a FrustumGrid, scan: &'a Scan) -> Self {
        let cells = grid.project_scan(scan);
        let image = RangeImage::build(grid, scan, &cells);
        Self { grid, scan, image, cells }
    }

    fn paint(&self, colour: impl Fn(usize) -> [u8; 3]) -> RgbImage {
        let pixels = self.image.owner.iter().map(|o| o.map_or(EMPTY_RGB, |i| colour(i as usize))).collect();
        RgbImage { width: self.grid.width, height: self.grid.height, pixels }
    }

    fn depth(&self) -> RgbImage {
        self.paint(|i| depth_rgb(self.scan.range(i)))
    }

    /// `None` when the scan has no semantic labels.
    fn classes(&self, map: &LabelMap) -> Option<RgbImage> {
        let sem = self.scan.semantic.as_ref()?;
        Some(self.paint(|i| {
            let t = sem[i];
            if t >= map.ignore_index() {
                IGNORE_RGB
            } else {
                map.color_rgb(t)
            }
        }))
    }

    fn created(&self) -> RgbImage {
        let mut img = self.paint(|_| MEASURED_RGB);
        for (i, &c) in self.cells.iter().enumerate() {
            if self.scan.is_created(i) {
                img.pixels[self.grid.index(c)] = CREATED_RGB;
            }
        }
        img
    }
}

/// Panels stacked top to bottom with [`GAP`] separator rows; all must have one width.
pub fn stack(panels: &[RgbImage]) -> RgbImage {
    let width = panels.first().map_or(0, |p| p.width);
    let mut out = RgbImage { width, height: 0, pixels: Vec::new() };
    for (k, p) in panels.iter().enumerate() {
        assert_eq!(p.width, width, "stacked panels share one width");
        if k > 0 {
            out.pixels.extend(std::iter::repeat_n(GAP_RGB, GAP * width));
            out.height += GAP;
        }
        out.pixels.extend_from_slice(&p.pixels);
        out.height += p.height;
    }
    out
}

/// The before/after picture (module docs): `before` and `after` carry training ids (or no
/// labels), `after` its created flags. Class panels are drawn when both scans have labels.
pub fn before_after(grid: &FrustumGrid, before: &Scan, after: &Scan, map: &LabelMap) -> RgbImage {
    let (b, a) = (View::new(grid, before), View::new(grid, after));
    let mut panels = vec![b.depth()];
    let classes = b.classes(map).zip(a.classes(map));
    if let Some((cb, _)) = &classes {
        panels.push(cb.clone());
    }
    panels.push(a.depth());
    if let Some((_, ca)) = classes {
        panels.push(ca);
    }
    panels.push(a.created());
    let s = row_scale(grid);
    let scaled: Vec<RgbImage> = panels.iter().map(|p| p.scale_rows(s)).collect();
    stack(&scaled)
}

/// PNG bytes of an image (8-bit RGB, default compression).
pub fn encode_png(img: &RgbImage) -> Result<Vec<u8>, png::EncodingError> {
    let mut bytes = Vec::new();
    let mut enc = png::Encoder::new(&mut bytes, img.width as u32, img.height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header()?;
    writer.write_image_data(img.pixels.as_flattened())?;
    writer.finish()?;
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mixing::SensorProfile;

    /// 2 rows × 8 columns over the KITTI FOV: row 0 holds the horizon, +x is column 4.
    fn grid() -> FrustumGrid {
        FrustumGrid::new(&SensorProfile::kitti64(), 2, 8).unwrap()
    }

    /// Forward at 10 m (car), left at 1 m (road), both in row 0; a second, farther forward point
    /// at 40 m that the 10 m one hides.
    fn scan() -> Scan {
        Scan::from_xyzi(vec![[10.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [40.0, 0.0, 0.0, 0.0]])
            .with_labels(vec![0, 8, 19], None)
            .unwrap()
    }

    #[test]
    fn colormap_ends_and_monotone_brightness() {
        assert_eq!(colormap(0.0), [68, 1, 84]);
        assert_eq!(colormap(1.0), [253, 231, 37]);
        assert_eq!(colormap(0.5), [33, 145, 140]);
        assert_eq!(colormap(0.125), [64, 42, 112]); // halfway between the first two stops
        assert_eq!(colormap(-3.0), colormap(0.0));
        assert_eq!(colormap(f32::NAN), colormap(0.0));
        let luma = |c: [u8; 3]| 0.299 * c[0] as f32 + 0.587 * c[1] as f32 + 0.114 * c[2] as f32;
        let l: Vec<f32> = (0..=20).map(|k| luma(colormap(k as f32 / 20.0))).collect();
        assert!(l.windows(2).all(|w| w[1] > w[0]), "{l:?}");
        assert_eq!(depth_rgb(0.5), colormap(1.0));
        assert_eq!(depth_rgb(10.0), colormap(0.5));
        assert_eq!(depth_rgb(1e4), colormap(0.0));
    }

    #[test]
    fn known_pixels_of_a_tiny_scan() {
        let g = grid();
        let map = LabelMap::semantic_kitti();
        let before = scan();
        let mut after = before.clone();
        after
            .append(
                &Scan::from_xyzi(vec![[0.0, -5.0, 0.0, 0.0]])
                    .with_labels(vec![19], None)
                    .unwrap()
                    .mark_created(),
            )
            .unwrap();
        let img = before_after(&g, &before, &after, map);
        assert_eq!(row_scale(&g), 1);
        assert_eq!((img.width, img.height), (8, 5 * 2 + 4 * GAP));
        let panel = |k: usize| k * (2 + GAP);
        // Depth before: the nearer forward point owns column 4; +y is column 2.
        assert_eq!(img.get(4, panel(0)), depth_rgb(10.0));
        assert_eq!(img.get(2, panel(0)), colormap(1.0));
        assert_eq!(img.get(6, panel(0)), EMPTY_RGB);
        assert_eq!(img.get(4, panel(0) + 1), EMPTY_RGB);
        // Classes before: car, road.
        assert_eq!(img.get(4, panel(1)), map.color_rgb(0));
        assert_eq!(img.get(2, panel(1)), map.color_rgb(8));
        // The separator.
        assert_eq!(img.get(0, 2), GAP_RGB);
        // After: the created point at −y (column 6) is ignore, dark grey, and marked.
        assert_eq!(img.get(6, panel(2)), depth_rgb(5.0));
        assert_eq!(img.get(6, panel(3)), IGNORE_RGB);
        assert_eq!(img.get(6, panel(4)), CREATED_RGB);
        assert_eq!(img.get(4, panel(4)), MEASURED_RGB);
        assert_eq!(img.get(0, panel(4)), EMPTY_RGB);
    }

    #[test]
    fn unlabelled_scans_get_three_panels_and_rows_scale() {
        let g = FrustumGrid::new(&SensorProfile::kitti64(), 2, 32).unwrap();
        assert_eq!(row_scale(&g), 4);
        let scale = |h, w| row_scale(&FrustumGrid::new(&SensorProfile::kitti64(), h, w).unwrap());
        assert_eq!((scale(64, 512), scale(64, 2048), scale(32, 480), scale(32, 1920)), (2, 4, 3, 8));
        assert_eq!((scale(300, 64), scale(8, 4096)), (1, 32));
        let mut s = scan();
        s.semantic = None;
        let img = before_after(&g, &s, &s, LabelMap::semantic_kitti());
        assert_eq!((img.width, img.height), (32, 3 * 2 * 4 + 2 * GAP));
        // Forward is column 16; its row is repeated 4 times.
        for y in 0..4 {
            assert_eq!(img.get(16, y), depth_rgb(10.0));
        }
        assert_eq!(img.get(16, 4), EMPTY_RGB);
    }

    #[test]
    fn png_round_trips() {
        let img = RgbImage {
            width: 3,
            height: 2,
            pixels: vec![[1, 2, 3], [4, 5, 6], [7, 8, 9], [255, 0, 0], [0, 255, 0], [0, 0, 255]],
        };
        let bytes = encode_png(&img).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes)).read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height, info.color_type), (3, 2, png::ColorType::Rgb));
        assert_eq!(&buf[..info.buffer_size()], img.pixels.as_flattened());
    }
}
