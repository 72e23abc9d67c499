//! The picture `saqa show` makes of one pair, for a person to check it: the
//! six camera images as the model sees them (3 x 2, quarter size) beside a
//! bird's-eye view of the scene (x forward is up, y left is left, 100 x 100 m
//! around the ego) with the answer's geometry drawn in.
//!
//! BEV colours: grey grid every 10 m, white ego box, blue lane centerlines,
//! grey object boxes, red for what the answer names; SP-01's point green for
//! Yes and magenta for No; SR-01's lane yellow with its three points; SR-02's
//! sector tinted; SR-03 a line between the two objects; SR-04 a cyan line to
//! the future position.

use image::{Rgb, RgbImage, imageops};
use imageproc::drawing::{
    draw_filled_circle_mut, draw_hollow_polygon_mut, draw_line_segment_mut, draw_polygon_mut,
};
use imageproc::point::Point;

use crate::generate::QaRecord;
use crate::scene::Scene;
use crate::tasks::{ObjectTarget, Sector, Target};

const BEV_PX: u32 = 600;
const PX_PER_M: f32 = 6.0;
const TILE_W: u32 = 400;
const TILE_H: u32 = 225;

/// Where each camera goes: front row left to right, back row as seen from behind.
const LAYOUT: [&str; 6] = [
    "CAM_FRONT_LEFT",
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_BACK_LEFT",
    "CAM_BACK",
    "CAM_BACK_RIGHT",
];

/// `images`: the record's camera images, in its `images` order (missing ones grey).
pub fn show_picture(record: &QaRecord, scene: &Scene, images: &[Option<RgbImage>]) -> RgbImage {
    let mut canvas = RgbImage::from_pixel(
        3 * TILE_W + BEV_PX,
        BEV_PX.max(2 * TILE_H),
        Rgb([30, 30, 30]),
    );
    for (img_ref, img) in record.images.iter().zip(images) {
        let Some(i) = LAYOUT.iter().position(|c| *c == img_ref.camera) else {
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
    let bev = bev(record, scene);
    imageops::overlay(&mut canvas, &bev, i64::from(3 * TILE_W), 0);
    canvas
}

fn to_px(x: f64, y: f64) -> (f32, f32) {
    let c = BEV_PX as f32 / 2.0;
    (c - y as f32 * PX_PER_M, c - x as f32 * PX_PER_M)
}

fn box_points(center: [f64; 3], size_lwh: [f64; 3], yaw_deg: f64) -> Vec<Point<f32>> {
    let (s, c) = yaw_deg.to_radians().sin_cos();
    let (hl, hw) = (size_lwh[0] / 2.0, size_lwh[1] / 2.0);
    [(hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw)]
        .iter()
        .map(|(dx, dy)| {
            let (u, v) = to_px(center[0] + c * dx - s * dy, center[1] + s * dx + c * dy);
            Point::new(u, v)
        })
        .collect()
}

fn fill_box(img: &mut RgbImage, o: &ObjectTarget, rgb: [u8; 3]) {
    let pts: Vec<Point<i32>> = box_points(o.center, o.size_lwh, o.yaw_deg)
        .iter()
        .map(|p| Point::new(p.x.round() as i32, p.y.round() as i32))
        .collect();
    let mut dedup = pts.clone();
    dedup.dedup();
    if dedup.len() >= 3 && dedup.first() != dedup.last() {
        draw_polygon_mut(img, &dedup, Rgb(rgb));
    }
}

fn bev(record: &QaRecord, scene: &Scene) -> RgbImage {
    let mut img = RgbImage::from_pixel(BEV_PX, BEV_PX, Rgb([15, 18, 24]));
    if let Target::NearestInSector { sector, .. } = &record.target {
        let (sx, sy) = match sector {
            Sector::FrontLeft => (1.0, 1.0),
            Sector::FrontRight => (1.0, -1.0),
            Sector::BackLeft => (-1.0, 1.0),
            Sector::BackRight => (-1.0, -1.0),
        };
        let corners = [
            (0.0, 0.0),
            (50.0 * sx, 0.0),
            (50.0 * sx, 50.0 * sy),
            (0.0, 50.0 * sy),
        ];
        let pts: Vec<Point<i32>> = corners
            .iter()
            .map(|(x, y)| to_px(*x, *y))
            .map(|(u, v)| Point::new(u as i32, v as i32))
            .collect();
        draw_polygon_mut(&mut img, &pts, Rgb([40, 40, 70]));
    }
    for m in (-50..=50).step_by(10) {
        let (a, b) = (to_px(f64::from(m), -50.0), to_px(f64::from(m), 50.0));
        draw_line_segment_mut(&mut img, a, b, Rgb([45, 45, 50]));
        let (a, b) = (to_px(-50.0, f64::from(m)), to_px(50.0, f64::from(m)));
        draw_line_segment_mut(&mut img, a, b, Rgb([45, 45, 50]));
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
                to_px(w[0].x, w[0].y),
                to_px(w[1].x, w[1].y),
                Rgb(rgb),
            );
        }
    }
    for o in &scene.objects {
        let b = &o.box_in_ego;
        let pts = box_points(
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
    let ego = ObjectTarget {
        annotation_token: String::new(),
        instance_token: String::new(),
        class: crate::scene::DetectionClass::Car,
        center: [1.485793, 0.0, 0.0],
        size_lwh: [4.084, 1.85, 1.5],
        yaw_deg: 0.0,
        camera: None,
        box_2d: None,
    };
    fill_box(&mut img, &ego, [235, 235, 235]);
    const RED: [u8; 3] = [230, 40, 40];
    match &record.target {
        Target::DrivablePoint {
            point, drivable, ..
        } => {
            let (u, v) = to_px(point[0], point[1]);
            let rgb = if *drivable {
                [40, 220, 90]
            } else {
                [230, 40, 230]
            };
            draw_filled_circle_mut(&mut img, (u as i32, v as i32), 5, Rgb(rgb));
        }
        Target::Object { object } | Target::NearestInSector { object, .. } => {
            fill_box(&mut img, object, RED)
        }
        Target::LaneObjects {
            query_points,
            objects,
            ..
        } => {
            for o in objects {
                fill_box(&mut img, o, RED);
            }
            for p in query_points {
                let (u, v) = to_px(p[0], p[1]);
                draw_filled_circle_mut(&mut img, (u as i32, v as i32), 4, Rgb([240, 210, 40]));
            }
        }
        Target::Distance { objects, .. } => {
            for o in objects {
                fill_box(&mut img, o, RED);
            }
            let (a, b) = (
                to_px(objects[0].center[0], objects[0].center[1]),
                to_px(objects[1].center[0], objects[1].center[1]),
            );
            draw_line_segment_mut(&mut img, a, b, Rgb([255, 255, 0]));
        }
        Target::FuturePosition {
            object, position, ..
        } => {
            fill_box(&mut img, object, RED);
            let a = to_px(object.center[0], object.center[1]);
            let b = to_px(position[0], position[1]);
            draw_line_segment_mut(&mut img, a, b, Rgb([40, 220, 230]));
            draw_filled_circle_mut(&mut img, (b.0 as i32, b.1 as i32), 4, Rgb([40, 220, 230]));
        }
    }
    img
}
