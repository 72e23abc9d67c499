//! The pictures of a `saqa train` report: loss curves of every run with the
//! injection epoch marked, the gates' `tanh(g)` over training, and held-out
//! mIoU per distance group as bars.
//!
//! Drawn here with imageproc's line and rectangle drawing and the 5 x 7
//! bitmap font `saqa show` uses, not with plotters: plotters' bitmap backend
//! draws text only through a TrueType font (its `ttf` feature needs the
//! system's fontconfig and FreeType, `ab_glyph` a font file), and a chart
//! without its labels says nothing. These charts need no font file and no
//! system library.

use std::path::Path;

use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_filled_rect_mut, draw_line_segment_mut};
use imageproc::rect::Rect;

use super::ablation::{Row, TrainReport};
use super::error::TrainError;
use saqa::render::font::{draw_text, text_width};

const BG: [u8; 3] = [22, 24, 30];
const AXIS: [u8; 3] = [170, 170, 180];
const GRID: [u8; 3] = [48, 50, 60];
const TEXT: [u8; 3] = [230, 230, 235];
const PALETTE: [[u8; 3]; 12] = [
    [90, 170, 255],
    [255, 120, 90],
    [120, 220, 120],
    [240, 200, 70],
    [200, 120, 240],
    [80, 220, 220],
    [255, 150, 200],
    [180, 180, 120],
    [255, 255, 255],
    [150, 110, 70],
    [120, 130, 255],
    [200, 60, 60],
];

fn row_colour(row: Row) -> [u8; 3] {
    match row {
        Row::ImageOnly => PALETTE[0],
        Row::NoGate => PALETTE[1],
        Row::SingleGate => PALETTE[3],
        Row::MultiHeadGate => PALETTE[2],
        Row::TwoQFormers => PALETTE[4],
    }
}

/// A plot area with data ranges, drawn on an image.
struct Frame {
    img: RgbImage,
    left: f32,
    right: f32,
    top: f32,
    bottom: f32,
    x: (f64, f64),
    y: (f64, f64),
}

/// A "nice" tick step for a range.
fn tick_step(span: f64, ticks: f64) -> f64 {
    let raw = (span / ticks).max(1e-12);
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag)
}

fn label(v: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    format!("{v:.decimals$}")
}

impl Frame {
    /// `x_ticks`: label the x axis with numbers (line charts) or not (bars).
    fn new(
        title: &str,
        x_label: &str,
        y_label: &str,
        x: (f64, f64),
        y: (f64, f64),
        x_ticks: bool,
    ) -> Frame {
        let (w, h) = (900u32, 480u32);
        let mut img = RgbImage::from_pixel(w, h, Rgb(BG));
        let (left, right, top, bottom) = (80.0, w as f32 - 20.0, 40.0, h as f32 - 60.0);
        draw_text(&mut img, 80, 12, title, 2, TEXT);
        let mut f = Frame {
            img,
            left,
            right,
            top,
            bottom,
            x,
            y,
        };
        // Grid and tick labels.
        let ys = tick_step(y.1 - y.0, 6.0);
        let mut v = (y.0 / ys).ceil() * ys;
        while v <= y.1 + 1e-9 {
            let py = f.py(v);
            draw_line_segment_mut(&mut f.img, (left, py), (right, py), Rgb(GRID));
            let t = label(v, ys);
            let tw = text_width(&t, 1) as i64;
            draw_text(&mut f.img, left as i64 - 8 - tw, py as i64 - 4, &t, 1, TEXT);
            v += ys;
        }
        let xs = tick_step(x.1 - x.0, 10.0).max(1.0);
        let mut v = (x.0 / xs).ceil() * xs;
        while x_ticks && v <= x.1 + 1e-9 {
            let px = f.px(v);
            draw_line_segment_mut(&mut f.img, (px, top), (px, bottom), Rgb(GRID));
            let t = label(v, xs);
            let tw = text_width(&t, 1) as i64;
            draw_text(
                &mut f.img,
                px as i64 - tw / 2,
                bottom as i64 + 8,
                &t,
                1,
                TEXT,
            );
            v += xs;
        }
        draw_line_segment_mut(&mut f.img, (left, bottom), (right, bottom), Rgb(AXIS));
        draw_line_segment_mut(&mut f.img, (left, top), (left, bottom), Rgb(AXIS));
        let xw = text_width(x_label, 1) as i64;
        let cx = ((left + right) / 2.0) as i64;
        draw_text(&mut f.img, cx - xw / 2, h as i64 - 24, x_label, 1, TEXT);
        draw_text(&mut f.img, 8, 12 + 24, y_label, 1, TEXT);
        f
    }

    fn px(&self, x: f64) -> f32 {
        let t = (x - self.x.0) / (self.x.1 - self.x.0).max(1e-12);
        self.left + t as f32 * (self.right - self.left)
    }

    fn py(&self, y: f64) -> f32 {
        let t = (y - self.y.0) / (self.y.1 - self.y.0).max(1e-12);
        self.bottom - t as f32 * (self.bottom - self.top)
    }

    /// A polyline through `(x, y)` points, two pixels wide; dashed every other segment when `dashed`.
    fn line(&mut self, pts: &[(f64, f64)], rgb: [u8; 3], dashed: bool) {
        for (k, w) in pts.windows(2).enumerate() {
            if dashed && k % 2 == 1 {
                continue;
            }
            let (a, b) = (
                (self.px(w[0].0), self.py(w[0].1)),
                (self.px(w[1].0), self.py(w[1].1)),
            );
            for off in [0.0, 1.0] {
                draw_line_segment_mut(&mut self.img, (a.0, a.1 + off), (b.0, b.1 + off), Rgb(rgb));
            }
        }
    }

    fn vertical(&mut self, x: f64, rgb: [u8; 3], text: &str) {
        let px = self.px(x);
        for k in 0..((self.bottom - self.top) as i32 / 6) {
            let y0 = self.top + 6.0 * k as f32;
            draw_line_segment_mut(&mut self.img, (px, y0), (px, y0 + 3.0), Rgb(rgb));
        }
        draw_text(
            &mut self.img,
            px as i64 + 4,
            self.top as i64 + 4,
            text,
            1,
            rgb,
        );
    }

    /// Legend entries in the top right corner.
    fn legend(&mut self, entries: &[(String, [u8; 3])]) {
        let w = entries
            .iter()
            .map(|(t, _)| text_width(t, 1))
            .max()
            .unwrap_or(0) as i64;
        let x = self.right as i64 - w - 30;
        for (k, (t, rgb)) in entries.iter().enumerate() {
            let y = self.top as i64 + 6 + 14 * k as i64;
            let r = Rect::at(x as i32 - 4, y as i32).of_size(16, 4);
            draw_filled_rect_mut(&mut self.img, r, Rgb(*rgb));
            draw_text(&mut self.img, x + 18, y - 2, t, 1, TEXT);
        }
    }
}

fn range(values: impl Iterator<Item = f64>, pad: f64, floor_zero: bool) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let lo = if floor_zero { lo.min(0.0) } else { lo };
    let span = (hi - lo).max(1e-6);
    (
        lo - pad * span * f64::from(!floor_zero as u8),
        hi + pad * span,
    )
}

/// Training loss per epoch of every run, the injection epoch marked (top),
/// and each run's loss minus that of the image-only run of its seed (below:
/// exactly 0 before injection; a jump at it without a gate).
pub fn loss_curves(report: &TrainReport) -> RgbImage {
    let top = absolute_losses(report);
    let below = loss_differences(report);
    let mut img = RgbImage::from_pixel(top.width(), top.height() + below.height(), Rgb(BG));
    image::imageops::replace(&mut img, &top, 0, 0);
    image::imageops::replace(&mut img, &below, 0, i64::from(top.height()));
    img
}

fn loss_differences(report: &TrainReport) -> RgbImage {
    let base = |seed: u64| {
        report
            .rows
            .iter()
            .find(|r| r.row == Row::ImageOnly && r.seed == seed)
    };
    let diffs: Vec<(&super::ablation::RowReport, Vec<(f64, f64)>)> = report
        .rows
        .iter()
        .filter(|r| r.row != Row::ImageOnly)
        .filter_map(|r| {
            let b = base(r.seed)?;
            let pts = r
                .loss_curve
                .iter()
                .zip(&b.loss_curve)
                .enumerate()
                .map(|(i, (x, y))| (i as f64 + 1.0, x - y))
                .collect();
            Some((r, pts))
        })
        .collect();
    let (y0, y1) = range(
        diffs
            .iter()
            .flat_map(|(_, p)| p.iter().map(|q| q.1))
            .chain([0.0]),
        0.1,
        false,
    );
    let mut f = Frame::new(
        "loss minus the image-only loss of the same seed",
        "epoch",
        "difference",
        (1.0, report.epochs.max(2) as f64),
        (y0.min(-0.01), y1.max(0.01)),
        true,
    );
    if let Some(e) = report.rows.iter().find_map(|r| r.lidar_from_epoch) {
        f.vertical(e as f64 + 0.5, AXIS, "lidar injected");
    }
    let mut legend = Vec::new();
    for (r, pts) in &diffs {
        let c = row_colour(r.row);
        f.line(pts, c, r.seed % 2 == 1);
        legend.push((format!("{} seed {}", r.row.name(), r.seed), c));
    }
    f.legend(&legend);
    f.img
}

fn absolute_losses(report: &TrainReport) -> RgbImage {
    let runs = &report.rows;
    let (y0, y1) = range(
        runs.iter().flat_map(|r| r.loss_curve.iter().copied()),
        0.05,
        true,
    );
    let mut f = Frame::new(
        "training loss (mean of each epoch)",
        "epoch",
        "loss",
        (1.0, report.epochs.max(2) as f64),
        (y0, y1),
        true,
    );
    if let Some(e) = runs.iter().find_map(|r| r.lidar_from_epoch) {
        f.vertical(e as f64 + 0.5, AXIS, "lidar injected");
    }
    let mut legend = Vec::new();
    for r in runs {
        let pts: Vec<(f64, f64)> = r
            .loss_curve
            .iter()
            .enumerate()
            .map(|(i, v)| (i as f64 + 1.0, *v))
            .collect();
        let c = row_colour(r.row);
        f.line(&pts, c, r.seed % 2 == 1);
        legend.push((format!("{} seed {}", r.row.name(), r.seed), c));
    }
    f.legend(&legend);
    f.img
}

/// `tanh(g)` per layer and head, and the pointer's, over the epochs of the
/// gated runs of the first seed.
pub fn gate_openings(report: &TrainReport) -> RgbImage {
    let seed = report.rows.first().map_or(0, |r| r.seed);
    let gated: Vec<_> = report
        .rows
        .iter()
        .filter(|r| r.seed == seed && matches!(r.row, Row::SingleGate | Row::MultiHeadGate))
        .collect();
    let all = gated.iter().flat_map(|r| {
        r.gates
            .iter()
            .flatten()
            .flatten()
            .chain(r.pointer_gate.iter().flatten())
            .map(|g| f64::from(*g))
    });
    let (y0, y1) = range(all.chain([0.0]), 0.1, false);
    let mut f = Frame::new(
        &format!("gate openings tanh(g) per layer and head, and the pointer's (seed {seed})"),
        "epoch",
        "tanh(g)",
        (1.0, report.epochs.max(2) as f64),
        (y0.min(-0.05), y1.max(0.05)),
        true,
    );
    if let Some(e) = gated.iter().find_map(|r| r.lidar_from_epoch) {
        f.vertical(e as f64 + 0.5, AXIS, "lidar injected");
    }
    let mut legend = Vec::new();
    let mut colour = 0;
    for r in gated {
        let layers = r.gates.first().map_or(0, Vec::len);
        for l in 0..layers {
            let heads = r.gates[0][l].len();
            for h in 0..heads {
                let pts: Vec<(f64, f64)> = r
                    .gates
                    .iter()
                    .enumerate()
                    .map(|(e, g)| (e as f64 + 1.0, f64::from(g[l][h])))
                    .collect();
                let c = PALETTE[colour % PALETTE.len()];
                colour += 1;
                f.line(&pts, c, r.row == Row::SingleGate);
                let what = if heads == 1 {
                    format!("{} layer {}", r.row.name(), l + 1)
                } else {
                    format!("{} layer {} head {}", r.row.name(), l + 1, h + 1)
                };
                legend.push((what, c));
            }
        }
        let pointer: Vec<(f64, f64)> = r
            .pointer_gate
            .iter()
            .enumerate()
            .filter_map(|(e, g)| g.map(|g| (e as f64 + 1.0, f64::from(g))))
            .collect();
        if !pointer.is_empty() {
            let c = PALETTE[colour % PALETTE.len()];
            colour += 1;
            f.line(&pointer, c, r.row == Row::SingleGate);
            legend.push((format!("{} pointer", r.row.name()), c));
        }
    }
    f.legend(&legend);
    f.img
}

/// Held-out mIoU per distance group (and overall), one bar per row (the
/// mean over its seeds) with a whisker from its lowest to its highest seed.
pub fn miou_by_range(report: &TrainReport) -> RgbImage {
    let groups = ["0-15", "15-30", "30-45", "45-inf", "all"];
    let mut rows: Vec<Row> = report.rows.iter().map(|r| r.row).collect();
    rows.sort();
    rows.dedup();
    let values = |row: Row, g: &str| -> Vec<f64> {
        report
            .rows
            .iter()
            .filter(|r| r.row == row)
            .map(|r| {
                if g == "all" {
                    r.heldout_miou
                } else {
                    saqa::bench::grounding::DistanceRange::try_from(g.to_string())
                        .ok()
                        .and_then(|range| r.heldout_ranges.get(&range))
                        .map_or(0.0, |s| s.miou)
                }
            })
            .collect()
    };
    let mean = |row: Row, g: &str| -> f64 {
        let v = values(row, g);
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let top = rows
        .iter()
        .flat_map(|r| groups.iter().flat_map(move |g| values(*r, g)))
        .fold(0.0f64, f64::max);
    let mut f = Frame::new(
        "held-out miou by distance (m): seed mean and min to max",
        "distance group (m)",
        "miou",
        (0.0, groups.len() as f64),
        (0.0, (top * 1.15).max(0.05)),
        false,
    );
    let n = rows.len().max(1) as f64;
    for (gi, g) in groups.iter().enumerate() {
        for (ri, row) in rows.iter().enumerate() {
            let v = mean(*row, g);
            let x0 = f.px(gi as f64 + 0.1 + 0.8 * ri as f64 / n);
            let x1 = f.px(gi as f64 + 0.1 + 0.8 * (ri as f64 + 1.0) / n) - 2.0;
            let (y0, y1) = (f.py(v), f.bottom);
            if y1 - y0 >= 1.0 && x1 > x0 {
                let r = Rect::at(x0 as i32, y0 as i32).of_size((x1 - x0) as u32, (y1 - y0) as u32);
                draw_filled_rect_mut(&mut f.img, r, Rgb(row_colour(*row)));
            }
            let v = values(*row, g);
            if v.len() > 1 {
                let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let cx = (x0 + x1) / 2.0;
                let w = ((x1 - x0) / 4.0).max(1.0);
                let (ylo, yhi) = (f.py(lo), f.py(hi));
                draw_line_segment_mut(&mut f.img, (cx, ylo), (cx, yhi), Rgb(TEXT));
                for y in [ylo, yhi] {
                    draw_line_segment_mut(&mut f.img, (cx - w, y), (cx + w, y), Rgb(TEXT));
                }
            }
        }
        let cx = f.px(gi as f64 + 0.5) as i64;
        let tw = text_width(g, 1) as i64;
        draw_text(&mut f.img, cx - tw / 2, f.bottom as i64 + 22, g, 1, TEXT);
    }
    let legend: Vec<(String, [u8; 3])> = rows
        .iter()
        .map(|r| (r.name().to_string(), row_colour(*r)))
        .collect();
    f.legend(&legend);
    f.img
}

/// Write the three pictures into `dir`: loss.png, gates.png, miou_by_range.png.
pub fn write_all(report: &TrainReport, dir: &Path) -> Result<Vec<String>, TrainError> {
    let mut written = Vec::new();
    for (name, img) in [
        ("loss.png", loss_curves(report)),
        ("gates.png", gate_openings(report)),
        ("miou_by_range.png", miou_by_range(report)),
    ] {
        let mut png = Vec::new();
        image::ImageEncoder::write_image(
            image::codecs::png::PngEncoder::new(&mut png),
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )?;
        saqa::output::write_atomic(&dir.join(name), &png)?;
        written.push(name.to_string());
    }
    Ok(written)
}
