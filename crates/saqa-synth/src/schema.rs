//! What every synthetic world shares with the nuScenes schema: tokens from
//! names, quaternions as nuScenes stores them, and the category, attribute
//! and visibility tables.

use nalgebra::Isometry3;
use serde_json::{Value, json};

use super::world::Actor;
use saqa::geometry::isometry_from_wxyz;

/// A 32-hex-character token from a name.
pub fn token(parts: &[&str]) -> String {
    saqa::seed::token32(parts)
}

pub(super) fn wxyz(q: &nalgebra::UnitQuaternion<f64>) -> [f64; 4] {
    let q = q.quaternion();
    // nuScenes stores w >= 0.
    if q.w < 0.0 {
        [-q.w, -q.i, -q.j, -q.k]
    } else {
        [q.w, q.i, q.j, q.k]
    }
}

pub(super) const CATEGORIES: [(&str, &str); 23] = [
    ("human.pedestrian.adult", "Adult subcategory."),
    ("human.pedestrian.child", "Child subcategory."),
    ("human.pedestrian.wheelchair", "Wheelchairs."),
    ("human.pedestrian.stroller", "Strollers."),
    (
        "human.pedestrian.personal_mobility",
        "A small electric or self-propelled vehicle.",
    ),
    ("human.pedestrian.police_officer", "Police officer."),
    (
        "human.pedestrian.construction_worker",
        "Construction worker.",
    ),
    ("animal", "All animals."),
    (
        "vehicle.car",
        "Vehicle designed primarily for personal use.",
    ),
    (
        "vehicle.motorcycle",
        "Gasoline or electric powered 2-wheeled vehicle.",
    ),
    (
        "vehicle.bicycle",
        "Human or electric powered 2-wheeled vehicle.",
    ),
    ("vehicle.bus.bendy", "Bendy bus subcategory."),
    ("vehicle.bus.rigid", "Rigid bus subcategory."),
    (
        "vehicle.truck",
        "Vehicles primarily designed to haul cargo.",
    ),
    (
        "vehicle.construction",
        "Vehicles primarily designed for construction.",
    ),
    ("vehicle.emergency.ambulance", "All types of ambulances."),
    ("vehicle.emergency.police", "All types of police vehicles."),
    ("vehicle.trailer", "Any vehicle trailer."),
    (
        "movable_object.barrier",
        "Temporary road barrier placed in the scene.",
    ),
    ("movable_object.trafficcone", "All types of traffic cones."),
    (
        "movable_object.pushable_pullable",
        "Objects that a pedestrian may push or pull.",
    ),
    (
        "movable_object.debris",
        "Movable object that is left on the driveable surface.",
    ),
    (
        "static_object.bicycle_rack",
        "Area or device intended to park or secure the bicycles.",
    ),
];

pub(super) const ATTRIBUTES: [(&str, &str); 8] = [
    ("vehicle.moving", "Vehicle is moving."),
    (
        "vehicle.stopped",
        "Vehicle, with a driver/rider in/on it, is currently stationary but has an intent to move.",
    ),
    (
        "vehicle.parked",
        "Vehicle is stationary (usually for longer duration) with no immediate intent to move.",
    ),
    (
        "cycle.with_rider",
        "There is a rider on the bicycle or motorcycle.",
    ),
    (
        "cycle.without_rider",
        "There is NO rider on the bicycle or motorcycle.",
    ),
    (
        "pedestrian.sitting_lying_down",
        "The human is sitting or lying down.",
    ),
    ("pedestrian.standing", "The human is standing."),
    ("pedestrian.moving", "The human is moving."),
];

pub(super) fn attribute_of(actor: &Actor) -> Option<&'static str> {
    let c = actor.kind.category;
    Some(if c == "vehicle.motorcycle" || c == "vehicle.bicycle" {
        if actor.moving() {
            "cycle.with_rider"
        } else {
            "cycle.without_rider"
        }
    } else if c.starts_with("vehicle.") {
        if actor.moving() {
            "vehicle.moving"
        } else {
            "vehicle.parked"
        }
    } else if c.starts_with("human.") {
        if actor.moving() {
            "pedestrian.moving"
        } else {
            "pedestrian.standing"
        }
    } else {
        return None;
    })
}

pub(super) const VISIBILITY: [(&str, &str, &str); 4] = [
    (
        "1",
        "v0-40",
        "visibility of whole object is between 0 and 40%",
    ),
    (
        "2",
        "v40-60",
        "visibility of whole object is between 40 and 60%",
    ),
    (
        "3",
        "v60-80",
        "visibility of whole object is between 60 and 80%",
    ),
    (
        "4",
        "v80-100",
        "visibility of whole object is between 80 and 100%",
    ),
];

pub(super) fn visibility_token(covered: u64, visible: u64) -> &'static str {
    if covered == 0 {
        return "1";
    }
    let f = visible as f64 / covered as f64;
    if f <= 0.4 {
        "1"
    } else if f <= 0.6 {
        "2"
    } else if f <= 0.8 {
        "3"
    } else {
        "4"
    }
}

/// A pose as written, and the transform a reader rebuilds from it.
pub(super) struct Pose {
    pub(super) translation: [f64; 3],
    pub(super) rotation: [f64; 4],
    pub(super) iso: Isometry3<f64>,
}

impl Pose {
    pub(super) fn new(iso: &Isometry3<f64>) -> Pose {
        let t = iso.translation.vector;
        let translation = [t.x, t.y, t.z];
        let rotation = wxyz(&iso.rotation);
        // Exactly what the reader will compute from the written numbers.
        let iso = isometry_from_wxyz(&translation, &rotation).unwrap_or(*iso);
        Pose {
            translation,
            rotation,
            iso,
        }
    }
}

pub(super) fn rows3(m: &nalgebra::Matrix3<f64>) -> Value {
    json!([
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]]
    ])
}
