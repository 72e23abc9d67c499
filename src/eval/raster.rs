//! The BEV occupancy grid of the planning metrics: 1000 x 1000 cells of 0.1 m
//! around the ego origin, rasterised as OpenCV `fillPoly` does (edges drawn
//! 8-connected first, so boundary cells are always set; then an even-odd
//! scan fill). Cells are indexed (row = y, column = x).

/// Cells per side.
pub const GRID: usize = 1000;

/// The reference keeps its grid constants in float32.
pub fn dx() -> f64 {
    0.1f32 as f64
}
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

pub fn to_cell(v: f64, rule: PixelRule) -> i64 {
    match rule {
        PixelRule::Round => ((v - bx() + dx() / 2.0) / dx()).round_ties_even() as i64,
        PixelRule::Trunc => ((v - bx()) / dx()).trunc() as i64,
    }
}

/// A 1000 x 1000 binary raster.
#[derive(Clone)]
pub struct Grid {
    cells: Vec<u8>,
}

impl Default for Grid {
    fn default() -> Self {
        Grid {
            cells: vec![0; GRID * GRID],
        }
    }
}

impl Grid {
    pub fn get(&self, row: i64, col: i64) -> bool {
        (0..GRID as i64).contains(&row)
            && (0..GRID as i64).contains(&col)
            && self.cells[row as usize * GRID + col as usize] != 0
    }

    fn put(&mut self, row: i64, col: i64, v: u8) {
        if (0..GRID as i64).contains(&row) && (0..GRID as i64).contains(&col) {
            self.cells[row as usize * GRID + col as usize] = v;
        }
    }

    pub fn count(&self) -> usize {
        self.cells.iter().filter(|c| **c != 0).count()
    }

    /// An 8-connected line between two cells (Bresenham), set to `v`.
    pub fn line(&mut self, a: (i64, i64), b: (i64, i64), v: u8) {
        let (mut x0, mut y0) = a;
        let (x1, y1) = b;
        let dx = (x1 - x0).abs();
        let dy = -(y1 - y0).abs();
        let sx = if x0 < x1 { 1 } else { -1 };
        let sy = if y0 < y1 { 1 } else { -1 };
        let mut err = dx + dy;
        // Bounded: a line visits at most max(|dx|, |dy|) + 1 cells.
        for _ in 0..=(dx.max(-dy) as usize) {
            self.put(y0, x0, v);
            if x0 == x1 && y0 == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x0 += sx;
            }
            if e2 <= dx {
                err += dx;
                y0 += sy;
            }
        }
    }

    /// Fill polygons given as rings of (col, row) cells, even-odd across all
    /// rings together (so holes listed as rings are left empty), after drawing
    /// every ring's edges.
    pub fn fill_polygons(&mut self, rings: &[Vec<(i64, i64)>], v: u8) {
        for ring in rings {
            for i in 0..ring.len() {
                self.line(ring[i], ring[(i + 1) % ring.len()], v);
            }
        }
        let (mut lo, mut hi) = (i64::MAX, i64::MIN);
        for ring in rings {
            for p in ring {
                lo = lo.min(p.1);
                hi = hi.max(p.1);
            }
        }
        let (lo, hi) = (lo.max(0), hi.min(GRID as i64 - 1));
        let mut xs: Vec<f64> = Vec::new();
        for row in lo..=hi {
            xs.clear();
            let y = row as f64;
            for ring in rings {
                for i in 0..ring.len() {
                    let (a, b) = (ring[i], ring[(i + 1) % ring.len()]);
                    if a.1 == b.1 {
                        continue;
                    }
                    let (top, bot) = if a.1 < b.1 { (a, b) } else { (b, a) };
                    if (top.1 as f64) <= y && y < bot.1 as f64 {
                        xs.push(
                            top.0 as f64
                                + (y - top.1 as f64) * (bot.0 - top.0) as f64
                                    / (bot.1 - top.1) as f64,
                        );
                    }
                }
            }
            xs.sort_by(f64::total_cmp);
            for pair in xs.chunks_exact(2) {
                let (from, to) = (
                    (pair[0].ceil() as i64).max(0),
                    (pair[1].floor() as i64).min(GRID as i64 - 1),
                );
                for col in from..=to {
                    self.put(row, col, v);
                }
            }
        }
    }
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
}
