//! The picture `saqa show` makes of one pair (and `saqa gallery` of each), for a person to check it: the
//! six camera images as the model sees them (3 x 2, quarter size) beside a
//! bird's-eye view of the scene (x forward is up, y left is left) with the
//! answer's geometry drawn in.
//!
//! The view is fitted to the ego and everything the answer names (its
//! objects, points and future positions), so a target 80 m away is in view:
//! at least 30 m across, square, with a margin. A grid (5, 10, 20 or 50 m, so
//! that about six lines cross the view), a scale bar of one grid step, and
//! the ego's heading (an arrowhead at its front) make distances readable.
//!
//! BEV colours: white ego box, blue lane centerlines, grey object boxes, red
//! and labelled (class, numbered when several) for the objects the answer
//! names; SP-01's point green for Yes and magenta for No; SR-01's lane yellow
//! with its three points; SR-02's sector tinted; SR-03 a line between the two
//! objects; SR-04 a cyan line to the future position.

use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage, imageops};
use imageproc::drawing::{
    draw_filled_circle_mut, draw_hollow_polygon_mut, draw_line_segment_mut, draw_polygon_mut,
};
use imageproc::point::Point;

use crate::generate::QaRecord;
use crate::scene::Keyframe;
use crate::tasks::{ObjectTarget, Sector, Target};

use crate::render::font::{draw_text, text_width};

const BEV_PX: u32 = 600;
const TILE_W: u32 = 400;
const TILE_H: u32 = 225;

/// Where each camera goes in a 3 x 2 grid of a pair (`saqa show`, `saqa
/// gallery`): front row left to right, back row as seen from behind.
pub const LAYOUT: [&str; 6] = [
    "CAM_FRONT_LEFT",
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_BACK_LEFT",
    "CAM_BACK",
    "CAM_BACK_RIGHT",
];

/// A record's image path that leaves its root (the folder of `qa.jsonl`
/// for rendered images, the dataroot for originals).
#[derive(Debug, thiserror::Error)]
#[error("record {id}: image path {path:?} of {camera} {problem}")]
pub struct ImagePathError {
    /// The record.
    pub id: String,
    /// The path as the record gives it.
    pub path: String,
    /// Its camera.
    pub camera: crate::scene::CameraChannel,
    /// How it leaves its root.
    pub problem: crate::files::PathProblem,
}

/// Why `saqa show` will not write its picture where it was asked to.
#[derive(Debug, thiserror::Error)]
pub enum PictureOutError {
    /// The name does not end in `.png` (the picture is a PNG).
    #[error("--out {path:?}: the picture is a PNG, so its name must end in .png")]
    NotPng {
        /// The destination as given.
        path: PathBuf,
    },
    /// The destination is one of the inputs, or inside the dataroot.
    #[error("--out {path:?} is {what}; write the picture elsewhere")]
    Input {
        /// The destination as given.
        path: PathBuf,
        /// Which input it is.
        what: String,
    },
    /// Something other than a PNG file stands where the picture would go.
    #[error("--out {path:?} exists and is not a PNG picture; it is left as it is")]
    NotAPicture {
        /// The destination as given.
        path: PathBuf,
    },
}

/// Check that the picture may be written to `out`: a `.png` name, not the
/// QA file `qa`, not inside `dataroot` (whose map rasters are PNGs), and not
/// replacing anything but a PNG file (a camera image, a table or a folder is
/// never overwritten). Paths are compared after resolving symbolic links.
pub fn check_picture_out(out: &Path, qa: &Path, dataroot: &Path) -> Result<(), PictureOutError> {
    if !out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        return Err(PictureOutError::NotPng {
            path: out.to_path_buf(),
        });
    }
    let input = |what: String| PictureOutError::Input {
        path: out.to_path_buf(),
        what,
    };
    let resolve = crate::output::resolved;
    if let Some(o) = resolve(out) {
        if resolve(qa).is_some_and(|q| q == o) {
            return Err(input(format!("the QA file {}", qa.display())));
        }
        if resolve(dataroot).is_some_and(|d| o.starts_with(&d)) {
            return Err(input(format!("inside the dataroot {}", dataroot.display())));
        }
    }
    match std::fs::symlink_metadata(out) {
        Err(_) => Ok(()),
        Ok(m) if m.is_file() && is_png_file(out) => Ok(()),
        Ok(_) => Err(PictureOutError::NotAPicture {
            path: out.to_path_buf(),
        }),
    }
}

fn is_png_file(path: &Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok_and(|()| head == *b"\x89PNG\r\n\x1a\n")
}

/// The camera images of `record`, in its `images` order: a rendered image
/// from `qa_dir` (the folder of its `qa.jsonl`), an original from the
/// dataroot, `None` where the file cannot be read or decoded (drawn grey).
/// A path that leaves its root is an error, never read.
pub fn record_images(
    record: &QaRecord,
    qa_dir: &std::path::Path,
    dataroot: &std::path::Path,
) -> Result<Vec<Option<RgbImage>>, ImagePathError> {
    // Every path is checked before any file is read.
    let files = record
        .images
        .iter()
        .map(|i| {
            i.file(qa_dir, dataroot).map_err(|problem| ImagePathError {
                id: record.id.clone(),
                path: i.path.clone(),
                camera: i.camera,
                problem,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(files
        .iter()
        .map(|path| {
            crate::render::read_regular_file(path)
                .ok()
                .and_then(|bytes| image::load_from_memory(&bytes).ok())
                .map(|img| img.to_rgb8())
        })
        .collect())
}

/// `images`: the record's camera images, in its `images` order (missing ones grey).
pub fn show_picture(record: &QaRecord, scene: &Keyframe, images: &[Option<RgbImage>]) -> RgbImage {
    let mut canvas = RgbImage::from_pixel(
        3 * TILE_W + BEV_PX,
        BEV_PX.max(2 * TILE_H),
        Rgb([30, 30, 30]),
    );
    for (img_ref, img) in record.images.iter().zip(images) {
        let Some(i) = LAYOUT.iter().position(|c| *c == img_ref.camera.name()) else {
            continue;
        };
        let tile = match img {
            Some(img) => imageops::resize(img, TILE_W, TILE_H, imageops::FilterType::Triangle),
            None => RgbImage::from_pixel(TILE_W, TILE_H, Rgb([90, 90, 90])),
        };
        let (col, row) = ((i % 3) as i64, (i / 3) as i64);
        imageops::overlay(
            &mut canvas,
            &tile,
            col * i64::from(TILE_W),
            row * i64::from(TILE_H) + 75,
        );
    }
    let bev = bird_eye_view(record, scene);
    imageops::overlay(&mut canvas, &bev, i64::from(3 * TILE_W), 0);
    canvas
}

/// The fitted view: ego-frame metres to BEV pixels.
#[derive(Debug, Clone, Copy)]
struct View {
    /// The ego-frame point at the image centre.
    centre: [f64; 2],
    px_per_m: f64,
}

impl View {
    /// The smallest square view (at least 30 m across, a 12% margin) holding
    /// every point of `points`.
    fn fit(points: &[[f64; 2]]) -> View {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in points
            .iter()
            .filter(|p| p[0].is_finite() && p[1].is_finite())
        {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if lo[0] > hi[0] {
            (lo, hi) = ([-15.0; 2], [15.0; 2]);
        }
        let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(30.0) * 1.24;
        View {
            centre: [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0],
            px_per_m: f64::from(BEV_PX) / span,
        }
    }

    /// Metres across the view.
    fn span_m(&self) -> f64 {
        f64::from(BEV_PX) / self.px_per_m
    }

    fn px(&self, x: f64, y: f64) -> (f32, f32) {
        let c = f64::from(BEV_PX) / 2.0;
        (
            (c - (y - self.centre[1]) * self.px_per_m) as f32,
            (c - (x - self.centre[0]) * self.px_per_m) as f32,
        )
    }

    /// The grid step: 5, 10, 20 or 50 m, the smallest giving at most eight lines across.
    fn grid_m(&self) -> f64 {
        [5.0, 10.0, 20.0, 50.0]
            .into_iter()
            .find(|g| self.span_m() / g <= 8.0)
            .unwrap_or(100.0)
    }
}

fn corners(center: [f64; 3], size_lwh: [f64; 3], yaw_deg: f64) -> [[f64; 2]; 4] {
    let (s, c) = yaw_deg.to_radians().sin_cos();
    let (hl, hw) = (size_lwh[0] / 2.0, size_lwh[1] / 2.0);
    [(hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw)]
        .map(|(dx, dy)| [center[0] + c * dx - s * dy, center[1] + s * dx + c * dy])
}

fn box_points(view: &View, center: [f64; 3], size_lwh: [f64; 3], yaw_deg: f64) -> Vec<Point<f32>> {
    corners(center, size_lwh, yaw_deg)
        .iter()
        .map(|p| {
            let (u, v) = view.px(p[0], p[1]);
            Point::new(u, v)
        })
        .collect()
}

fn fill_box(img: &mut RgbImage, view: &View, o: &ObjectTarget, rgb: [u8; 3]) {
    let pts: Vec<Point<i32>> = box_points(view, o.center, o.size_lwh, o.yaw_deg)
        .iter()
        .map(|p| Point::new(p.x.round() as i32, p.y.round() as i32))
        .collect();
    let mut dedup = pts.clone();
    dedup.dedup();
    if dedup.len() >= 3 && dedup.first() != dedup.last() {
        draw_polygon_mut(img, &dedup, Rgb(rgb));
    } else if let Some(p) = dedup.first() {
        // Too small at this scale to be a polygon: a dot, so it still shows.
        draw_filled_circle_mut(img, (p.x, p.y), 2, Rgb(rgb));
    }
}

/// The ego box (nuScenes' ego: rear axle at the origin).
fn ego_box() -> ObjectTarget {
    ObjectTarget {
        annotation_token: String::new(),
        instance_token: String::new(),
        class: crate::scene::DetectionClass::Car,
        center: [1.485793, 0.0, 0.0],
        size_lwh: [4.084, 1.85, 1.5],
        yaw_deg: 0.0,
        camera: None,
        box_2d: None,
    }
}

/// The objects the answer names, and the other points it is about.
fn answer_geometry(target: &Target) -> (Vec<&ObjectTarget>, Vec<[f64; 2]>) {
    match target {
        Target::DrivablePoint { point, .. } => (Vec::new(), vec![*point]),
        Target::Object { object } | Target::NearestInSector { object, .. } => {
            (vec![object], Vec::new())
        }
        Target::LaneObjects {
            query_points,
            objects,
            ..
        } => (objects.iter().collect(), query_points.to_vec()),
        Target::Distance { objects, .. } => (objects.iter().collect(), Vec::new()),
        Target::FuturePosition {
            object, position, ..
        } => (vec![object], vec![*position]),
    }
}

/// The bird's-eye view of a pair's answer (600 x 600), as `saqa show` draws it.
pub fn bird_eye_view(record: &QaRecord, scene: &Keyframe) -> RgbImage {
    let mut img = RgbImage::from_pixel(BEV_PX, BEV_PX, Rgb([15, 18, 24]));
    let (targets, points) = answer_geometry(&record.target);
    let ego = ego_box();
    let mut extent: Vec<[f64; 2]> = corners(ego.center, ego.size_lwh, 0.0).to_vec();
    for o in &targets {
        extent.extend(corners(o.center, o.size_lwh, o.yaw_deg));
    }
    extent.extend(points.iter().copied());
    let view = View::fit(&extent);
    let half = view.span_m() / 2.0;
    let (x0, x1) = (view.centre[0] - half, view.centre[0] + half);
    let (y0, y1) = (view.centre[1] - half, view.centre[1] + half);

    if let Target::NearestInSector { sector, .. } = &record.target {
        let (sx, sy) = match sector {
            Sector::FrontLeft => (1.0, 1.0),
            Sector::FrontRight => (1.0, -1.0),
            Sector::BackLeft => (-1.0, 1.0),
            Sector::BackRight => (-1.0, -1.0),
        };
        let far = 2.0 * view.span_m();
        let pts: Vec<Point<i32>> = [
            (0.0, 0.0),
            (far * sx, 0.0),
            (far * sx, far * sy),
            (0.0, far * sy),
        ]
        .iter()
        .map(|(x, y)| view.px(*x, *y))
        .map(|(u, v)| Point::new(u as i32, v as i32))
        .collect();
        draw_polygon_mut(&mut img, &pts, Rgb([40, 40, 70]));
    }
    let step = view.grid_m();
    let grey = Rgb([45, 45, 50]);
    let mut m = (x0 / step).ceil() * step;
    while m <= x1 {
        draw_line_segment_mut(&mut img, view.px(m, y0), view.px(m, y1), grey);
        m += step;
    }
    let mut m = (y0 / step).ceil() * step;
    while m <= y1 {
        draw_line_segment_mut(&mut img, view.px(x0, m), view.px(x1, m), grey);
        m += step;
    }
    let highlight_lane = match &record.target {
        Target::LaneObjects { lane_id, .. } => Some(lane_id.as_str()),
        _ => None,
    };
    for lane in &scene.lanes {
        let rgb = if Some(lane.id.as_str()) == highlight_lane {
            [240, 210, 40]
        } else {
            [60, 110, 200]
        };
        for w in lane.points_in_ego.windows(2) {
            draw_line_segment_mut(
                &mut img,
                view.px(w[0].x, w[0].y),
                view.px(w[1].x, w[1].y),
                Rgb(rgb),
            );
        }
    }
    for o in &scene.objects {
        let b = &o.box_in_ego;
        let pts = box_points(
            &view,
            [b.center.x, b.center.y, b.center.z],
            b.size_lwh,
            b.yaw_rad().to_degrees(),
        );
        let rgb = if o.class.is_some() {
            [150, 150, 150]
        } else {
            [90, 90, 90]
        };
        draw_hollow_polygon_mut(&mut img, &pts, Rgb(rgb));
    }
    fill_box(&mut img, &view, &ego, [235, 235, 235]);
    // The ego's heading: an arrowhead ahead of its front bumper, pointing +x.
    let front = ego.center[0] + ego.size_lwh[0] / 2.0;
    let len = (12.0 / view.px_per_m).max(1.0);
    let head: Vec<Point<i32>> = [(front + len, 0.0), (front, len / 2.0), (front, -len / 2.0)]
        .iter()
        .map(|(x, y)| view.px(*x, *y))
        .map(|(u, v)| Point::new(u.round() as i32, v.round() as i32))
        .collect();
    draw_polygon_mut(&mut img, &head, Rgb([235, 235, 235]));

    const RED: [u8; 3] = [230, 40, 40];
    match &record.target {
        Target::DrivablePoint {
            point, drivable, ..
        } => {
            let (u, v) = view.px(point[0], point[1]);
            let rgb = if *drivable {
                [40, 220, 90]
            } else {
                [230, 40, 230]
            };
            draw_filled_circle_mut(&mut img, (u as i32, v as i32), 5, Rgb(rgb));
        }
        Target::LaneObjects { query_points, .. } => {
            for p in query_points {
                let (u, v) = view.px(p[0], p[1]);
                draw_filled_circle_mut(&mut img, (u as i32, v as i32), 4, Rgb([240, 210, 40]));
            }
        }
        Target::Distance { objects, .. } => {
            let (a, b) = (
                view.px(objects[0].center[0], objects[0].center[1]),
                view.px(objects[1].center[0], objects[1].center[1]),
            );
            draw_line_segment_mut(&mut img, a, b, Rgb([255, 255, 0]));
        }
        Target::FuturePosition {
            object, position, ..
        } => {
            let a = view.px(object.center[0], object.center[1]);
            let b = view.px(position[0], position[1]);
            draw_line_segment_mut(&mut img, a, b, Rgb([40, 220, 230]));
            draw_filled_circle_mut(&mut img, (b.0 as i32, b.1 as i32), 4, Rgb([40, 220, 230]));
        }
        Target::Object { .. } | Target::NearestInSector { .. } => {}
    }
    for (k, o) in targets.iter().enumerate() {
        fill_box(&mut img, &view, o, RED);
        let label = if targets.len() > 1 {
            format!("{} {}", k + 1, o.class.name())
        } else {
            o.class.name().to_string()
        };
        // Right of the box's rightmost corner, clamped into the image.
        let pts = box_points(&view, o.center, o.size_lwh, o.yaw_deg);
        let right = pts.iter().map(|p| p.x).fold(f32::MIN, f32::max) as i64 + 6;
        let top = pts.iter().map(|p| p.y).fold(f32::MAX, f32::min) as i64;
        let w = i64::from(text_width(&label, 2));
        let x = right.min(i64::from(BEV_PX) - w - 4).max(4);
        let y = top.clamp(4, i64::from(BEV_PX) - 20);
        draw_text(&mut img, x, y, &label, 2, [255, 120, 120]);
    }
    // Scale bar: one grid step, bottom left.
    let bar_px = (step * view.px_per_m).round() as i64;
    let (bx, by) = (16_i64, i64::from(BEV_PX) - 18);
    for t in 0..3 {
        draw_line_segment_mut(
            &mut img,
            (bx as f32, (by + t) as f32),
            ((bx + bar_px) as f32, (by + t) as f32),
            Rgb([235, 235, 235]),
        );
    }
    draw_text(
        &mut img,
        bx,
        by - 20,
        &format!("{step} m"),
        2,
        [235, 235, 235],
    );
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_view_fits_a_far_target_and_the_ego() {
        let far = View::fit(&[[-1.0, -1.0], [3.0, 1.0], [82.0, -10.0], [86.0, -8.0]]);
        for p in [[0.0, 0.0], [86.0, -10.0], [-1.0, 1.0]] {
            let (u, v) = far.px(p[0], p[1]);
            assert!(
                (0.0..BEV_PX as f32).contains(&u) && (0.0..BEV_PX as f32).contains(&v),
                "{p:?} -> {u}, {v}"
            );
        }
        assert_eq!(far.grid_m(), 20.0);
        let near = View::fit(&[[-1.0, -1.0], [3.0, 1.0]]);
        assert!((near.span_m() - 30.0 * 1.24).abs() < 1e-9);
        assert_eq!(near.grid_m(), 5.0);
    }
}
