//! Distances between BEV points and polylines.

/// Shortest distance from `p` to the polyline through `line` (segments
/// between consecutive points); a single point is a degenerate polyline.
/// `f64::INFINITY` for an empty one.
///
/// # Units
/// Whatever the coordinates are in (metres here).
pub fn distance_to_polyline(p: [f64; 2], line: &[[f64; 2]]) -> f64 {
    match line {
        [] => f64::INFINITY,
        [only] => (p[0] - only[0]).hypot(p[1] - only[1]),
        _ => line
            .windows(2)
            .map(|w| distance_to_segment(p, w[0], w[1]))
            .fold(f64::INFINITY, f64::min),
    }
}

/// The distance from `p` to the segment `a`-`b` (to `a` when the segment has no length).
pub fn distance_to_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (abx, aby) = (b[0] - a[0], b[1] - a[1]);
    let len2 = abx * abx + aby * aby;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * abx + (p[1] - a[1]) * aby) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (cx, cy) = (a[0] + t * abx, a[1] + t * aby);
    (p[0] - cx).hypot(p[1] - cy)
}

/// Length along the polyline of the point on it nearest to `p`.
pub fn arc_position(p: [f64; 2], line: &[[f64; 2]]) -> f64 {
    let mut best = (f64::INFINITY, 0.0);
    let mut walked = 0.0;
    for w in line.windows(2) {
        let (a, b) = (w[0], w[1]);
        let (abx, aby) = (b[0] - a[0], b[1] - a[1]);
        let len = abx.hypot(aby);
        let t = if len > 0.0 {
            (((p[0] - a[0]) * abx + (p[1] - a[1]) * aby) / (len * len)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let d = distance_to_segment(p, a, b);
        if d < best.0 {
            best = (d, walked + t * len);
        }
        walked += len;
    }
    best.1
}

/// The point at arc length `s` along the polyline (clamped to its ends).
pub fn point_at_arc(line: &[[f64; 2]], s: f64) -> Option<[f64; 2]> {
    let first = *line.first()?;
    let mut walked = 0.0;
    for w in line.windows(2) {
        let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        if walked + len >= s && len > 0.0 {
            let t = ((s - walked) / len).clamp(0.0, 1.0);
            return Some([
                w[0][0] + t * (w[1][0] - w[0][0]),
                w[0][1] + t * (w[1][1] - w[0][1]),
            ]);
        }
        walked += len;
    }
    Some(if s <= 0.0 { first } else { *line.last()? })
}

/// The sum of the segment lengths (0 for fewer than two points).
pub fn polyline_length(line: &[[f64; 2]]) -> f64 {
    line.windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances() {
        let line = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]];
        assert_eq!(distance_to_polyline([5.0, 1.75], &line), 1.75);
        assert_eq!(distance_to_polyline([-3.0, 4.0], &line), 5.0);
        assert_eq!(distance_to_polyline([12.0, 5.0], &line), 2.0);
        assert_eq!(distance_to_polyline([1.0, 1.0], &[]), f64::INFINITY);
        assert_eq!(arc_position([12.0, 5.0], &line), 15.0);
        assert_eq!(point_at_arc(&line, 15.0), Some([10.0, 5.0]));
        assert_eq!(point_at_arc(&line, 99.0), Some([10.0, 10.0]));
        assert_eq!(polyline_length(&line), 20.0);
    }
}
