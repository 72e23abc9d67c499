//! The arrow prompt: solid red, a filled triangular head, sized for the image
//! (scaled from 1600 px wide), its tip on the centre of the object's 2D box
//! (the object's visible region in the image), its tail outside the box, the
//! whole arrow inside the image.

use image::Rgb;
use imageproc::drawing::draw_polygon_mut;
use imageproc::point::Point;
use rand::seq::SliceRandom;

use crate::geometry::Rect;

pub const ARROW_RGB: [u8; 3] = [255, 0, 0];

/// Sizes in pixels for a 1600-pixel-wide image; scaled with the width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArrowStyle {
    /// Shaft thickness.
    pub shaft_width_px: f64,
    /// Arrowhead length, from its base to the tip.
    pub head_length_px: f64,
    /// Arrowhead width at its base.
    pub head_width_px: f64,
    /// The shortest arrow laid out (tail to tip).
    pub min_length_px: f64,
    /// How far outside the box the tail must be.
    pub clearance_px: f64,
}

impl ArrowStyle {
    /// The style for an image `width_px` wide: the 1600-pixel sizes scaled.
    pub fn for_width(width_px: u32) -> ArrowStyle {
        let s = f64::from(width_px) / 1600.0;
        ArrowStyle {
            shaft_width_px: 10.0 * s,
            head_length_px: 36.0 * s,
            head_width_px: 34.0 * s,
            min_length_px: 130.0 * s,
            clearance_px: 14.0 * s,
        }
    }
}

/// An arrow from `tail` to `tip`, pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arrow {
    /// Tail point, pixels (x, y).
    pub tail: [f64; 2],
    /// Tip point, inside the target's 2D box.
    pub tip: [f64; 2],
    /// Its sizes.
    pub style: ArrowStyle,
}

impl Arrow {
    /// Shaft quadrilateral and head triangle, in pixels.
    pub fn polygons(&self) -> ([[f64; 2]; 4], [[f64; 2]; 3]) {
        let (dx, dy) = (self.tip[0] - self.tail[0], self.tip[1] - self.tail[1]);
        let len = dx.hypot(dy).max(1e-9);
        let (ux, uy) = (dx / len, dy / len);
        let (nx, ny) = (-uy, ux);
        let s = &self.style;
        let neck = [
            self.tip[0] - ux * s.head_length_px,
            self.tip[1] - uy * s.head_length_px,
        ];
        let hw = s.shaft_width_px / 2.0;
        let shaft = [
            [self.tail[0] + nx * hw, self.tail[1] + ny * hw],
            [neck[0] + nx * hw, neck[1] + ny * hw],
            [neck[0] - nx * hw, neck[1] - ny * hw],
            [self.tail[0] - nx * hw, self.tail[1] - ny * hw],
        ];
        let hh = s.head_width_px / 2.0;
        let head = [
            self.tip,
            [neck[0] + nx * hh, neck[1] + ny * hh],
            [neck[0] - nx * hh, neck[1] - ny * hh],
        ];
        (shaft, head)
    }

    /// Every vertex of the arrow, pixels.
    pub fn vertices(&self) -> Vec<[f64; 2]> {
        let (shaft, head) = self.polygons();
        shaft.into_iter().chain(head).collect()
    }
}

/// Lay an arrow out for a box: the tip at the box centre, the tail along one of
/// 16 directions (tried in a seeded order) at the shortest length that clears
/// the box by `clearance_px` (and at least `min_length_px`), the first whose
/// whole arrow lies inside the image. `None` when no direction fits.
pub fn layout_arrow(
    box_2d: &Rect,
    width_px: u32,
    height_px: u32,
    rng: &mut impl rand::Rng,
) -> Option<Arrow> {
    let style = ArrowStyle::for_width(width_px);
    let tip = [(box_2d.x1 + box_2d.x2) / 2.0, (box_2d.y1 + box_2d.y2) / 2.0];
    let (w, h) = (f64::from(width_px), f64::from(height_px));
    let mut dirs: Vec<usize> = (0..16).collect();
    dirs.shuffle(rng);
    for d in dirs {
        let angle = std::f64::consts::TAU * d as f64 / 16.0;
        let (ux, uy) = (angle.cos(), angle.sin());
        // Distance from the centre to the box edge along the direction.
        let half = [(box_2d.x2 - box_2d.x1) / 2.0, (box_2d.y2 - box_2d.y1) / 2.0];
        let tx = if ux.abs() > 1e-12 {
            half[0] / ux.abs()
        } else {
            f64::INFINITY
        };
        let ty = if uy.abs() > 1e-12 {
            half[1] / uy.abs()
        } else {
            f64::INFINITY
        };
        let to_edge = tx.min(ty);
        let length = (to_edge + style.clearance_px + style.shaft_width_px).max(style.min_length_px);
        let arrow = Arrow {
            tail: [tip[0] + ux * length, tip[1] + uy * length],
            tip,
            style,
        };
        let inside = arrow
            .vertices()
            .iter()
            .all(|p| p[0] >= 0.0 && p[0] <= w - 1.0 && p[1] >= 0.0 && p[1] <= h - 1.0);
        if inside {
            return Some(arrow);
        }
    }
    None
}

fn points(poly: &[[f64; 2]]) -> Vec<Point<i32>> {
    let mut pts: Vec<Point<i32>> = poly
        .iter()
        .map(|p| Point::new(p[0].round() as i32, p[1].round() as i32))
        .collect();
    pts.dedup();
    while pts.len() > 1 && pts.first() == pts.last() {
        pts.pop();
    }
    pts
}

/// Draw the arrow (filled, solid red).
pub fn draw_arrow<C>(img: &mut image::ImageBuffer<Rgb<u8>, C>, arrow: &Arrow)
where
    C: std::ops::Deref<Target = [u8]> + std::ops::DerefMut,
{
    let (shaft, head) = arrow.polygons();
    for poly in [&shaft[..], &head[..]] {
        let pts = points(poly);
        if pts.len() >= 3 {
            draw_polygon_mut(img, &pts, Rgb(ARROW_RGB));
        }
    }
}
