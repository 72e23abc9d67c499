//! Pure math: rigid transforms between named frames, pinhole projection,
//! oriented 3D boxes and the 2D polygon clipping behind image boxes.
//!
//! Transforms are `nalgebra::Isometry3<f64>` named `<to>_from_<from>`, so a
//! composition reads right to left: `camera_from_ego * ego_from_global * p_global`.

mod bev_iou;
mod frames;
mod oriented_box;
mod pinhole;
mod polygon;
mod polyline;
mod union;

pub use bev_iou::{BevBox, bev_iou, convex_intersection, polygon_area};
pub use frames::{RotationError, isometry_from_matrix, isometry_from_wxyz, yaw_of};
pub use oriented_box::Box3;
pub use pinhole::Pinhole;
pub use polygon::{Rect, convex_hull, image_box_of_points};
pub use polyline::{
    arc_position, distance_to_polyline, distance_to_segment, point_at_arc, polyline_length,
};
pub use union::{PolygonWithHoles, ring_area, union};
