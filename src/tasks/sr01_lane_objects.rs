//! SR-01, objects on a lane.
//!
//! Asks: "What objects are on the lane defined by points (x1, y1), (x2, y2),
//! (x3, y3)?"
//!
//! Derivation: draw k takes the k-th lane of a seeded permutation of the
//! sample's OpenLane-V2 centerlines; the three points are the lane's start,
//! middle (by arc length) and end, in the ego frame. The objects on it are the
//! observable objects (a detection class, >= 1 lidar point) whose BEV centre
//! lies within 1.75 m of the FULL centerline polyline (exact point-to-polyline
//! distance), listed in driving order along the lane. Samples without lanes are
//! skipped.
//!
//! Answer forms: "none" ("There is no object on the lane."), "one" and
//! "many" with `{objects}`: descriptions joined by "; ", each written as SP-02's
//! without the camera: "a car, location: (+12.3, -1.5), length: 4.6, width: 1.9,
//! height: 1.6, angles in degree: +0.5".
//!
//! Example: "What objects are on the lane defined by points (-30.0, -3.5),
//! (-20.0, -3.5), (-10.0, -3.5)?" -> "There is 1 object on the lane: a
//! bicycle, location: (-10.0, -6.7), ...".

use std::collections::BTreeMap;

use super::{
    Draft, ObjectTarget, Skip, Target, Task, TaskId, TaskInput, TemplateSpec, format, is_observable,
};
use crate::geometry::{arc_position, distance_to_polyline, point_at_arc, polyline_length};

pub struct Sr01;

/// One listed object, as written in the answer.
pub fn describe(o: &ObjectTarget) -> String {
    format!(
        "a {}, location: {}, length: {}, width: {}, height: {}, angles in degree: {}",
        o.class.name(),
        format::point([o.center[0], o.center[1]]),
        format::unsigned(o.size_lwh[0]),
        format::unsigned(o.size_lwh[1]),
        format::unsigned(o.size_lwh[2]),
        format::signed(o.yaw_deg)
    )
}

impl Task for Sr01 {
    fn id(&self) -> TaskId {
        TaskId::Sr01
    }

    fn templates(&self) -> TemplateSpec {
        TemplateSpec {
            question_slots: &["p1", "p2", "p3"],
            answer_forms: &[
                ("none", &[]),
                ("one", &["objects"]),
                ("many", &["count", "objects"]),
            ],
        }
    }

    fn draw(&self, input: &TaskInput) -> Result<Draft, Skip> {
        let scene = input.scene;
        if scene.lanes.is_empty() {
            return Err(Skip::NoLanes);
        }
        let lane = &scene.lanes[input.kth_choice(self.id(), scene.lanes.len())?];
        let line: Vec<[f64; 2]> = lane.points_in_ego.iter().map(|p| [p.x, p.y]).collect();
        let length = polyline_length(&line);
        let at = |f: f64| point_at_arc(&line, f * length).unwrap_or([0.0, 0.0]);
        let query = [at(0.0), at(0.5), at(1.0)];

        let mut on_lane: Vec<(f64, ObjectTarget)> = scene
            .objects
            .iter()
            .filter(|o| is_observable(o))
            .filter_map(|o| {
                let c = [o.box_in_ego.center.x, o.box_in_ego.center.y];
                (distance_to_polyline(c, &line) <= input.config.lane_half_width_m)
                    .then(|| ObjectTarget::of(o).map(|t| (arc_position(c, &line), t)))
                    .flatten()
            })
            .collect();
        on_lane.sort_by(|a, b| {
            a.0.total_cmp(&b.0)
                .then_with(|| a.1.annotation_token.cmp(&b.1.annotation_token))
        });
        let objects: Vec<ObjectTarget> = on_lane.into_iter().map(|(_, t)| t).collect();

        let question = BTreeMap::from([
            ("p1", format::point(query[0])),
            ("p2", format::point(query[1])),
            ("p3", format::point(query[2])),
        ]);
        let list = objects.iter().map(describe).collect::<Vec<_>>().join("; ");
        let (form, answer) = match objects.len() {
            0 => ("none", BTreeMap::new()),
            1 => ("one", BTreeMap::from([("objects", list)])),
            n => (
                "many",
                BTreeMap::from([("count", n.to_string()), ("objects", list)]),
            ),
        };
        Ok(Draft {
            question,
            answer_form: form,
            answer,
            prompts: Vec::new(),
            target: Target::LaneObjects {
                lane_id: lane.id.clone(),
                lane_points: line,
                query_points: query,
                objects,
            },
        })
    }
}
