//! Rotated BEV boxes and their IoU by exact convex-polygon clipping.

/// A BEV rectangle: centre, length along its heading, width across it.
///
/// # Units
/// Metres and radians (counter-clockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BevBox {
    /// Centre x.
    pub x: f64,
    /// Centre y.
    pub y: f64,
    /// Extent along the box's heading.
    pub length: f64,
    /// Extent across the heading.
    pub width: f64,
    /// Heading, counter-clockwise from +x.
    pub yaw_rad: f64,
}

impl BevBox {
    /// From a 3D box's centre and `[l, w, h]` size with its yaw in degrees (the answer convention).
    pub fn from_center_size_yaw_deg(center: [f64; 3], size_lwh: [f64; 3], yaw_deg: f64) -> BevBox {
        BevBox {
            x: center[0],
            y: center[1],
            length: size_lwh[0],
            width: size_lwh[1],
            yaw_rad: yaw_deg.to_radians(),
        }
    }

    /// Corners counter-clockwise: centre + R(yaw) (+-l/2, +-w/2).
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (s, c) = self.yaw_rad.sin_cos();
        let (hl, hw) = (self.length / 2.0, self.width / 2.0);
        [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)]
            .map(|(dx, dy)| [self.x + c * dx - s * dy, self.y + s * dx + c * dy])
    }

    fn valid(&self) -> bool {
        [self.x, self.y, self.length, self.width, self.yaw_rad]
            .iter()
            .all(|v| v.is_finite())
            && self.length > 0.0
            && self.width > 0.0
    }
}

/// Signed area (positive counter-clockwise).
pub fn polygon_area(p: &[[f64; 2]]) -> f64 {
    let n = p.len();
    (0..n)
        .map(|i| p[i][0] * p[(i + 1) % n][1] - p[(i + 1) % n][0] * p[i][1])
        .sum::<f64>()
        / 2.0
}

/// Intersection of two convex counter-clockwise polygons (Sutherland-Hodgman,
/// clipping `subject` by each edge of `clip`).
pub fn convex_intersection(subject: &[[f64; 2]], clip: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut out = subject.to_vec();
    for i in 0..clip.len() {
        if out.is_empty() {
            break;
        }
        let (a, b) = (clip[i], clip[(i + 1) % clip.len()]);
        let side = |p: [f64; 2]| (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
        let input = std::mem::take(&mut out);
        for j in 0..input.len() {
            let (cur, prev) = (input[j], input[(j + input.len() - 1) % input.len()]);
            let (sc, sp) = (side(cur), side(prev));
            if (sc >= 0.0) != (sp >= 0.0) {
                let t = sp / (sp - sc);
                out.push([
                    prev[0] + t * (cur[0] - prev[0]),
                    prev[1] + t * (cur[1] - prev[1]),
                ]);
            }
            if sc >= 0.0 {
                out.push(cur);
            }
        }
    }
    out
}

/// IoU = I / (A + B - I) of two BEV boxes; 0 when either has a non-finite
/// number or a non-positive size.
pub fn bev_iou(a: &BevBox, b: &BevBox) -> f64 {
    if !a.valid() || !b.valid() {
        return 0.0;
    }
    let inter = convex_intersection(&a.corners(), &b.corners());
    let i = if inter.len() >= 3 {
        polygon_area(&inter).abs()
    } else {
        0.0
    };
    let union = a.length * a.width + b.length * b.width - i;
    if union <= 0.0 {
        0.0
    } else {
        (i / union).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(x: f64, y: f64, l: f64, w: f64, yaw_deg: f64) -> BevBox {
        BevBox {
            x,
            y,
            length: l,
            width: w,
            yaw_rad: yaw_deg.to_radians(),
        }
    }

    #[test]
    #[allow(clippy::approx_constant)] // 0.7071068 is the book's fixed value (docs/src/evaluation.md), to 7 places.
    fn spec_fixed_values() {
        assert!(
            (bev_iou(&b(0.0, 0.0, 4.0, 2.0, 0.0), &b(0.0, 0.0, 4.0, 2.0, 90.0)) - 1.0 / 3.0).abs()
                < 1e-12
        );
        assert!(
            (bev_iou(&b(0.0, 0.0, 4.0, 2.0, 0.0), &b(1.0, 0.0, 4.0, 2.0, 0.0)) - 0.6).abs() < 1e-12
        );
        assert!(
            (bev_iou(&b(0.0, 0.0, 2.0, 2.0, 0.0), &b(0.0, 0.0, 2.0, 2.0, 45.0)) - 0.7071068).abs()
                < 5e-8
        );
        let v = bev_iou(
            &b(12.3, -4.5, 4.5, 1.9, -3.2),
            &b(12.0, -4.0, 4.2, 1.8, 5.0),
        );
        assert!((v - 0.5212680).abs() < 5e-8, "{v}");
    }

    #[test]
    fn boxes_with_collinear_or_shared_edges_overlap_once() {
        // A rotated box slid along its own heading by a quarter of its length
        // (two pairs of collinear edges): the overlap is 3/4 of the box.
        let a = b(4.341976, 2.256296, 4.424105, 0.697617, 49.99);
        let (s, c) = a.yaw_rad.sin_cos();
        let t = a.length / 4.0;
        let slid = BevBox {
            x: a.x + c * t,
            y: a.y + s * t,
            ..a
        };
        assert!((bev_iou(&a, &slid) - 0.75 / 1.25).abs() < 1e-12);
        // Equal boxes, every edge coinciding.
        assert!((bev_iou(&a, &a) - 1.0).abs() < 1e-12);
        // Axis-aligned: slid by 1 m (6 m2 of 8), and touching along an edge.
        let (p, q) = (b(0.0, 0.0, 4.0, 2.0, 0.0), b(1.0, 0.0, 4.0, 2.0, 0.0));
        assert!((bev_iou(&p, &q) - 6.0 / 10.0).abs() < 1e-12);
        assert_eq!(
            bev_iou(&b(0.0, 0.0, 2.0, 2.0, 0.0), &b(2.0, 0.0, 2.0, 2.0, 0.0)),
            0.0
        );
    }

    #[test]
    fn degenerate_inputs_give_zero() {
        let good = b(0.0, 0.0, 4.0, 2.0, 0.0);
        assert_eq!(bev_iou(&good, &b(0.0, 0.0, 0.0, 2.0, 0.0)), 0.0);
        assert_eq!(bev_iou(&good, &b(0.0, 0.0, -4.0, 2.0, 0.0)), 0.0);
        assert_eq!(bev_iou(&good, &b(f64::NAN, 0.0, 4.0, 2.0, 0.0)), 0.0);
        assert_eq!(bev_iou(&good, &b(0.0, 0.0, 4.0, f64::INFINITY, 0.0)), 0.0);
        assert_eq!(bev_iou(&good, &b(100.0, 0.0, 4.0, 2.0, 0.0)), 0.0);
        assert!((bev_iou(&good, &good) - 1.0).abs() < 1e-12);
    }
}
