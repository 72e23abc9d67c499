//! The typed numbers behind each answer, written with every record so that
//! evaluation grades numbers, not strings. Ego frame, metres, degrees.

use serde::{Deserialize, Serialize};

use crate::scene::{CameraChannel, DetectionClass, Object};

/// An object as a target: identity and its box in the ego frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectTarget {
    /// The nuScenes `sample_annotation` token (the object in this sample).
    pub annotation_token: String,
    /// The nuScenes `instance` token (the object's track across samples).
    pub instance_token: String,
    /// The detection class.
    pub class: DetectionClass,
    /// Box centre in the ego frame (x forward, y left, z up), metres, not rounded.
    pub center: [f64; 3],
    /// Box length, width and height, metres.
    pub size_lwh: [f64; 3],
    /// Heading in degrees, counter-clockwise from the ego's +x axis, in (-180, 180].
    pub yaw_deg: f64,
    /// The camera the question points into, and the object's 2D box there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraChannel>,
    /// The object's 2D box in `camera`, `[x1, y1, x2, y2]` in pixels (set together with `camera`).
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
    /// x >= 0, y >= 0: "front left".
    FrontLeft,
    /// x >= 0, y < 0: "front right".
    FrontRight,
    /// x < 0, y >= 0: "back left".
    BackLeft,
    /// x < 0, y < 0: "back right".
    BackRight,
}

impl Sector {
    /// Every sector: front left, front right, back left, back right.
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
        /// The point asked about, ego frame, metres, rounded to 0.1 as written.
        point: [f64; 2],
        /// Whether the point lies within the lane half-width (1.75 m by default) of a centerline.
        drivable: bool,
        /// BEV distance from the point to the nearest lane centerline, metres.
        distance_to_lane_m: f64,
    },
    /// SP-02, SP-03, SP-04: the identified object (with its camera and 2D box).
    Object {
        /// The object, with its camera and 2D box.
        object: ObjectTarget,
    },
    /// SR-01: the lane (its full centerline), the three points given, and the objects on it, in lane order.
    LaneObjects {
        /// The OpenLane-V2 centerline id.
        lane_id: String,
        /// The full centerline in BEV, ego frame, metres, in driving order.
        lane_points: Vec<[f64; 2]>,
        /// The three points in the question (lane start, middle by arc length, end), not rounded.
        query_points: [[f64; 2]; 3],
        /// The objects on the lane (BEV centre within the lane half-width), in driving order.
        objects: Vec<ObjectTarget>,
    },
    /// SR-02: the sector asked about and the nearest object in it.
    NearestInSector {
        /// The sector asked about.
        sector: Sector,
        /// The nearest observable object in it.
        object: ObjectTarget,
        /// Its BEV distance from the ego origin, metres.
        distance_m: f64,
    },
    /// SR-03: the two indicated objects and the distance between their 3D centres.
    Distance {
        /// The two indicated objects, each with its camera and 2D box.
        objects: [ObjectTarget; 2],
        /// Distance between their 3D box centres, metres, not rounded.
        distance_m: f64,
    },
    /// SR-04: the object, the horizon, and its position then, in the CURRENT ego frame.
    FuturePosition {
        /// The object, as it is now.
        object: ObjectTarget,
        /// The horizon T, seconds (a multiple of 0.5).
        dt_s: f64,
        /// The `sample_annotation` token of the object at T.
        future_annotation_token: String,
        /// The object's BEV centre at T in the current ego frame, metres.
        position: [f64; 2],
    },
}
