//! Which objects the image tasks may name: the candidate rule (a detection
//! class, a large enough 2D box in the camera, enough LiDAR points), and the
//! BEV tasks' observable objects.

use super::settings::TaskConfig;
use crate::geometry::Rect;
use crate::scene::{CameraChannel, Keyframe, Object};

/// An object that is a candidate (the candidate rule, `docs/src/conventions.md`) in one camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Index into `scene.objects`.
    pub object: usize,
    /// The camera it is a candidate in.
    pub camera: CameraChannel,
    /// Its 2D box in that camera, pixels.
    pub box_2d: Rect,
}

/// Objects that are candidates in some camera, in (annotation token, camera) order.
pub fn candidates(scene: &Keyframe, config: &TaskConfig) -> Vec<Candidate> {
    let mut out = Vec::new();
    for (i, o) in scene.objects.iter().enumerate() {
        if o.class.is_none() {
            continue;
        }
        for (camera, rect) in &o.boxes_2d {
            if o.is_candidate(*camera, config.min_box_px) {
                out.push(Candidate {
                    object: i,
                    camera: *camera,
                    box_2d: *rect,
                });
            }
        }
    }
    out
}

/// A detection class and at least one lidar point (or not counted).
pub fn is_observable(o: &Object) -> bool {
    o.class.is_some() && o.num_lidar_pts.is_none_or(|n| n >= 1)
}
