//! The planning metrics of end-to-end driving code, on saqa's trajectories
//! and obstacles: the VAD family's `metric_stp3.py` with its
//! `compute_planner_metric_stp3` (VAD, GenAD, SSR, ...) and UniAD's
//! `planning_metrics.py`. Both rasterise onto a 200 x 200 grid of 0.5 m
//! cells in their LiDAR frame (x right, y forward: saqa's (x, y) is their
//! (-y, x)), draw each obstacle box with OpenCV's `fillPoly` at rounded
//! corners, test the ego as the 32 cells skimage's `polygon` gives for a
//! 4.084 x 1.85 m box 0.5 m ahead (not turned with the heading), and count
//! a step only where the GT trajectory's footprint is clear. They differ in
//! where the grid's rows run (VAD's image rows run backwards) and in their
//! point test: VAD's reads the cell at `(-bx / 2 - y) / dx` (bx = -49.75,
//! so about 25 m off the trajectory), UniAD's the trajectory's own cell.
//! Trajectory arithmetic is in float32, as their tensors are.

use serde::Serialize;

use super::horizons::{EGO_LENGTH_M, EGO_WIDTH_M, Horizons, flags, mean_over};
use super::raster::Grid;
use crate::bench::planning::{PlanningGt, STEPS};

/// Cells per side of the grids.
pub const E2E_GRID: usize = 200;
/// Cell size, metres.
const DX: f32 = 0.5;
/// The centre of the first cell, metres (`bound + dx / 2`).
const BX: f32 = -49.75;

/// The VAD family's six per-horizon numbers, named as its code names them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VadMetrics {
    /// `compute_L2`: the mean of the per-step errors up to t, metres.
    #[serde(rename = "plan_L2")]
    pub plan_l2: Horizons,
    /// `compute_L2_stp3`: the error at t's waypoint, metres.
    #[serde(rename = "plan_L2_stp3")]
    pub plan_l2_stp3: Horizons,
    /// The point test's collisions, averaged over the steps up to t.
    pub plan_obj_col: Horizons,
    /// The point test's collision at t's step.
    pub plan_obj_col_stp3: Horizons,
    /// The box test's collisions, averaged over the steps up to t.
    pub plan_obj_box_col: Horizons,
    /// The box test's collision at t's step.
    pub plan_obj_box_col_stp3: Horizons,
}

/// UniAD's per-step arrays at 1, 2 and 3 s (steps 2, 4, 6), as its tables report them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UniadMetrics {
    /// `L2` at the step, metres.
    #[serde(rename = "L2")]
    pub l2: Horizons,
    /// `obj_col`: the point test at the step.
    pub obj_col: Horizons,
    /// `obj_box_col`: the box test at the step.
    pub obj_box_col: Horizons,
}

/// One sample's per-step outcomes under both codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct E2eSteps {
    /// VAD: the box test (GT footprint clear at the step).
    pub vad_box: [bool; STEPS],
    /// VAD: the point test (GT footprint clear at the step).
    pub vad_point: [bool; STEPS],
    /// UniAD: the box test.
    pub uniad_box: [bool; STEPS],
    /// UniAD: the point test.
    pub uniad_point: [bool; STEPS],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Code {
    Vad,
    Uniad,
}

/// skimage `polygon`'s cells for the ego box: (r, c) over (x, y) in grid units.
pub fn skimage_ego_cells() -> Vec<(i64, i64)> {
    // The corners' x and y in grid units, as `(pts - bx) / dx`.
    let bx = f64::from(BX);
    let dx = f64::from(DX);
    let xs = [-EGO_LENGTH_M / 2.0 + 0.5, EGO_LENGTH_M / 2.0 + 0.5].map(|x| (x - bx) / dx);
    let ys = [-EGO_WIDTH_M / 2.0, EGO_WIDTH_M / 2.0].map(|y| (y - bx) / dx);
    // Pixels whose centres are inside the rectangle (no corner is on a
    // lattice point, so none is on its boundary).
    let inside = |lo: f64, hi: f64| (lo.floor() as i64 + 1)..=(hi.ceil() as i64 - 1);
    let mut cells = Vec::new();
    for r in inside(xs[0], xs[1]) {
        for c in inside(ys[0], ys[1]) {
            cells.push((r, c));
        }
    }
    cells
}

/// The obstacles of each step in a code's grid.
fn occupancy(gt: &PlanningGt, code: Code) -> Vec<Grid> {
    let round = |v: f64| v.round_ties_even() as i64;
    (0..STEPS)
        .map(|k| {
            let mut g = Grid::with_size(E2E_GRID);
            for b in gt.obstacles.get(k).map(Vec::as_slice).unwrap_or_default() {
                let (s, c) = b[4].sin_cos();
                let (hl, hw) = (b[2] / 2.0, b[3] / 2.0);
                let ring: Vec<(i64, i64)> = [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)]
                    .iter()
                    .map(|&(dx, dy)| {
                        // saqa's ego frame, then their LiDAR frame (x right, y forward).
                        let (xe, ye) = (b[0] + c * dx - s * dy, b[1] + s * dx + c * dy);
                        let (xl, yl) = (-ye, xe);
                        // (col, row) of `(p - bev_start + res / 2) / res`; VAD flips y first.
                        let col = round((xl + 50.0) / 0.5);
                        let row = match code {
                            Code::Vad => round((-yl + 50.0) / 0.5),
                            Code::Uniad => round((yl + 50.0) / 0.5),
                        };
                        (col, row)
                    })
                    .collect();
                g.fill_polygons(&[ring], 1);
            }
            g
        })
        .collect()
}

/// `evaluate_single_coll`: whether the ego box at each waypoint meets the step's obstacles.
fn box_hits(
    traj: &[[f64; 2]; STEPS],
    occ: &[Grid],
    cells: &[(i64, i64)],
    code: Code,
) -> [bool; STEPS] {
    let last = E2E_GRID as i64 - 1;
    std::array::from_fn(|k| {
        // Their LiDAR frame in float32, divided by dx.
        let (xl, yl) = (-(traj[k][1] as f32), traj[k][0] as f32);
        let (fwd, side) = (f64::from(yl / DX), f64::from(xl / DX));
        cells.iter().any(|&(rr, cc)| {
            let r = match code {
                Code::Vad => (E2E_GRID as f64 - (fwd + rr as f64)).trunc() as i64,
                Code::Uniad => (fwd + rr as f64).trunc() as i64,
            };
            let c = (side + cc as f64).trunc() as i64;
            occ[k].get(r.clamp(0, last), c.clamp(0, last))
        })
    })
}

/// The point test of `evaluate_coll` (where the GT box is clear).
fn point_hits(
    traj: &[[f64; 2]; STEPS],
    occ: &[Grid],
    gt_box: &[bool; STEPS],
    code: Code,
) -> [bool; STEPS] {
    let n = E2E_GRID as i64;
    std::array::from_fn(|k| {
        let (xx, yy) = (-(traj[k][1] as f32), traj[k][0] as f32);
        // `.long()` truncates toward zero.
        let (row, col) = match code {
            Code::Vad => (
                ((-BX / 2.0 - yy) / DX).trunc() as i64,
                ((-BX / 2.0 + xx) / DX).trunc() as i64,
            ),
            Code::Uniad => (
                ((yy - BX) / DX).trunc() as i64,
                ((xx - BX) / DX).trunc() as i64,
            ),
        };
        (0..n).contains(&row) && (0..n).contains(&col) && !gt_box[k] && occ[k].get(row, col)
    })
}

/// One sample's per-step outcomes under both codes.
pub fn e2e_steps(
    gt: &PlanningGt,
    pred: &[[f64; 2]; STEPS],
    gt_traj: &[[f64; 2]; STEPS],
) -> E2eSteps {
    let cells = skimage_ego_cells();
    let mut out = E2eSteps {
        vad_box: [false; STEPS],
        vad_point: [false; STEPS],
        uniad_box: [false; STEPS],
        uniad_point: [false; STEPS],
    };
    for code in [Code::Vad, Code::Uniad] {
        let occ = occupancy(gt, code);
        let gt_box = box_hits(gt_traj, &occ, &cells, code);
        let pred_box = box_hits(pred, &occ, &cells, code);
        let boxes: [bool; STEPS] = std::array::from_fn(|k| pred_box[k] && !gt_box[k]);
        let points = point_hits(pred, &occ, &gt_box, code);
        match code {
            Code::Vad => (out.vad_box, out.vad_point) = (boxes, points),
            Code::Uniad => (out.uniad_box, out.uniad_point) = (boxes, points),
        }
    }
    out
}

/// Both codes' numbers from the samples' per-step outcomes (means over the samples).
pub fn aggregate(l2_steps: [f64; STEPS], steps: &[E2eSteps]) -> (VadMetrics, UniadMetrics) {
    let rate = |f: fn(&E2eSteps) -> [bool; STEPS]| mean_over(steps, |s| flags(f(s)));
    let (vad_box, vad_point) = (rate(|s| s.vad_box), rate(|s| s.vad_point));
    let (uniad_box, uniad_point) = (rate(|s| s.uniad_box), rate(|s| s.uniad_point));
    (
        VadMetrics {
            plan_l2: Horizons::mean_up_to(l2_steps),
            plan_l2_stp3: Horizons::at(l2_steps),
            plan_obj_col: Horizons::mean_up_to(vad_point),
            plan_obj_col_stp3: Horizons::at(vad_point),
            plan_obj_box_col: Horizons::mean_up_to(vad_box),
            plan_obj_box_col_stp3: Horizons::at(vad_box),
        },
        UniadMetrics {
            l2: Horizons::at(l2_steps),
            obj_col: Horizons::at(uniad_point),
            obj_box_col: Horizons::at(uniad_box),
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::planning::Protocol;

    fn gt(obstacles: Vec<Vec<[f64; 5]>>) -> PlanningGt {
        PlanningGt {
            sample_token: "s".into(),
            protocol: Protocol::Omnidrive,
            gt_trajectory: (1..=STEPS).map(|k| [0.0, 3.0 * k as f64]).collect(),
            obstacles,
            drivable: None,
            boundary: None,
        }
    }

    fn sideways() -> [[f64; 2]; STEPS] {
        std::array::from_fn(|k| [0.0, 3.0 * (k + 1) as f64])
    }

    #[test]
    fn the_ego_is_32_cells_8_long_and_4_wide() {
        let cells = skimage_ego_cells();
        assert_eq!(cells.len(), 32);
        let rows: Vec<i64> = cells.iter().map(|c| c.0).collect();
        let cols: Vec<i64> = cells.iter().map(|c| c.1).collect();
        assert_eq!(
            (*rows.iter().min().unwrap(), *rows.iter().max().unwrap()),
            (97, 104)
        );
        assert_eq!(
            (*cols.iter().min().unwrap(), *cols.iter().max().unwrap()),
            (98, 101)
        );
    }

    #[test]
    fn a_car_ahead_is_hit_by_the_box_at_its_step_only() {
        // A car 10 m ahead at step 3 only; the prediction drives straight at
        // 3.4 m a step (waypoint 3 at 10.2 m), the GT drives off sideways.
        let mut obstacles = vec![Vec::new(); STEPS];
        obstacles[2].push([10.0, 0.0, 4.0, 2.0, 0.0]);
        let g = gt(obstacles);
        let pred: [[f64; 2]; STEPS] = std::array::from_fn(|k| [3.4 * (k + 1) as f64, 0.0]);
        let s = e2e_steps(&g, &pred, &sideways());
        let only_3 = [false, false, true, false, false, false];
        assert_eq!(s.vad_box, only_3);
        assert_eq!(s.uniad_box, only_3);
        // UniAD's point test is the trajectory's own cell: inside the car too.
        assert_eq!(s.uniad_point, only_3);
        // VAD's reads about 25 m off: not this car.
        assert_eq!(s.vad_point, [false; STEPS]);
        let (vad, uniad) = aggregate([0.0; STEPS], &[s]);
        assert_eq!(
            [vad.plan_obj_box_col.s1, vad.plan_obj_box_col.s2],
            [0.0, 0.25]
        );
        assert!((vad.plan_obj_box_col.s3 - 1.0 / 6.0).abs() < 1e-12);
        assert_eq!(
            [
                vad.plan_obj_box_col_stp3.s1,
                vad.plan_obj_box_col_stp3.s2,
                vad.plan_obj_box_col_stp3.s3
            ],
            [0.0; 3]
        );
        assert_eq!(
            [
                uniad.obj_box_col.s1,
                uniad.obj_box_col.s2,
                uniad.obj_box_col.s3
            ],
            [0.0; 3]
        );
    }

    #[test]
    fn vads_point_test_reads_the_cell_25_m_ahead_and_left() {
        // (-bx/2 - y) / dx with bx = -49.75: the row of x + 25.125 m, and
        // the column of y + 25.125 m in VAD's grid.
        let mut obstacles = vec![Vec::new(); STEPS];
        obstacles[0].push([27.0, 26.0, 4.0, 4.0, 0.0]);
        let g = gt(obstacles);
        let mut pred = [[0.0, 0.0]; STEPS];
        pred[0] = [2.0, 1.0];
        let s = e2e_steps(&g, &pred, &sideways());
        assert!(s.vad_point[0], "{s:?}");
        assert!(
            !s.vad_box[0] && !s.uniad_point[0] && !s.uniad_box[0],
            "{s:?}"
        );
    }

    #[test]
    fn a_step_where_the_gt_collides_does_not_count() {
        let mut obstacles = vec![Vec::new(); STEPS];
        obstacles[0].push([3.0, 0.0, 4.0, 2.0, 0.0]);
        let g = gt(obstacles);
        let mut gt_traj = sideways();
        gt_traj[0] = [3.0, 0.0];
        let mut pred = sideways();
        pred[0] = [3.0, 0.0];
        let s = e2e_steps(&g, &pred, &gt_traj);
        assert!(!s.vad_box[0] && !s.uniad_box[0] && !s.uniad_point[0]);
    }
}
