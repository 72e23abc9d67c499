//! 2D convex polygons: the convex hull of projected corners and its clipping
//! to the image, as nuscenes-devkit's `post_process_coords` does with shapely.

/// An axis-aligned rectangle `[x1, y1, x2, y2]` with `x1 <= x2`, `y1 <= y2`.
///
/// # Units
/// Pixels for image boxes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Left edge.
    pub x1: f64,
    /// Top edge.
    pub y1: f64,
    /// Right edge.
    pub x2: f64,
    /// Bottom edge.
    pub y2: f64,
}

impl Rect {
    /// `x2 - x1`.
    pub fn width(&self) -> f64 {
        self.x2 - self.x1
    }
    /// `y2 - y1`.
    pub fn height(&self) -> f64 {
        self.y2 - self.y1
    }
    /// `[x1, y1, x2, y2]`, the records' `box_2d`.
    pub fn to_array(self) -> [f64; 4] {
        [self.x1, self.y1, self.x2, self.y2]
    }
}

/// Convex hull (Andrew's monotone chain), counter-clockwise in a y-up sense,
/// without repeated or collinear vertices.
pub fn convex_hull(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut pts: Vec<[f64; 2]> = points.to_vec();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * pts.len());
    let n = pts.len();
    for pass in 0..2 {
        let start = hull.len();
        for k in 0..n {
            let p = if pass == 0 { pts[k] } else { pts[n - 1 - k] };
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Clip a convex polygon to a rectangle (Sutherland-Hodgman).
fn clip_to_rect(polygon: &[[f64; 2]], rect: &Rect) -> Vec<[f64; 2]> {
    // Each edge: (axis, bound, keep_greater).
    let edges = [
        (0, rect.x1, true),
        (0, rect.x2, false),
        (1, rect.y1, true),
        (1, rect.y2, false),
    ];
    let mut out = polygon.to_vec();
    let mut input = Vec::with_capacity(2 * polygon.len() + 4);
    for (axis, bound, keep_greater) in edges {
        let inside = |p: &[f64; 2]| {
            if keep_greater {
                p[axis] >= bound
            } else {
                p[axis] <= bound
            }
        };
        std::mem::swap(&mut input, &mut out);
        out.clear();
        for (i, cur) in input.iter().enumerate() {
            let prev = &input[(i + input.len() - 1) % input.len()];
            let (cin, pin) = (inside(cur), inside(prev));
            if cin != pin {
                let t = (bound - prev[axis]) / (cur[axis] - prev[axis]);
                let mut x = [
                    prev[0] + t * (cur[0] - prev[0]),
                    prev[1] + t * (cur[1] - prev[1]),
                ];
                x[axis] = bound;
                out.push(x);
            }
            if cin {
                out.push(*cur);
            }
        }
        if out.is_empty() {
            break;
        }
    }
    out
}

fn area(polygon: &[[f64; 2]]) -> f64 {
    let n = polygon.len();
    let twice: f64 = (0..n)
        .map(|i| {
            let (a, b) = (polygon[i], polygon[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum();
    twice.abs() / 2.0
}

/// The image box of projected points: the bounds of their convex hull
/// intersected with `[0, width] x [0, height]`; `None` when that intersection
/// has no area.
///
/// The devkit also reports no box for a hull that does not reach the image;
/// it crashes (shapely returns a line, which has no exterior) when the hull
/// only touches the image edge or is degenerate. Both give `None` here.
pub fn image_box_of_points(points: &[[f64; 2]], width: f64, height: f64) -> Option<Rect> {
    // Points all beyond one edge of the image: the clipped hull would be empty.
    let beyond = |f: &dyn Fn(&[f64; 2]) -> bool| points.iter().all(f);
    if points.len() < 3
        || beyond(&|p| p[0] < 0.0)
        || beyond(&|p| p[0] > width)
        || beyond(&|p| p[1] < 0.0)
        || beyond(&|p| p[1] > height)
    {
        return None;
    }
    let hull = convex_hull(points);
    if hull.len() < 3 {
        return None;
    }
    let canvas = Rect {
        x1: 0.0,
        y1: 0.0,
        x2: width,
        y2: height,
    };
    let clipped = clip_to_rect(&hull, &canvas);
    if clipped.len() < 3 || area(&clipped) <= 0.0 {
        return None;
    }
    let mut r = Rect {
        x1: f64::INFINITY,
        y1: f64::INFINITY,
        x2: f64::NEG_INFINITY,
        y2: f64::NEG_INFINITY,
    };
    for p in &clipped {
        r.x1 = r.x1.min(p[0]);
        r.y1 = r.y1.min(p[1]);
        r.x2 = r.x2.max(p[0]);
        r.y2 = r.y2.max(p[1]);
    }
    Some(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_drops_interior_points() {
        let h = convex_hull(&[
            [0.0, 0.0],
            [2.0, 0.0],
            [1.0, 1.0],
            [2.0, 2.0],
            [0.0, 2.0],
            [1.0, 0.0],
        ]);
        assert_eq!(h.len(), 4);
        assert!((area(&h) - 4.0).abs() < 1e-12);
    }

    #[test]
    fn box_is_clipped_to_canvas() {
        let r = image_box_of_points(
            &[[-50.0, 10.0], [100.0, -20.0], [120.0, 80.0], [-10.0, 60.0]],
            1600.0,
            900.0,
        )
        .unwrap();
        assert_eq!(r.x1, 0.0);
        assert_eq!(r.y1, 0.0);
        assert_eq!(r.x2, 120.0);
        assert_eq!(r.y2, 80.0);
    }

    #[test]
    fn triangle_clipping_cuts_the_corner() {
        // The hull's corner at (1700, 1000) is outside; the box ends where its edges cross the canvas.
        let r = image_box_of_points(
            &[[1500.0, 800.0], [1700.0, 800.0], [1500.0, 1000.0]],
            1600.0,
            900.0,
        )
        .unwrap();
        assert_eq!(r.to_array(), [1500.0, 800.0, 1600.0, 900.0]);
        let r = image_box_of_points(
            &[[1500.0, 800.0], [1700.0, 820.0], [1550.0, 850.0]],
            1600.0,
            900.0,
        )
        .unwrap();
        assert_eq!(r.to_array(), [1500.0, 800.0, 1600.0, 850.0]);
    }

    #[test]
    fn outside_or_touching_gives_none() {
        assert!(
            image_box_of_points(&[[-5.0, 0.0], [-1.0, 0.0], [-3.0, 5.0]], 1600.0, 900.0).is_none()
        );
        assert!(
            image_box_of_points(&[[-5.0, 0.0], [0.0, 0.0], [-3.0, 5.0]], 1600.0, 900.0).is_none()
        );
        assert!(image_box_of_points(&[[1.0, 1.0], [5.0, 5.0]], 1600.0, 900.0).is_none());
    }
}
