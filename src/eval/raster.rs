//! The BEV occupancy grid of the planning metrics: 1000 x 1000 cells of 0.1 m
//! around the ego origin, rasterised exactly as OpenCV's `fillPoly` (line type
//! 8, shift 0) and `line` do: every edge drawn 8-connected with OpenCV's line
//! iterator (clipped to the grid, run left to right), then the scan fill over
//! 16.16 fixed-point edges with truncated slopes, each row filling the cells
//! from ceil(x_left) to floor(x_right).
//! A cross-check against OpenCV itself is in `scripts/crosscheck`. Cells are
//! indexed (row = y, column = x).

/// Cells per side.
pub const GRID: usize = 1000;

/// The reference keeps its grid constants in float32.
pub fn dx() -> f64 {
    0.1f32 as f64
}
/// The metric position of the first cell's centre, -49.95 m (float32, as the reference).
pub fn bx() -> f64 {
    -49.95f32 as f64
}

/// How a metric point becomes a cell index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelRule {
    /// OmniDrive: `round_ties_even((v - bx + dx/2) / dx)`.
    Round,
    /// BEV-Planner: `trunc((v - bx) / dx)`.
    Trunc,
}

/// The cell index of metric coordinate `v` (metres) under `rule`.
pub fn to_cell(v: f64, rule: PixelRule) -> i64 {
    match rule {
        PixelRule::Round => ((v - bx() + dx() / 2.0) / dx()).round_ties_even() as i64,
        PixelRule::Trunc => ((v - bx()) / dx()).trunc() as i64,
    }
}

/// A square binary raster: [`GRID`] x [`GRID`] unless made with [`Grid::with_size`].
#[derive(Clone)]
pub struct Grid {
    cells: Vec<u8>,
    size: usize,
}

impl Default for Grid {
    fn default() -> Self {
        Grid::with_size(GRID)
    }
}

impl Grid {
    /// An empty `size` x `size` raster (drawing clips to it, as OpenCV clips to its image).
    pub fn with_size(size: usize) -> Grid {
        Grid {
            cells: vec![0; size * size],
            size,
        }
    }

    /// Whether the cell is set; cells outside the grid are not.
    pub fn get(&self, row: i64, col: i64) -> bool {
        let n = self.size as i64;
        (0..n).contains(&row)
            && (0..n).contains(&col)
            && self.cells[row as usize * self.size + col as usize] != 0
    }

    fn put(&mut self, row: i64, col: i64, v: u8) {
        let n = self.size as i64;
        if (0..n).contains(&row) && (0..n).contains(&col) {
            self.cells[row as usize * self.size + col as usize] = v;
        }
    }

    /// The number of set cells.
    pub fn count(&self) -> usize {
        self.cells.iter().filter(|c| **c != 0).count()
    }

    /// (set cells, sum of their flat indices, sum of their squares): a
    /// fingerprint for comparing rasters with another implementation.
    pub fn fingerprint(&self) -> (u64, u64, u64) {
        let mut f = (0u64, 0u64, 0u64);
        for (i, c) in self.cells.iter().enumerate() {
            if *c != 0 {
                let i = i as u64;
                f = (f.0 + 1, f.1 + i, f.2.wrapping_add(i * i));
            }
        }
        f
    }

    /// An 8-connected line between two cells, set to `v`: OpenCV's `line`
    /// (a `LineIterator` run left to right after clipping to the grid).
    pub fn line(&mut self, a: (i64, i64), b: (i64, i64), v: u8) {
        let (mut p1, mut p2) = (a, b);
        let size = self.size as i64;
        let outside = |p: (i64, i64)| p.0 < 0 || p.0 >= size || p.1 < 0 || p.1 >= size;
        if (outside(p1) || outside(p2)) && !clip_line(size, &mut p1, &mut p2) {
            return;
        }
        let (mut dx, mut dy) = (p2.0 - p1.0, p2.1 - p1.1);
        let (mut delta_x, mut delta_y) = (1i64, 1i64);
        if dx < 0 {
            // leftToRight: swap the ends instead of stepping left.
            dx = -dx;
            dy = -dy;
            std::mem::swap(&mut p1, &mut p2);
        }
        if dy < 0 {
            dy = -dy;
            delta_y = -1;
        }
        let vert = dy > dx;
        if vert {
            std::mem::swap(&mut dx, &mut dy);
            std::mem::swap(&mut delta_x, &mut delta_y);
        }
        let mut err = dx - (dy + dy);
        let (plus_delta, minus_delta) = (dx + dx, -(dy + dy));
        // Every step moves along the major axis; the minor axis moves when err < 0.
        let (major, minor) = if vert {
            ((0, delta_x), (delta_y, 0))
        } else {
            ((delta_x, 0), (0, delta_y))
        };
        let (mut x, mut y) = p1;
        for _ in 0..=dx {
            self.put(y, x, v);
            let step_minor = err < 0;
            err += minus_delta + if step_minor { plus_delta } else { 0 };
            x += major.0;
            y += major.1;
            if step_minor {
                x += minor.0;
                y += minor.1;
            }
        }
    }

    /// OpenCV `fillPoly` (8-connected, shift 0) of rings of (col, row) cells,
    /// even-odd across all rings together: every edge drawn as a line, then
    /// the scan fill over 16.16 fixed-point edges.
    pub fn fill_polygons(&mut self, rings: &[Vec<(i64, i64)>], v: u8) {
        const SHIFT: i64 = 16;
        const ONE: i64 = 1 << SHIFT;
        let size = self.size as i64;
        // (y0, y1, x at y0 in fixed point, dx per row)
        let mut edges: Vec<(i64, i64, i64, i64)> = Vec::new();
        for ring in rings {
            let Some(&last) = ring.last() else { continue };
            let mut pt0 = last;
            for &pt1 in ring {
                let (mut t0, mut t1) = (pt0, pt1);
                self.line(t0, t1, v);
                let (mut c0, mut c1) = ((pt0.0 << SHIFT, pt0.1), (pt1.0 << SHIFT, pt1.1));
                let outside = |p: (i64, i64)| p.0 < 0 || p.0 >= size || p.1 < 0 || p.1 >= size;
                // An edge reaching off the grid starts from its clipped ends:
                // as OpenCV does, the clipped x always, the clipped rows only
                // when they still differ.
                if outside(t0) || outside(t1) {
                    clip_line(size, &mut t0, &mut t1);
                    if t0.1 != t1.1 {
                        c0.1 = t0.1;
                        c1.1 = t1.1;
                    }
                    c0.0 = t0.0 << SHIFT;
                    c1.0 = t1.0 << SHIFT;
                }
                if pt0.1 != pt1.1 {
                    let dx = (c1.0 - c0.0) / (c1.1 - c0.1);
                    let edge = if pt0.1 < pt1.1 {
                        (pt0.1, pt1.1, c0.0 + (pt0.1 - c0.1) * dx, dx)
                    } else {
                        (pt1.1, pt0.1, c1.0 + (pt1.1 - c1.1) * dx, dx)
                    };
                    edges.push(edge);
                }
                pt0 = pt1;
            }
        }
        if edges.len() < 2 {
            return;
        }
        let y_min = edges.iter().map(|e| e.0).min().unwrap_or(0);
        let y_max = edges.iter().map(|e| e.1).max().unwrap_or(0).min(size);
        let mut xs: Vec<i64> = Vec::new();
        for y in y_min.max(0)..y_max {
            xs.clear();
            for &(y0, y1, x0, dx) in &edges {
                if y0 <= y && y < y1 {
                    xs.push(x0 + (y - y0) * dx);
                }
            }
            xs.sort_unstable();
            for pair in xs.chunks_exact(2) {
                // Cells whose index lies within [x_left, x_right].
                let (x1, x2) = ((pair[0] + ONE - 1) >> SHIFT, pair[1] >> SHIFT);
                if x1 < size && x2 >= 0 {
                    for x in x1.max(0)..=x2.min(size - 1) {
                        self.put(y, x, v);
                    }
                }
            }
        }
    }
}

/// OpenCV `clipLine` to a `size` x `size` image; false when nothing is inside.
fn clip_line(size: i64, p1: &mut (i64, i64), p2: &mut (i64, i64)) -> bool {
    let (right, bottom) = (size - 1, size - 1);
    let code = |p: &(i64, i64)| {
        i32::from(p.0 < 0)
            + i32::from(p.0 > right) * 2
            + i32::from(p.1 < 0) * 4
            + i32::from(p.1 > bottom) * 8
    };
    let (mut c1, mut c2) = (code(p1), code(p2));
    if (c1 & c2) == 0 && (c1 | c2) != 0 {
        if c1 & 12 != 0 {
            let a = if c1 < 8 { 0 } else { bottom };
            p1.0 += ((a - p1.1) as f64 * (p2.0 - p1.0) as f64 / (p2.1 - p1.1) as f64) as i64;
            p1.1 = a;
            c1 = i32::from(p1.0 < 0) + i32::from(p1.0 > right) * 2;
        }
        if c2 & 12 != 0 {
            let a = if c2 < 8 { 0 } else { bottom };
            p2.0 += ((a - p2.1) as f64 * (p2.0 - p1.0) as f64 / (p2.1 - p1.1) as f64) as i64;
            p2.1 = a;
            c2 = i32::from(p2.0 < 0) + i32::from(p2.0 > right) * 2;
        }
        if (c1 & c2) == 0 && (c1 | c2) != 0 {
            if c1 != 0 {
                let a = if c1 == 1 { 0 } else { right };
                p1.1 += ((a - p1.0) as f64 * (p2.1 - p1.1) as f64 / (p2.0 - p1.0) as f64) as i64;
                p1.0 = a;
                c1 = 0;
            }
            if c2 != 0 {
                let a = if c2 == 1 { 0 } else { right };
                p2.1 += ((a - p2.0) as f64 * (p2.1 - p1.1) as f64 / (p2.0 - p1.0) as f64) as i64;
                p2.0 = a;
                c2 = 0;
            }
        }
    }
    (c1 | c2) == 0
}

/// Corner cells (col, row) of a BEV box `[x, y, l, w, yaw_rad]`.
pub fn box_cells(b: &[f64; 5], rule: PixelRule) -> Vec<(i64, i64)> {
    let [x, y, l, w, yaw] = *b;
    let (s, c) = yaw.sin_cos();
    [
        (l / 2.0, w / 2.0),
        (l / 2.0, -w / 2.0),
        (-l / 2.0, -w / 2.0),
        (-l / 2.0, w / 2.0),
    ]
    .iter()
    .map(|(dx_, dy_)| {
        (
            to_cell(x + c * dx_ - s * dy_, rule),
            to_cell(y + s * dx_ + c * dy_, rule),
        )
    })
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filled_box_covers_its_cells() {
        let mut g = Grid::default();
        // A 4 x 2 m box at the origin: x cells 480..520, y cells 490..510 by the rounding rule.
        g.fill_polygons(
            &[box_cells(&[0.0, 0.0, 4.0, 2.0, 0.0], PixelRule::Round)],
            1,
        );
        assert_eq!(to_cell(-2.0, PixelRule::Round), 480);
        assert_eq!(to_cell(2.0, PixelRule::Round), 520);
        assert_eq!(g.count(), 41 * 21);
        assert!(g.get(500, 500) && g.get(490, 480) && !g.get(489, 480));
    }

    #[test]
    fn holes_stay_empty_and_off_grid_is_ignored() {
        let mut g = Grid::default();
        let outer = vec![(100, 100), (200, 100), (200, 200), (100, 200)];
        let hole = vec![(140, 140), (160, 140), (160, 160), (140, 160)];
        g.fill_polygons(&[outer, hole], 1);
        assert!(g.get(120, 120) && g.get(140, 150) && !g.get(150, 150));
        let mut g = Grid::default();
        g.fill_polygons(
            &[vec![(-50, -50), (2000, -50), (2000, 2000), (-50, 2000)]],
            1,
        );
        assert_eq!(g.count(), GRID * GRID);
    }

    #[test]
    fn an_edge_clipped_to_one_row_keeps_its_clipped_x_as_opencv_does() {
        // Self-intersecting rings reaching off the grid, where clipping leaves
        // an edge within one row: the fingerprints are cv2.fillPoly's
        // (OpenCV 4, LINE_8, shift 0), found by `scripts/crosscheck 2000`.
        type Case<'a> = (&'a [(i64, i64)], (u64, u64, u64));
        let cases: [Case; 2] = [
            (
                &[
                    (826, 630),
                    (1241, 712),
                    (1142, 468),
                    (922, 259),
                    (1079, 448),
                    (999, 314),
                    (1268, 306),
                ],
                (15217, 8871710860, 5259206106511690),
            ),
            (
                &[
                    (0, 710),
                    (-121, 417),
                    (62, 499),
                    (82, 631),
                    (-159, 686),
                    (-76, 526),
                    (-120, 354),
                ],
                (11557, 6539412957, 3727591210501665),
            ),
        ];
        for (ring, opencv) in cases {
            let mut g = Grid::default();
            g.fill_polygons(&[ring.to_vec()], 1);
            assert_eq!(g.fingerprint(), opencv, "{ring:?}");
        }
    }
}
