//! The typed numbers behind each answer, written with every record so that
//! evaluation grades numbers, not strings. Ego frame, metres, degrees.

use serde::{Deserialize, Serialize};

use crate::scene::{DetectionClass, Object};

/// An object as a target: identity and its box in the ego frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectTarget {
    pub annotation_token: String,
    pub instance_token: String,
    pub class: DetectionClass,
    pub center: [f64; 3],
    pub size_lwh: [f64; 3],
    pub yaw_deg: f64,
    /// The camera the question points into, and the object's 2D box there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub box_2d: Option<[f64; 4]>,
}

impl ObjectTarget {
    /// `None` for objects of no detection class (they are never targets).
    pub fn of(o: &Object) -> Option<ObjectTarget> {
        let b = &o.box_in_ego;
        Some(ObjectTarget {
            annotation_token: o.annotation.to_string(),
            instance_token: o.instance.0.clone(),
            class: o.class?,
            center: [b.center.x, b.center.y, b.center.z],
            size_lwh: b.size_lwh,
            yaw_deg: b.yaw_rad().to_degrees(),
            camera: None,
            box_2d: None,
        })
    }
}

/// One of the four sectors around the ego (SR-02).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Sector {
    FrontLeft,
    FrontRight,
    BackLeft,
    BackRight,
}

impl Sector {
    pub const ALL: [Sector; 4] = [
        Sector::FrontLeft,
        Sector::FrontRight,
        Sector::BackLeft,
        Sector::BackRight,
    ];

    /// The sector of a BEV point: front is x >= 0, left is y >= 0.
    pub fn of(x: f64, y: f64) -> Sector {
        match (x >= 0.0, y >= 0.0) {
            (true, true) => Sector::FrontLeft,
            (true, false) => Sector::FrontRight,
            (false, true) => Sector::BackLeft,
            (false, false) => Sector::BackRight,
        }
    }

    /// As written in questions and answers: "front left".
    pub fn words(self) -> &'static str {
        match self {
            Sector::FrontLeft => "front left",
            Sector::FrontRight => "front right",
            Sector::BackLeft => "back left",
            Sector::BackRight => "back right",
        }
    }
}

/// What an answer says, as numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Target {
    /// SP-01: the point asked about (as written, rounded to 0.1) and whether it is drivable.
    DrivablePoint {
        point: [f64; 2],
        drivable: bool,
        distance_to_lane_m: f64,
    },
    /// SP-02, SP-03, SP-04: the identified object (with its camera and 2D box).
    Object { object: ObjectTarget },
    /// SR-01: the lane (its full centerline), the three points given, and the objects on it, in lane order.
    LaneObjects {
        lane_id: String,
        lane_points: Vec<[f64; 2]>,
        query_points: [[f64; 2]; 3],
        objects: Vec<ObjectTarget>,
    },
    /// SR-02: the sector asked about and the nearest object in it.
    NearestInSector {
        sector: Sector,
        object: ObjectTarget,
        distance_m: f64,
    },
    /// SR-03: the two indicated objects and the distance between their 3D centres.
    Distance {
        objects: [ObjectTarget; 2],
        distance_m: f64,
    },
    /// SR-04: the object, the horizon, and its position then, in the CURRENT ego frame.
    FuturePosition {
        object: ObjectTarget,
        dt_s: f64,
        future_annotation_token: String,
        position: [f64; 2],
    },
}
