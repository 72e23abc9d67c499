//! `saqa bench planning`: one self-contained GT record per valid sample (a
//! scene with 6 more keyframes): the GT ego trajectory in the current ego
//! frame, the obstacles per future step, and the drivable area around the ego.
//!
//! Obstacles, OmniDrive: the current sample's boxes of the ten `vehicle.*`
//! categories, each at step t where its track has an annotation at that
//! keyframe, placed at that annotation's centre and heading (its GT motion up
//! to t) with the current size. BEV-Planner: the boxes of the next six
//! keyframes themselves (car, truck, construction_vehicle, bus, trailer,
//! motorcycle, bicycle; boxes with no lidar and no radar point dropped), moved
//! into the current ego frame; its road boundary is the rings (exteriors and
//! holes) of the union of the map's `road_segment` and `lane` polygons near
//! the ego (`shapely.ops.unary_union` in BEV-Planner, geo's boolean operations
//! here; `scripts/crosscheck` compares the two). "Near" is a polygon whose
//! bounding box meets the 120 m square around the ego, for both layers and
//! for OmniDrive's drivable area: a polygon outside it cannot change the union
//! inside it, and the evaluation grid (100 m) lies within it.

use nalgebra::Point3;

use crate::nuscenes::map_expansion::{MapExpansion, MapPolygon};
use crate::nuscenes::{KeyframeOptions, NuScenes, SceneError};
use crate::scene::{DetectionClass, Keyframe};
use serde::{Deserialize, Serialize};

/// The protocol a GT record follows.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// OmniDrive's evaluator (the default): the current vehicle boxes moved along their GT motion,
    /// and the map's drivable area.
    #[default]
    Omnidrive,
    /// BEV-Planner's variant: the next six keyframes' boxes, and the map's road boundary.
    Bevplanner,
}

impl Protocol {
    /// Every protocol's name (`--protocol`), the default first.
    pub const NAMES: [&'static str; 2] = ["omnidrive", "bevplanner"];

    /// The name written in GT records and taken by `--protocol`.
    pub fn name(self) -> &'static str {
        match self {
            Protocol::Omnidrive => "omnidrive",
            Protocol::Bevplanner => "bevplanner",
        }
    }
}

impl std::str::FromStr for Protocol {
    type Err = String;
    /// A protocol by its name, or an error listing the names.
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "omnidrive" => Ok(Protocol::Omnidrive),
            "bevplanner" => Ok(Protocol::Bevplanner),
            _ => Err(format!(
                "protocol {s:?}: expected one of {}",
                Protocol::NAMES.join(", ")
            )),
        }
    }
}

/// A polygon with holes, ego frame, metres.
pub type DrivablePolygon = crate::geometry::PolygonWithHoles;

/// One self-contained GT record (written by `saqa bench planning`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanningGt {
    /// The nuScenes sample (keyframe) the trajectory starts from.
    pub sample_token: String,
    /// The protocol that built `obstacles` and the drivable area or road boundary.
    pub protocol: Protocol,
    /// 6 waypoints at 0.5 s, current ego frame, metres.
    pub gt_trajectory: Vec<[f64; 2]>,
    /// Per future step: boxes `[x, y, l, w, yaw_rad]`.
    pub obstacles: Vec<Vec<[f64; 5]>>,
    /// OmniDrive with a map: the map-expansion `drivable_area` polygons near the ego, ego frame,
    /// metres; `None` for BEV-Planner or without a map (then no intersection rate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drivable: Option<Vec<DrivablePolygon>>,
    /// BEV-Planner with a map: the road boundary, closed rings (first point repeated) of the
    /// union of the `road_segment` and `lane` polygons near the ego, ego frame, metres; `None`
    /// otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub boundary: Option<Vec<Vec<[f64; 2]>>>,
}

/// Waypoints of a trajectory (0.5 s apart, 3 s).
pub const STEPS: usize = 6;
/// The GT record of a sample, or `None` when it has fewer than 6 future keyframes.
pub fn frame_record(
    db: &NuScenes,
    scene: &Keyframe,
    protocol: Protocol,
    map: Option<&MapExpansion>,
) -> Result<Option<PlanningGt>, SceneError> {
    if scene.ego_future.len() < STEPS {
        return Ok(None);
    }
    let future = &scene.ego_future[..STEPS];
    let gt_trajectory: Vec<[f64; 2]> = future
        .iter()
        .map(|w| [w.position_m.x, w.position_m.y])
        .collect();
    let obstacles = match protocol {
        Protocol::Omnidrive => future
            .iter()
            .map(|w| {
                scene
                    .objects
                    .iter()
                    .filter(|o| o.category.starts_with("vehicle."))
                    .filter_map(|o| {
                        let f = o.future.iter().find(|f| f.dt_us == w.dt_us)?;
                        let c = f.box_in_ego.center;
                        Some([
                            c.x,
                            c.y,
                            o.box_in_ego.size_lwh[0],
                            o.box_in_ego.size_lwh[1],
                            f.box_in_ego.yaw_rad(),
                        ])
                    })
                    .collect()
            })
            .collect(),
        Protocol::Bevplanner => {
            let mut steps = Vec::with_capacity(STEPS);
            let mut token = next_sample(db, &scene.sample_token);
            for _ in 0..STEPS {
                let Some(t) = token else { break };
                let later = db.build_keyframe(&t, KeyframeOptions::default())?;
                let current_from_later = scene.ego_from_global * later.ego_from_global.inverse();
                use DetectionClass::*;
                let boxes = later
                    .objects
                    .iter()
                    .filter(|o| {
                        matches!(
                            o.class,
                            Some(
                                Car | Truck
                                    | ConstructionVehicle
                                    | Bus
                                    | Trailer
                                    | Motorcycle
                                    | Bicycle
                            )
                        )
                    })
                    .filter(|o| o.num_lidar_pts.unwrap_or(1) + o.num_radar_pts.unwrap_or(0) > 0)
                    .map(|o| {
                        let b = o.box_in_ego.transformed(&current_from_later);
                        [
                            b.center.x,
                            b.center.y,
                            b.size_lwh[0],
                            b.size_lwh[1],
                            b.yaw_rad(),
                        ]
                    })
                    .collect();
                steps.push(boxes);
                token = next_sample(db, &t);
            }
            steps
        }
    };
    let to_ego = |p: &[f64; 2]| {
        let q = scene.ego_from_global * Point3::new(p[0], p[1], 0.0);
        [q.x, q.y]
    };
    let near = |poly: &MapPolygon| {
        let ring: Vec<[f64; 2]> = poly.exterior.iter().map(to_ego).collect();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in &ring {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        (lo[0] <= 60.0 && hi[0] >= -60.0 && lo[1] <= 60.0 && hi[1] >= -60.0).then(|| {
            DrivablePolygon {
                exterior: ring,
                holes: poly
                    .holes
                    .iter()
                    .map(|h| h.iter().map(to_ego).collect())
                    .collect(),
            }
        })
    };
    let (drivable, boundary) = match protocol {
        Protocol::Omnidrive => (
            map.map(|m| m.drivable_area.iter().filter_map(near).collect()),
            None,
        ),
        Protocol::Bevplanner => (None, map.map(|m| road_boundary(m, near))),
    };
    Ok(Some(PlanningGt {
        sample_token: scene.sample_token.clone(),
        protocol,
        gt_trajectory,
        obstacles,
        drivable,
        boundary,
    }))
}

/// BEV-Planner's road boundary: the closed rings of the union of the
/// `road_segment` and `lane` polygons that `near` keeps (in the ego frame).
fn road_boundary(
    map: &MapExpansion,
    near: impl Fn(&MapPolygon) -> Option<DrivablePolygon>,
) -> Vec<Vec<[f64; 2]>> {
    let polygons: Vec<DrivablePolygon> = map
        .road_segments
        .iter()
        .chain(&map.lanes)
        .filter_map(near)
        .collect();
    crate::geometry::union(&polygons)
        .into_iter()
        .flat_map(|p| std::iter::once(p.exterior).chain(p.holes))
        .map(|mut ring| {
            if let Some(first) = ring.first().copied() {
                ring.push(first);
            }
            ring
        })
        .collect()
}

fn next_sample(db: &NuScenes, token: &str) -> Option<String> {
    let i = db.sample_index(token)?;
    db.sample.records()[i].next.as_ref().map(|t| t.to_string())
}
/// Why the planning benchmark could not be built.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A keyframe could not be built.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// A map expansion file could not be read.
    #[error(transparent)]
    Map(#[from] crate::nuscenes::map_expansion::MapError),
}

/// The planning GT of some samples.
#[derive(Debug, Clone, Default)]
pub struct PlanningBench {
    /// One record per sample with 6 future keyframes, in sample order.
    pub records: Vec<PlanningGt>,
    /// Samples without 6 future keyframes.
    pub skipped: usize,
}

/// The folder of map-expansion files a planning benchmark reads: `map_dir`
/// when given, else `DATAROOT/maps` when `map` is asked for, else none (no
/// drivable area; the intersection rates are then not computed).
pub fn map_folder(
    dataroot: &std::path::Path,
    map: bool,
    map_dir: Option<std::path::PathBuf>,
) -> Option<std::path::PathBuf> {
    map_dir.or_else(|| map.then(|| dataroot.join("maps")))
}

/// The planning GT of `samples` (sample tokens, in order). With `map_dir`
/// (a folder holding `expansion/<location>.json`), each record carries the
/// drivable area of its location.
pub fn benchmark(
    db: &NuScenes,
    samples: &[String],
    protocol: Protocol,
    map_dir: Option<&std::path::Path>,
) -> Result<PlanningBench, BenchError> {
    let mut maps: std::collections::BTreeMap<String, MapExpansion> = Default::default();
    let mut out = PlanningBench::default();
    for t in samples {
        let scene = db.build_keyframe(t, KeyframeOptions::default())?;
        let map = match map_dir {
            Some(dir) => {
                if !maps.contains_key(&scene.location) {
                    let file = dir
                        .join("expansion")
                        .join(format!("{}.json", scene.location));
                    let m = MapExpansion::load_file(&file, &scene.location)?;
                    maps.insert(scene.location.clone(), m);
                }
                maps.get(&scene.location)
            }
            None => None,
        };
        match frame_record(db, &scene, protocol, map)? {
            Some(r) => out.records.push(r),
            None => out.skipped += 1,
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::ring_area;

    fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> MapPolygon {
        MapPolygon {
            exterior: vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]],
            holes: vec![],
        }
    }

    #[test]
    fn bevplanner_boundary_is_the_union_of_road_segments_and_lanes_not_the_drivable_area() {
        // A road segment, a lane reaching 10 m beyond it (a slip lane) and a
        // lane around a traffic island: the union is one polygon whose
        // boundary is its outline plus the island's hole. The drivable area
        // layer (only the road segment here) is not used.
        let map = MapExpansion {
            location: "test".into(),
            drivable_area: vec![rect(-40.0, -5.0, 40.0, 5.0)],
            road_segments: vec![rect(-40.0, -5.0, 40.0, 5.0)],
            lanes: vec![
                rect(30.0, -2.0, 50.0, 2.0),
                MapPolygon {
                    exterior: vec![[-20.0, 5.0], [-20.0, 25.0], [0.0, 25.0], [0.0, 5.0]],
                    holes: vec![vec![
                        [-15.0, 10.0],
                        [-5.0, 10.0],
                        [-5.0, 20.0],
                        [-15.0, 20.0],
                    ]],
                },
            ],
            without_polygon: 0,
        };
        let rings = road_boundary(&map, |p| Some(p.clone()));
        assert_eq!(rings.len(), 2, "{rings:?}");
        assert!(rings.iter().all(|r| r.first() == r.last()), "closed rings");
        let open = |r: &Vec<[f64; 2]>| r[..r.len() - 1].to_vec();
        let areas: Vec<f64> = rings.iter().map(|r| ring_area(&open(r))).collect();
        // 80x10 road + 10x4 lane beyond it + 20x20 block minus the 10x10 island.
        assert!(
            (areas[0] - (800.0 + 40.0 + 400.0)).abs() < 1e-9,
            "{areas:?}"
        );
        assert!((areas[1] + 100.0).abs() < 1e-9, "{areas:?}");
        assert!(
            rings[0].contains(&[50.0, 2.0]),
            "the slip lane's corner is on the boundary"
        );
    }
}
