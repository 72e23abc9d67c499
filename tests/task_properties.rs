//! Every answer's numbers re-derived independently from the scene model (and,
//! for SR-04, from the raw annotation table).

use crate::common;

use common::fixture_world;
use nalgebra::Point3;
use saqa::nuscenes::NuScenes;
use saqa::scene::{CameraChannel, Keyframe, Object, Visibility};
use saqa::source::keyframe_with_lanes;
use saqa::tasks::{
    ObjectTarget, Sector, Target, TaskConfig, TaskId, TaskInput, Templates, format, make_pair, task,
};

/// Every pair of every fixture sample for seeds 0..3 and k 0..3.
fn all_pairs() -> Vec<(Keyframe, TaskId, saqa::tasks::Pair)> {
    let (db, index) = fixture_world();
    let templates = Templates::bundled().unwrap();
    let config = TaskConfig::default();
    let mut out = Vec::new();
    for token in db.sample_tokens_sorted() {
        let scene = keyframe_with_lanes(&db, Some(&index), &token, Default::default()).unwrap();
        for id in TaskId::ALL {
            for seed in 0..3 {
                for k in 0..3 {
                    let input = TaskInput {
                        scene: &scene,
                        config: &config,
                        seed,
                        k,
                    };
                    if let Ok(p) = make_pair(task(id), &input, &templates) {
                        out.push((scene.clone(), id, p));
                    }
                }
            }
        }
    }
    out
}

fn find<'a>(scene: &'a Keyframe, t: &ObjectTarget) -> &'a Object {
    scene
        .objects
        .iter()
        .find(|o| o.annotation.as_str() == t.annotation_token)
        .expect("target is a scene object")
}

fn assert_same_object(scene: &Keyframe, t: &ObjectTarget) {
    let o = find(scene, t);
    let c = o.box_in_ego.center;
    assert_eq!(t.center, [c.x, c.y, c.z]);
    assert_eq!(t.size_lwh, o.box_in_ego.size_lwh);
    assert_eq!(t.yaw_deg, o.box_in_ego.yaw_rad().to_degrees());
    assert_eq!(Some(t.class), o.class);
}

/// The SP-02 description, written out here independently of the templates.
fn description(t: &ObjectTarget) -> String {
    let r = |v: f64| (v * 10.0).round() / 10.0;
    let s = |v: f64| {
        if r(v) == 0.0 {
            "0.0".into()
        } else {
            format!("{:+.1}", r(v))
        }
    };
    format!(
        "location: ({}, {}), length: {:.1}, width: {:.1}, height: {:.1}, angles in degree: {}",
        s(t.center[0]),
        s(t.center[1]),
        r(t.size_lwh[0]),
        r(t.size_lwh[1]),
        r(t.size_lwh[2]),
        s(t.yaw_deg)
    )
}

fn independent_distance(p: [f64; 2], line: &[[f64; 2]]) -> f64 {
    let mut best = f64::INFINITY;
    for w in line.windows(2) {
        // Sample the segment finely and refine: a different method from the library's projection.
        let (a, b) = (w[0], w[1]);
        let n = 2000;
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let q = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
            best = best.min(((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt());
        }
    }
    best
}

fn candidate_in(o: &Object, camera: &str) -> bool {
    let cam = CameraChannel::from_name(camera).unwrap();
    let Some(b) = o.box_2d(cam) else { return false };
    b.width() >= 16.0
        && b.height() >= 16.0
        && o.visibility.is_none_or(|v| v >= Visibility::V40To60)
        && o.num_lidar_pts.is_none_or(|n| n >= 1)
}

#[test]
fn identification_answers_agree_with_the_scene() {
    let mut n = 0;
    for (scene, id, pair) in all_pairs() {
        if !matches!(id, TaskId::Sp02 | TaskId::Sp03 | TaskId::Sp04) {
            continue;
        }
        let Target::Object { object } = &pair.target else {
            panic!("{id}: {:?}", pair.target)
        };
        assert_same_object(&scene, object);
        let o = find(&scene, object);
        let camera = object.camera.unwrap().name();
        assert!(candidate_in(o, camera), "{id}: not a candidate");
        let b = o.box_2d(CameraChannel::from_name(camera).unwrap()).unwrap();
        assert_eq!(object.box_2d, Some(b.to_array()));
        let expected = format!(
            "The object is a {} in the {camera}, {}.",
            object.class.name(),
            description(object)
        );
        assert_eq!(pair.answer, expected);
        if id == TaskId::Sp02 {
            let px = |v: f64| (v.round() as i64).to_string();
            let boxed = format!(
                "<{camera}, {}, {}, {}, {}>",
                px(b.x1),
                px(b.y1),
                px(b.x2),
                px(b.y2)
            );
            assert!(
                pair.question.contains(&boxed),
                "{} lacks {boxed}",
                pair.question
            );
        }
        if id == TaskId::Sp04 {
            assert!(o.num_lidar_pts.unwrap() >= 5);
        }
        n += 1;
    }
    assert!(n > 500, "{n}");
}

#[test]
fn sp01_agrees_with_a_point_to_polyline_check() {
    let (mut yes, mut no) = (0, 0);
    // The example roads are four lanes wide, so nearly every point of the
    // sampling box is drivable; scenes cut down to one lane give the "No" side.
    let templates = Templates::bundled().unwrap();
    let config = TaskConfig::default();
    let mut pairs = all_pairs();
    let one_lane: Vec<Keyframe> = pairs
        .iter()
        .filter(|(_, id, _)| *id == TaskId::Sp01)
        .map(|(s, _, _)| {
            let mut s = s.clone();
            s.lanes.retain(|l| l.id.starts_with('2'));
            s
        })
        .collect();
    for scene in one_lane {
        for k in 0..5 {
            let input = TaskInput {
                scene: &scene,
                config: &config,
                seed: 11,
                k,
            };
            let pair = make_pair(task(TaskId::Sp01), &input, &templates).unwrap();
            pairs.push((scene.clone(), TaskId::Sp01, pair));
        }
    }
    for (scene, id, pair) in pairs {
        if id != TaskId::Sp01 {
            continue;
        }
        let Target::DrivablePoint {
            point, drivable, ..
        } = pair.target
        else {
            panic!()
        };
        assert!((5.0..=20.0).contains(&point[0]) && (-5.0..=5.0).contains(&point[1]));
        assert_eq!(
            point[0],
            (point[0] * 10.0).round() / 10.0,
            "the written point is the one judged"
        );
        let d = scene
            .lanes
            .iter()
            .map(|l| {
                independent_distance(
                    point,
                    &l.points_in_ego
                        .iter()
                        .map(|p| [p.x, p.y])
                        .collect::<Vec<_>>(),
                )
            })
            .fold(f64::INFINITY, f64::min);
        if (d - 1.75).abs() > 1e-3 {
            assert_eq!(drivable, d <= 1.75, "{point:?}: distance {d}");
        }
        assert_eq!(pair.answer, if drivable { "Yes" } else { "No" });
        assert!(pair.question.contains(&format::point(point)));
        if drivable { yes += 1 } else { no += 1 }
    }
    assert!(yes > 100 && no > 100, "{yes} yes, {no} no");
}

/// Even-odd ray casting: whether `p` is inside the closed ring (a method
/// other than the library's).
fn inside_ring(p: [f64; 2], ring: &[[f64; 2]]) -> bool {
    let mut inside = false;
    let mut j = ring.len() - 1;
    for i in 0..ring.len() {
        let (a, b) = (ring[i], ring[j]);
        if (a[1] > p[1]) != (b[1] > p[1])
            && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0]
        {
            inside = !inside;
        }
        j = i;
    }
    inside
}

#[test]
fn sp01_lane_segment_rule_is_the_union_of_the_surfaces_between_lane_lines() {
    let (db, index) = fixture_world();
    let templates = Templates::bundled().unwrap();
    let config = TaskConfig {
        sp01_drivable: saqa::tasks::DrivableRule::LaneSegments,
        ..TaskConfig::default()
    };
    let (mut yes, mut no, mut differ) = (0, 0, 0);
    for token in db.sample_tokens_sorted() {
        let mut scene = keyframe_with_lanes(&db, Some(&index), &token, Default::default()).unwrap();
        // Keep one direction's outer lane and widen it to 5 m, so that the
        // two rules differ between 1.75 and 2.5 m from its centerline.
        let map = scene.lane_map.as_mut().unwrap();
        map.segments.retain(|s| s.id.starts_with('1'));
        for s in &mut map.segments {
            for (line, c) in [
                (&mut s.left_laneline, &s.centerline),
                (&mut s.right_laneline, &s.centerline),
            ] {
                for (p, q) in line.iter_mut().zip(c) {
                    *p = q + (*p - q) * (2.5 / 1.75);
                }
            }
        }
        scene.lanes.retain(|l| l.id.starts_with('1'));
        for k in 0..40 {
            let input = TaskInput {
                scene: &scene,
                config: &config,
                seed: 5,
                k,
            };
            let pair = make_pair(task(TaskId::Sp01), &input, &templates).unwrap();
            let Target::DrivablePoint {
                point,
                drivable,
                distance_to_lane_m,
            } = pair.target
            else {
                panic!()
            };
            let map = scene.lane_map.as_ref().unwrap();
            let want = map
                .segments
                .iter()
                .any(|s| inside_ring(point, &s.outline_xy()));
            assert_eq!(drivable, want, "{point:?}");
            assert_eq!(pair.answer, if drivable { "Yes" } else { "No" });
            differ += usize::from(drivable != (distance_to_lane_m <= 1.75));
            if drivable { yes += 1 } else { no += 1 }
        }
        // Without the lane-segment form the sample is skipped, not answered by the other rule.
        let mut bare = scene.clone();
        bare.lane_map = None;
        let input = TaskInput {
            scene: &bare,
            config: &config,
            seed: 5,
            k: 0,
        };
        assert_eq!(
            make_pair(task(TaskId::Sp01), &input, &templates).unwrap_err(),
            saqa::tasks::Skip::NoLaneSegments
        );
    }
    assert!(
        yes > 100 && no > 100 && differ > 20,
        "{yes} yes, {no} no, {differ} where the rules differ"
    );
}

#[test]
fn sr01_lists_exactly_the_objects_on_the_lane() {
    let mut nonempty = 0;
    for (scene, id, pair) in all_pairs() {
        if id != TaskId::Sr01 {
            continue;
        }
        let Target::LaneObjects {
            lane_id,
            lane_points,
            query_points,
            objects,
        } = &pair.target
        else {
            panic!()
        };
        let lane = scene.lanes.iter().find(|l| &l.id == lane_id).unwrap();
        let line: Vec<[f64; 2]> = lane.points_in_ego.iter().map(|p| [p.x, p.y]).collect();
        assert_eq!(&line, lane_points);
        let close = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-9;
        assert!(close(query_points[0], line[0]) && close(query_points[2], *line.last().unwrap()));
        let mut expected: Vec<&str> = scene
            .objects
            .iter()
            .filter(|o| o.class.is_some() && o.num_lidar_pts.is_none_or(|n| n >= 1))
            .filter(|o| {
                independent_distance([o.box_in_ego.center.x, o.box_in_ego.center.y], &line) <= 1.75
            })
            .map(|o| o.annotation.as_str())
            .collect();
        let mut got: Vec<&str> = objects
            .iter()
            .map(|o| o.annotation_token.as_str())
            .collect();
        expected.sort();
        got.sort();
        assert_eq!(got, expected, "lane {lane_id}");
        for o in objects {
            assert_same_object(&scene, o);
            assert!(pair.answer.contains(&description(o)));
        }
        match objects.len() {
            0 => assert_eq!(pair.answer, "There is no object on the lane."),
            1 => assert!(pair.answer.starts_with("There is 1 object on the lane: a ")),
            n => assert!(
                pair.answer
                    .starts_with(&format!("There are {n} objects on the lane: "))
            ),
        }
        if !objects.is_empty() {
            nonempty += 1;
        }
    }
    assert!(nonempty > 10, "{nonempty}");
}

#[test]
fn sr02_answers_are_the_nearest_in_their_sector() {
    for (scene, id, pair) in all_pairs() {
        if id != TaskId::Sr02 {
            continue;
        }
        let Target::NearestInSector {
            sector,
            object,
            distance_m,
        } = &pair.target
        else {
            panic!()
        };
        assert_same_object(&scene, object);
        let (x, y) = (object.center[0], object.center[1]);
        assert_eq!(Sector::of(x, y), *sector);
        assert_eq!(*distance_m, x.hypot(y));
        for o in &scene.objects {
            let (ox, oy) = (o.box_in_ego.center.x, o.box_in_ego.center.y);
            let same_sector = (ox >= 0.0) == (x >= 0.0) && (oy >= 0.0) == (y >= 0.0);
            if o.class.is_some() && o.num_lidar_pts.is_none_or(|n| n >= 1) && same_sector {
                assert!(ox.hypot(oy) >= *distance_m, "{} is nearer", o.annotation);
            }
        }
        assert!(pair.question.contains(sector.words()));
        assert!(
            pair.answer
                .contains(&format!("in the {}, ", sector.words()))
        );
        assert!(pair.answer.ends_with(&format!("{}.", description(object))));
    }
}

#[test]
fn sr03_distances_and_cameras() {
    let (mut cross, mut total) = (0, 0);
    for (scene, id, pair) in all_pairs() {
        if id != TaskId::Sr03 {
            continue;
        }
        let Target::Distance {
            objects: [a, b],
            distance_m,
        } = &pair.target
        else {
            panic!()
        };
        assert_ne!(a.annotation_token, b.annotation_token);
        for o in [a, b] {
            assert_same_object(&scene, o);
            assert!(candidate_in(find(&scene, o), o.camera.unwrap().name()));
        }
        let d = Point3::from(a.center)
            .coords
            .metric_distance(&Point3::from(b.center).coords);
        assert!((d - distance_m).abs() < 1e-12);
        assert_eq!(pair.answer, format!("{:.1}", (d * 10.0).round() / 10.0));
        assert_eq!(pair.prompts.len(), 2);
        total += 1;
        if a.camera != b.camera {
            cross += 1;
        }
    }
    assert!(cross * 2 > total, "{cross} of {total} pairs span cameras");
}

#[test]
fn sr04_positions_are_future_annotations_in_the_current_ego_frame() {
    let (db, _) = fixture_world();
    let mut n = 0;
    for (scene, id, pair) in all_pairs() {
        if id != TaskId::Sr04 {
            continue;
        }
        let Target::FuturePosition {
            object,
            dt_s,
            future_annotation_token,
            position,
        } = &pair.target
        else {
            panic!()
        };
        assert_same_object(&scene, object);
        let (translation, instance, sample_ts) = raw_annotation(&db, future_annotation_token);
        assert_eq!(instance, object.instance_token);
        let p = scene.ego_from_global * Point3::new(translation[0], translation[1], translation[2]);
        assert!((p.x - position[0]).abs() < 1e-9 && (p.y - position[1]).abs() < 1e-9);
        let dt = (sample_ts - scene.timestamp_us) as f64 * 1e-6;
        assert!((dt - dt_s).abs() <= 0.25, "{dt} vs {dt_s}");
        assert_eq!(*dt_s, (dt_s * 2.0).round() / 2.0, "0.5 s steps");
        assert_eq!(pair.answer, format::point(*position));
        n += 1;
    }
    assert!(n > 50, "{n}");
}

/// (translation, instance token, sample timestamp) straight from the table.
fn raw_annotation(db: &NuScenes, token: &str) -> ([f64; 3], String, i64) {
    let a = db
        .sample_annotation
        .iter()
        .find(|a| a.token == token)
        .unwrap();
    let ts = db.sample.records()[a.sample].timestamp;
    (
        a.translation,
        db.instance.records()[a.instance].token.to_string(),
        ts,
    )
}
