//! PNG charts of experiment results: learning curves ([`line_chart`]) and bars per grid cell
//! ([`bar_chart`]).
//!
//! Text is drawn with the Ubuntu Light font embedded in `epaint_default_fonts` (registered once
//! with plotters' pure-Rust `ab_glyph` renderer as "sans-serif"), so charts have text on a
//! machine without any installed fonts. Each chart is rendered into an RGB buffer, encoded with
//! `png` into a temporary file beside the target and renamed into place, so a reader never
//! sees a half-written PNG. Output is a pure function of the input: the same call gives the same
//! bytes.

use std::fs;
use std::io::BufWriter;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::FontTransform;

/// One line of a line chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// One bar: mean with an optional ± std error bar.
#[derive(Debug, Clone, PartialEq)]
pub struct Bar {
    pub label: String,
    pub mean: f64,
    pub std: Option<f64>,
}

/// Why a chart could not be written; every message names the target file.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("chart {}: not a file path", path.display())]
    NotAFile { path: PathBuf },
    #[error("chart {}: the embedded font could not be loaded", path.display())]
    Font { path: PathBuf },
    #[error("chart {}: drawing failed: {message}", path.display())]
    Draw { path: PathBuf, message: String },
    #[error("chart {}: PNG encoding failed: {source}", path.display())]
    Encode { path: PathBuf, source: png::EncodingError },
    #[error("chart {}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
}

/// Font family every text element uses; also plotters' default, so nothing falls back to a
/// family that has no font.
const FONT: &str = "sans-serif";
/// Line-chart size in pixels.
const LINE_SIZE: (u32, u32) = (1000, 600);
/// Rows above the plot reserved for the title whether or not it is empty, so an empty title
/// does not move the plot.
const TITLE_ROWS: u32 = 50;
/// Series colours (Tableau 10): distinct, colour-blind tolerant; more series cycle.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
/// Series with at most this many points also get a dot per point (sparse validation curves,
/// single points that a line cannot show).
const MARKER_MAX_POINTS: usize = 40;
/// Longer bar labels are cut (with "…") so the label area stays bounded.
const MAX_LABEL_CHARS: usize = 40;

/// Registers the embedded font once per process; false if plotters rejected it.
fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT).is_ok()
    })
}

/// Colour of series `i`.
fn series_color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Learning curves (e.g. validation mIoU or training loss against step), one coloured line per
/// series with a legend. Non-finite points are skipped; with no finite point at all the chart
/// says "no data".
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), PlotError> {
    let cleaned: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|s| s.points.iter().copied().filter(|&(x, y)| usable(x) && usable(y)).collect())
        .collect();
    let xs = cleaned.iter().flatten().map(|p| p.0);
    let ys = cleaned.iter().flatten().map(|p| p.1);
    let ranges = bounds(xs).zip(bounds(ys));
    render(path, LINE_SIZE, |root| {
        draw_title(root, title)?;
        let Some(((x0, x1), (y0, y1))) = ranges else {
            return draw_no_data(root);
        };
        let (xr, yr) = (padded(x0, x1, 0.0), padded(y0, y1, 0.05));
        let mut chart = ChartBuilder::on(root)
            .margin(10)
            .margin_top(TITLE_ROWS as i32)
            .margin_right(30)
            .x_label_area_size(55)
            .y_label_area_size(80)
            .build_cartesian_2d(xr, yr)?;
        chart
            .configure_mesh()
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 18))
            .x_desc(x_label)
            .y_desc(y_label)
            .draw()?;
        for (i, (s, pts)) in series.iter().zip(&cleaned).enumerate() {
            let color = series_color(i);
            let line = chart.draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))?;
            line.label(s.name.as_str())
                .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 20, y + 4)], color.filled()));
            if pts.len() <= MARKER_MAX_POINTS {
                chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
            }
        }
        if series.iter().any(|s| !s.name.is_empty()) {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .label_font((FONT, 15))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.5))
                .draw()?;
        }
        Ok(())
    })
}

/// Bars per cell with ± std error bars and the mean printed above each bar; labels under the
/// bars shrink with the count and turn vertical when they do not fit. The image widens with
/// the count of bars; a bar with a non-finite mean is left out (its label stays) and an empty
/// list gives a chart saying "no data".
pub fn bar_chart(path: &Path, title: &str, y_label: &str, bars: &[Bar]) -> Result<(), PlotError> {
    let n = bars.len();
    let labels: Vec<String> = bars.iter().map(|b| shorten(&b.label)).collect();
    // (bottom, mean, top) of each finite bar: the error bar, or the mean alone.
    let spans: Vec<Option<(f64, f64, f64)>> = bars
        .iter()
        .map(|b| {
            usable(b.mean).then(|| {
                let s = b.std.filter(|s| usable(*s)).map_or(0.0, f64::abs);
                (b.mean - s, b.mean, b.mean + s)
            })
        })
        .collect();
    let (label_size, value_size) = match n {
        0..=8 => (16.0, 15.0),
        9..=14 => (14.0, 13.0),
        _ => (12.0, 12.0),
    };
    let width = LINE_SIZE.0.max(160 + 60 * n as u32);
    let slot = (width - 160) as f64 / n.max(1) as f64;
    // Text widths come from the registered font, so they are only known once it is loaded.
    let widest = if font_ready() {
        let font = (FONT, label_size).into_font();
        labels.iter().map(|l| font.box_size(l).map_or(0, |(w, _)| w)).max().unwrap_or(0)
    } else {
        0
    };
    let vertical = widest as f64 > slot * 0.9;
    let label_area = if vertical { widest + 20 } else { 40 };
    let height = LINE_SIZE.1 - 40 + label_area;
    // The y-range holds zero (bars start there), every error bar and room for the values.
    let lo = spans.iter().flatten().map(|s| s.0).fold(0.0, f64::min);
    let hi = spans.iter().flatten().map(|s| s.2).fold(0.0, f64::max);
    render(path, (width, height), |root| {
        draw_title(root, title)?;
        if n == 0 {
            return draw_no_data(root);
        }
        let head = (hi - lo).max(f64::MIN_POSITIVE) * 0.1;
        let yr = padded(if lo < 0.0 { lo - head } else { lo }, if hi > 0.0 { hi + head } else { hi }, 0.0);
        let mut chart = ChartBuilder::on(root)
            .margin(10)
            .margin_top(TITLE_ROWS as i32)
            .margin_right(30)
            .x_label_area_size(label_area)
            .y_label_area_size(80)
            .build_cartesian_2d(-0.5..n as f64 - 0.5, yr)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 18))
            .y_desc(y_label)
            .draw()?;
        let bar_color = series_color(0);
        let half = 0.35;
        chart.draw_series(spans.iter().enumerate().filter_map(|(i, s)| {
            let x = i as f64;
            s.map(|(_, m, _)| Rectangle::new([(x - half, 0.0), (x + half, m)], bar_color.filled()))
        }))?;
        // Drawn by hand: plotters' ErrorBar also puts a circle on the mean.
        let whisker = (slot * 0.12).clamp(3.0, 8.0) as i32;
        for (i, (s, b)) in spans.iter().zip(bars).enumerate() {
            let (Some((bot, _, top)), Some(_)) = (*s, b.std.filter(|s| usable(*s))) else { continue };
            let ((x, y0), (_, y1)) =
                (chart.backend_coord(&(i as f64, bot)), chart.backend_coord(&(i as f64, top)));
            let style = BLACK.stroke_width(2);
            root.draw(&PathElement::new(vec![(x, y0), (x, y1)], style))?;
            for y in [y0, y1] {
                root.draw(&PathElement::new(vec![(x - whisker, y), (x + whisker, y)], style))?;
            }
        }
        let value_style = TextStyle::from((FONT, value_size).into_font()).color(&BLACK);
        for (i, s) in spans.iter().enumerate() {
            let Some((bot, m, top)) = *s else { continue };
            // ab_glyph draws glyphs about a quarter of the size above their layout box, hence the
            // larger gap under a negative bar.
            let (anchor, at, dy) =
                if m >= 0.0 { (VPos::Bottom, top, -4) } else { (VPos::Top, bot, 4 + value_size as i32 / 3) };
            let (px, py) = chart.backend_coord(&(i as f64, at));
            let style = value_style.pos(Pos::new(HPos::Center, anchor));
            root.draw(&Text::new(format_value(m), (px, py + dy), style))?;
        }
        let (_, axis_y) = chart.backend_coord(&(0.0, chart.y_range().start));
        let label_style = TextStyle::from((FONT, label_size).into_font()).color(&BLACK);
        let label_style = if vertical {
            // Reads bottom to top, ending just under the bar.
            label_style.transform(FontTransform::Rotate270).pos(Pos::new(HPos::Right, VPos::Center))
        } else {
            label_style.pos(Pos::new(HPos::Center, VPos::Top))
        };
        for (i, label) in labels.iter().enumerate() {
            let (px, _) = chart.backend_coord(&(i as f64, 0.0));
            root.draw(&Text::new(label.as_str(), (px, axis_y + 8), label_style.clone()))?;
        }
        Ok(())
    })
}

/// A value plotters can place: finite and far enough from the f64 limits that spans and
/// padding stay finite.
fn usable(v: f64) -> bool {
    v.is_finite() && v.abs() <= 1e300
}

/// Smallest and largest value, or None for no values.
fn bounds(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// `lo..hi` widened by `frac` of its span on each side; an empty span is widened by a tenth of
/// the value (1 at zero) so constant curves still get an axis.
fn padded(lo: f64, hi: f64, frac: f64) -> Range<f64> {
    let span = hi - lo;
    if span > 0.0 {
        (lo - span * frac)..(hi + span * frac)
    } else {
        let pad = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
        (lo - pad)..(hi + pad)
    }
}

/// The mean as printed above a bar: about four significant digits.
fn format_value(v: f64) -> String {
    match v.abs() {
        a if a >= 1000.0 => format!("{v:.0}"),
        a if a >= 100.0 => format!("{v:.1}"),
        a if a >= 1.0 => format!("{v:.2}"),
        _ => format!("{v:.3}"),
    }
}

/// `label` cut to [`MAX_LABEL_CHARS`] characters.
fn shorten(label: &str) -> String {
    if label.chars().count() <= MAX_LABEL_CHARS {
        label.to_string()
    } else {
        label.chars().take(MAX_LABEL_CHARS - 1).chain(['…']).collect()
    }
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult = Result<(), DrawingAreaErrorKind<<BitMapBackend<'static> as DrawingBackend>::ErrorType>>;

/// The title centred in the reserved rows.
fn draw_title(root: &Area, title: &str) -> DrawResult {
    let style =
        TextStyle::from((FONT, 24).into_font()).color(&BLACK).pos(Pos::new(HPos::Center, VPos::Center));
    root.draw(&Text::new(title, (root.dim_in_pixel().0 as i32 / 2, TITLE_ROWS as i32 / 2), style))
}

/// "no data" in the middle of the chart.
fn draw_no_data(root: &Area) -> DrawResult {
    let (w, h) = root.dim_in_pixel();
    let style =
        TextStyle::from((FONT, 28).into_font()).color(&BLACK).pos(Pos::new(HPos::Center, VPos::Center));
    root.draw(&Text::new("no data", (w as i32 / 2, h as i32 / 2), style))
}

/// Draws with `draw` on a white `size` canvas and writes it to `path` as a PNG, atomically.
fn render(path: &Path, size: (u32, u32), draw: impl FnOnce(&Area) -> DrawResult) -> Result<(), PlotError> {
    let name = path.file_name().ok_or_else(|| PlotError::NotAFile { path: path.to_path_buf() })?;
    if !font_ready() {
        return Err(PlotError::Font { path: path.to_path_buf() });
    }
    let mut rgb = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        draw(&root)
            .and_then(|()| root.present())
            .map_err(|e| PlotError::Draw { path: path.to_path_buf(), message: e.to_string() })?;
    }
    let io_err = |source| PlotError::Io { path: path.to_path_buf(), source };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir).map_err(io_err)?;
    }
    let tmp = path.with_file_name(format!(".{}.tmp{}", name.to_string_lossy(), std::process::id()));
    let result = write_png(&tmp, size, &rgb).and_then(|()| fs::rename(&tmp, path).map_err(WriteError::Io));
    result.map_err(|e| {
        let _ = fs::remove_file(&tmp);
        match e {
            WriteError::Io(source) => io_err(source),
            WriteError::Encode(source) => PlotError::Encode { path: path.to_path_buf(), source },
        }
    })
}

/// A failure of [`write_png`], before the target path is attached.
enum WriteError {
    Io(std::io::Error),
    Encode(png::EncodingError),
}

/// Encodes the RGB buffer into a new file at `tmp` and syncs it, so the rename publishes
/// complete bytes.
fn write_png(tmp: &Path, (w, h): (u32, u32), rgb: &[u8]) -> Result<(), WriteError> {
    let file = fs::File::create(tmp).map_err(WriteError::Io)?;
    let mut out = BufWriter::new(file);
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(WriteError::Encode)?;
    writer.write_image_data(rgb).map_err(WriteError::Encode)?;
    writer.finish().map_err(WriteError::Encode)?;
    let file = out.into_inner().map_err(|e| WriteError::Io(e.into_error()))?;
    file.sync_all().map_err(WriteError::Io)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A decoded chart.
    struct Image {
        width: u32,
        height: u32,
        rgb: Vec<u8>,
    }

    impl Image {
        fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
            let i = (y as usize * self.width as usize + x as usize) * 3;
            [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
        }
        fn pixels(&self) -> impl Iterator<Item = [u8; 3]> + '_ {
            self.rgb.chunks_exact(3).map(|p| [p[0], p[1], p[2]])
        }
        fn non_white(&self) -> usize {
            self.pixels().filter(|p| *p != [255, 255, 255]).count()
        }
        fn count(&self, c: RGBColor) -> usize {
            self.pixels().filter(|p| *p == [c.0, c.1, c.2]).count()
        }
        /// Rows (top, bottom) of the pixels that differ from `other`'s; None if none do.
        fn diff_rows(&self, other: &Image) -> Option<(u32, u32)> {
            assert_eq!((self.width, self.height), (other.width, other.height));
            let rows =
                (0..self.height).filter(|&y| (0..self.width).any(|x| self.pixel(x, y) != other.pixel(x, y)));
            bounds(rows.map(f64::from)).map(|(a, b)| (a as u32, b as u32))
        }
    }

    fn decode(path: &Path) -> Image {
        let decoder = png::Decoder::new(std::io::BufReader::new(fs::File::open(path).unwrap()));
        let mut reader = decoder.read_info().unwrap();
        let mut rgb = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut rgb).unwrap();
        assert_eq!((info.color_type, info.bit_depth), (png::ColorType::Rgb, png::BitDepth::Eight));
        rgb.truncate(info.buffer_size());
        Image { width: info.width, height: info.height, rgb }
    }

    fn curves() -> Vec<Series> {
        let curve = |name: &str, f: fn(f64) -> f64| Series {
            name: name.into(),
            points: (0..50).map(|i| (i as f64 * 100.0, f(i as f64))).collect(),
        };
        vec![
            curve("baseline", |i| 30.0 + 30.0 * (1.0 - (-i / 10.0).exp())),
            curve("+FrustumMix", |i| 32.0 + 32.0 * (1.0 - (-i / 9.0).exp())),
            curve("+RangeInterp", |i| 31.0 + 34.0 * (1.0 - (-i / 12.0).exp())),
        ]
    }

    fn bars(n: usize) -> Vec<Bar> {
        (0..n)
            .map(|i| Bar {
                label: format!("cell lr={} bs={}", i % 4, 2 << (i % 3)),
                mean: 50.0 + i as f64,
                std: (i % 2 == 0).then_some(1.5),
            })
            .collect()
    }

    fn line(dir: &Path, name: &str, title: &str, series: &[Series]) -> Image {
        let p = dir.join(name);
        line_chart(&p, title, "step", "val mIoU (%)", series).unwrap();
        decode(&p)
    }

    fn bar(dir: &Path, name: &str, title: &str, bars: &[Bar]) -> Image {
        let p = dir.join(name);
        bar_chart(&p, title, "mIoU (%)", bars).unwrap();
        decode(&p)
    }

    /// Names in `dir` other than `keep`: temporaries left behind.
    fn leftovers(dir: &Path, keep: &[&str]) -> Vec<String> {
        fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| !keep.contains(&n.as_str()))
            .collect()
    }

    #[test]
    fn line_chart_size_content_and_colours() {
        let dir = tempfile::tempdir().unwrap();
        let img = line(dir.path(), "curves.png", "Validation mIoU", &curves());
        assert_eq!((img.width, img.height), LINE_SIZE);
        assert!(img.non_white() > 5_000, "{} non-white pixels", img.non_white());
        for i in 0..3 {
            let n = img.count(series_color(i));
            assert!(n > 200, "series {i}: {n} pixels of its colour");
        }
        assert_eq!(img.count(series_color(3)), 0, "no fourth series, no fourth colour");
        assert_eq!(leftovers(dir.path(), &["curves.png"]), Vec::<String>::new());
    }

    #[test]
    fn title_is_drawn_in_the_title_rows_only() {
        let dir = tempfile::tempdir().unwrap();
        let with = line(dir.path(), "a.png", "Validation mIoU", &curves());
        let without = line(dir.path(), "b.png", "", &curves());
        let (top, bottom) = with.diff_rows(&without).expect("the title changes pixels");
        assert!(bottom < TITLE_ROWS, "title pixels in rows {top}..={bottom}");
        // Text, not a smear: many changed pixels, several of them dark.
        let changed: Vec<_> = with.pixels().zip(without.pixels()).filter(|(a, b)| a != b).collect();
        assert!(changed.len() > 300, "{} changed pixels", changed.len());
        assert!(changed.iter().filter(|(a, _)| a.iter().all(|&c| c < 100)).count() > 50);
    }

    #[test]
    fn axis_labels_and_legend_are_drawn() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.png");
        line_chart(&p, "t", "step", "loss", &curves()).unwrap();
        let a = decode(&p);
        line_chart(&p, "t", "", "", &curves()).unwrap();
        let b = decode(&p);
        assert!(a.diff_rows(&b).is_some(), "axis descriptions change pixels");
        let mut unnamed = curves();
        unnamed.iter_mut().for_each(|s| s.name.clear());
        let c = line(dir.path(), "y.png", "t", &unnamed);
        assert!(a.pixels().zip(c.pixels()).filter(|(x, y)| x != y).count() > 300, "legend text drawn");
    }

    #[test]
    fn renders_are_byte_identical() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.png"), dir.path().join("b.png"));
        line_chart(&a, "t", "x", "y", &curves()).unwrap();
        line_chart(&b, "t", "x", "y", &curves()).unwrap();
        assert_eq!(fs::read(&a).unwrap(), fs::read(&b).unwrap());
        bar_chart(&a, "t", "y", &bars(12)).unwrap();
        bar_chart(&b, "t", "y", &bars(12)).unwrap();
        assert_eq!(fs::read(&a).unwrap(), fs::read(&b).unwrap());
    }

    #[test]
    fn overwrites_atomically_and_creates_the_folder() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/deeper/chart.png");
        line_chart(&p, "first", "x", "y", &curves()).unwrap();
        let first = fs::read(&p).unwrap();
        bar_chart(&p, "second", "y", &bars(3)).unwrap();
        assert_ne!(fs::read(&p).unwrap(), first);
        assert_eq!(leftovers(p.parent().unwrap(), &["chart.png"]), Vec::<String>::new());
    }

    #[test]
    fn failures_name_the_path_and_leave_nothing() {
        let dir = tempfile::tempdir().unwrap();
        // The target is an existing folder: the rename fails after the temporary was written.
        let target = dir.path().join("taken");
        fs::create_dir(&target).unwrap();
        fs::write(target.join("keep"), b"x").unwrap();
        let e = line_chart(&target, "t", "x", "y", &curves()).unwrap_err();
        assert!(matches!(e, PlotError::Io { .. }), "{e}");
        assert!(e.to_string().contains("taken"), "{e}");
        assert_eq!(leftovers(dir.path(), &["taken"]), Vec::<String>::new());
        let e = bar_chart(Path::new("/"), "t", "y", &bars(2)).unwrap_err();
        assert!(matches!(e, PlotError::NotAFile { .. }), "{e}");
    }

    #[test]
    fn line_edge_cases_do_not_panic() {
        let dir = tempfile::tempdir().unwrap();
        let blank_no_data = line(dir.path(), "none.png", "", &[]);
        assert_eq!((blank_no_data.width, blank_no_data.height), LINE_SIZE);
        assert!(blank_no_data.non_white() > 100, "'no data' is written");
        let nan = Series { name: "nan".into(), points: vec![(f64::NAN, 1.0), (1.0, f64::INFINITY)] };
        let all_nan = line(dir.path(), "nan.png", "", std::slice::from_ref(&nan));
        // Only the legend entry differs from the empty chart: no axes without data.
        assert!(all_nan.non_white() > 100);
        let single = Series { name: "one".into(), points: vec![(3.0, 0.5)] };
        let img = line(dir.path(), "single.png", "t", std::slice::from_ref(&single));
        assert!(img.count(series_color(0)) > 40, "the single point is a visible dot");
        let flat = Series { name: "flat".into(), points: (0..10).map(|i| (i as f64, 0.7)).collect() };
        let zero = Series { name: "zero".into(), points: (0..10).map(|i| (i as f64, 0.0)).collect() };
        let mixed = Series {
            name: "gaps".into(),
            points: vec![(0.0, 1.0), (1.0, f64::NAN), (f64::NAN, 2.0), (3.0, 2.0), (1e308, -1e308)],
        };
        let img = line(dir.path(), "edge.png", "t", &[flat, zero, mixed, nan, single]);
        for i in 0..3 {
            assert!(img.count(series_color(i)) > 100, "series {i} drawn");
        }
        let many: Vec<Series> = (0..14)
            .map(|i| Series { name: format!("s{i}"), points: vec![(0.0, i as f64), (1.0, i as f64 + 1.0)] })
            .collect();
        line(dir.path(), "many.png", "t", &many);
        let huge = Series { name: "h".into(), points: vec![(0.0, 1e300), (1.0, -1e300), (2.0, 5e-324)] };
        line(dir.path(), "huge.png", "t", &[huge]);
        assert_eq!(
            leftovers(dir.path(), &["none.png", "nan.png", "single.png", "edge.png", "many.png", "huge.png"]),
            Vec::<String>::new()
        );
    }

    #[test]
    fn bar_chart_size_content_and_text() {
        let dir = tempfile::tempdir().unwrap();
        let img = bar(dir.path(), "bars.png", "mIoU per cell", &bars(4));
        assert_eq!(img.width, LINE_SIZE.0);
        assert!(img.count(series_color(0)) > 20_000, "bars are filled");
        let untitled = bar(dir.path(), "b.png", "", &bars(4));
        let (_, bottom) = img.diff_rows(&untitled).unwrap();
        assert!(bottom < TITLE_ROWS);
        // Values above the bars and labels under them: changing them changes pixels.
        let mut other = bars(4);
        other[1].label = "something else".into();
        let relabelled = bar(dir.path(), "c.png", "mIoU per cell", &other);
        let (top, _) = img.diff_rows(&relabelled).unwrap();
        assert!(top > img.height / 2, "labels are under the bars, changed rows from {top}");
        other[1].mean += 0.5;
        other[1].label = bars(4)[1].label.clone();
        let revalued = bar(dir.path(), "d.png", "mIoU per cell", &other);
        assert!(img.diff_rows(&revalued).is_some());
    }

    #[test]
    fn many_bars_widen_the_image_and_turn_labels() {
        let dir = tempfile::tempdir().unwrap();
        let img = bar(dir.path(), "twenty.png", "t", &bars(20));
        assert!(img.width > LINE_SIZE.0, "width {}", img.width);
        assert!(img.height > LINE_SIZE.1, "vertical labels need a taller label area: {}", img.height);
        assert!(img.count(series_color(0)) > 20_000);
        let few = bar(dir.path(), "two.png", "t", &bars(2));
        assert_eq!((few.width, few.height), LINE_SIZE);
    }

    #[test]
    fn bar_edge_cases_do_not_panic() {
        let dir = tempfile::tempdir().unwrap();
        let empty = bar(dir.path(), "empty.png", "t", &[]);
        assert!(empty.non_white() > 100, "'no data' is written");
        let b = |label: &str, mean: f64, std: Option<f64>| Bar { label: label.into(), mean, std };
        let cases: Vec<Vec<Bar>> = vec![
            vec![b("zero", 0.0, None), b("zero too", 0.0, Some(0.0))],
            vec![b("equal", 5.0, None), b("equal", 5.0, None)],
            vec![b("neg", -3.0, Some(1.0)), b("pos", 2.0, Some(-0.5))],
            vec![
                b("nan", f64::NAN, Some(1.0)),
                b("nan std", 1.0, Some(f64::NAN)),
                b("inf", f64::INFINITY, None),
            ],
            vec![b("only nan", f64::NAN, None)],
            vec![b(&"a very long label indeed ".repeat(8), 1.0, None), b("", 2.0, None)],
            vec![b("tiny", 1e-12, Some(1e-13)), b("huge", 1e12, None)],
        ];
        for (i, bars) in cases.iter().enumerate() {
            let img = bar(dir.path(), &format!("{i}.png"), "t", bars);
            assert!(img.non_white() > 1_000, "case {i}");
        }
    }

    #[test]
    fn helpers() {
        assert_eq!(padded(1.0, 3.0, 0.5), 0.0..4.0);
        assert_eq!(padded(0.0, 0.0, 0.05), -1.0..1.0);
        assert_eq!(padded(10.0, 10.0, 0.05), 9.0..11.0);
        assert_eq!(format_value(64.1234), "64.12");
        assert_eq!(format_value(0.51234), "0.512");
        assert_eq!(format_value(-1234.6), "-1235");
        assert_eq!(shorten("abc"), "abc");
        assert_eq!(shorten(&"x".repeat(50)).chars().count(), MAX_LABEL_CHARS);
        assert_eq!(bounds([2.0, -1.0, 5.0].into_iter()), Some((-1.0, 5.0)));
        assert_eq!(bounds(std::iter::empty()), None);
    }
}
