//! The evaluation toolkit end to end on the example data, and its handling of
//! bad prediction files.

use crate::common;

use std::path::{Path, PathBuf};

use common::write_lines;
use saqa::bench::grounding::{GroundingRecord, frame_records};
use saqa::eval::planning::Protocol;
use saqa::nuscenes::KeyframeOptions;
use saqa::nuscenes::map_expansion::MapExpansion;
use saqa::tasks::{TaskConfig, Templates};

fn grounding_bench() -> Vec<GroundingRecord> {
    let (db, _) = common::fixture_world();
    let templates = Templates::bundled().unwrap();
    db.sample_tokens_sorted()
        .iter()
        .flat_map(|t| {
            frame_records(
                &db.build_keyframe(t, KeyframeOptions::default()).unwrap(),
                0,
                &templates,
                &TaskConfig::default(),
            )
        })
        .collect()
}

/// An independent IoU: the intersection polygon as the hull of A's corners in
/// B, B's corners in A, and the edge crossings (a different method from
/// clipping).
fn independent_iou(a: [f64; 5], b: [f64; 5]) -> f64 {
    let corners = |r: [f64; 5]| -> Vec<[f64; 2]> {
        let (s, c) = r[4].sin_cos();
        [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
            .iter()
            .map(|(u, v)| {
                let (dx, dy) = (u * r[2] / 2.0, v * r[3] / 2.0);
                [r[0] + c * dx - s * dy, r[1] + s * dx + c * dy]
            })
            .collect()
    };
    let inside = |p: [f64; 2], poly: &[[f64; 2]]| {
        (0..4).all(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % 4]);
            (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= -1e-12
        })
    };
    let (pa, pb) = (corners(a), corners(b));
    let mut pts: Vec<[f64; 2]> = pa.iter().filter(|p| inside(**p, &pb)).copied().collect();
    pts.extend(pb.iter().filter(|p| inside(**p, &pa)));
    for i in 0..4 {
        for j in 0..4 {
            let (p, r) = (
                pa[i],
                [pa[(i + 1) % 4][0] - pa[i][0], pa[(i + 1) % 4][1] - pa[i][1]],
            );
            let (q, s) = (
                pb[j],
                [pb[(j + 1) % 4][0] - pb[j][0], pb[(j + 1) % 4][1] - pb[j][1]],
            );
            let den = r[0] * s[1] - r[1] * s[0];
            if den.abs() < 1e-15 {
                continue;
            }
            let t = ((q[0] - p[0]) * s[1] - (q[1] - p[1]) * s[0]) / den;
            let u = ((q[0] - p[0]) * r[1] - (q[1] - p[1]) * r[0]) / den;
            if (0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u) {
                pts.push([p[0] + t * r[0], p[1] + t * r[1]]);
            }
        }
    }
    if pts.len() < 3 {
        return 0.0;
    }
    let cx = pts.iter().map(|p| p[0]).sum::<f64>() / pts.len() as f64;
    let cy = pts.iter().map(|p| p[1]).sum::<f64>() / pts.len() as f64;
    pts.sort_by(|p, q| {
        (p[1] - cy)
            .atan2(p[0] - cx)
            .total_cmp(&(q[1] - cy).atan2(q[0] - cx))
    });
    let n = pts.len();
    let inter = (0..n)
        .map(|i| pts[i][0] * pts[(i + 1) % n][1] - pts[(i + 1) % n][0] * pts[i][1])
        .sum::<f64>()
        .abs()
        / 2.0;
    inter / (a[2] * a[3] + b[2] * b[3] - inter)
}

#[test]
fn grounding_with_its_own_answers() {
    let bench = grounding_bench();
    assert!(bench.len() > 60);
    let ranges: std::collections::BTreeSet<&str> = bench.iter().map(|r| r.range.name()).collect();
    assert_eq!(ranges.len(), 4, "every distance group is populated");
    let r1 = |v: f64| (v * 10.0).round() / 10.0;
    let mut per_record = Vec::new();
    for r in &bench {
        let (iou, parsed) = saqa::eval::grounding::score_answer(&r.target, &r.answer);
        let p = parsed.expect("own answer parses");
        assert!(p.is_full());
        assert_eq!(p.class, Some(r.target.class));
        let t = &r.target;
        let gt = [
            t.center[0],
            t.center[1],
            t.size_lwh[0],
            t.size_lwh[1],
            t.yaw_deg.to_radians(),
        ];
        let rounded = [
            r1(t.center[0]),
            r1(t.center[1]),
            r1(t.size_lwh[0]),
            r1(t.size_lwh[1]),
            r1(t.yaw_deg).to_radians(),
        ];
        let expected = independent_iou(gt, rounded);
        assert!(
            (iou - expected).abs() < 1e-9,
            "{}: {iou} vs {expected}",
            r.id
        );
        per_record.push((r.range, iou));
    }
    // Through the evaluator and the file format.
    let tmp = tempfile::tempdir().unwrap();
    let preds = tmp.path().join("preds.jsonl");
    let lines: Vec<String> = bench
        .iter()
        .map(|r| {
            let mut v = serde_json::to_value(r).unwrap();
            v["prediction"] = r.answer.clone().into();
            v.to_string()
        })
        .collect();
    write_lines(&preds, &lines);
    let rep = saqa::eval::grounding::evaluate(&preds, None).unwrap();
    assert_eq!((rep.n, rep.n_unparsed, rep.n_missing), (bench.len(), 0, 0));
    assert_eq!(rep.class_accuracy, 1.0);
    let mut means = Vec::new();
    for (name, s) in &rep.ranges {
        let mine: Vec<f64> = per_record
            .iter()
            .filter(|(r, _)| r == name)
            .map(|(_, v)| *v)
            .collect();
        assert_eq!(s.count, mine.len());
        let m = mine.iter().sum::<f64>() / mine.len() as f64;
        assert!((s.miou - m).abs() < 1e-12);
        means.push(m);
    }
    assert!((rep.miou - means.iter().sum::<f64>() / 4.0).abs() < 1e-12);
    assert!(rep.miou > 0.8 && rep.miou < 1.0);
    // Detection-style: the answers round to 0.1 m and 0.1 deg, so every one
    // is a match at every distance, with errors within the rounding.
    let d = &rep.detection;
    assert_eq!(d.overall.count, bench.len());
    assert_eq!(d.overall.n_matched, bench.len());
    for (t, p) in &d.overall.precision {
        assert_eq!(*p, 1.0, "precision at {t} m");
    }
    assert_eq!(
        d.overall.precision.keys().collect::<Vec<_>>(),
        ["0.5", "1", "2", "4"]
    );
    assert!(d.overall.trans_err.unwrap() <= 0.05 * 2f64.sqrt());
    assert!(d.overall.scale_err.unwrap() < 0.05);
    assert!(d.overall.orient_err.unwrap() <= 0.05f64.to_radians() + 1e-12);
    let per_group: usize = d.ranges.values().map(|g| g.count).sum();
    assert_eq!(per_group, bench.len());
    for (name, g) in &d.ranges {
        assert_eq!(g.count, rep.ranges[name].count);
    }
    // {id, prediction} with --bench gives the same numbers.
    let bench_file = tmp.path().join("bench.jsonl");
    write_lines(
        &bench_file,
        &bench
            .iter()
            .map(|r| serde_json::to_string(r).unwrap())
            .collect::<Vec<_>>(),
    );
    let short: Vec<String> = bench
        .iter()
        .map(|r| serde_json::json!({"id": r.id, "prediction": r.answer}).to_string())
        .collect();
    write_lines(&preds, &short);
    let rep2 = saqa::eval::grounding::evaluate(&preds, Some(&bench_file)).unwrap();
    assert_eq!(rep2.miou, rep.miou);
}

fn planning_gt(protocol: Protocol) -> Vec<saqa::eval::planning::PlanningGt> {
    let (db, _) = common::fixture_world();
    let map = MapExpansion::load(&common::fixtures().join("nuscenes"), "synth-town").unwrap();
    db.sample_tokens_sorted()
        .iter()
        .filter_map(|t| {
            let s = db.build_keyframe(t, KeyframeOptions::default()).unwrap();
            saqa::bench::planning::frame_record(&db, &s, protocol, Some(&map)).unwrap()
        })
        .collect()
}

fn eval_planning(
    gt: &[saqa::eval::planning::PlanningGt],
    preds: &[String],
) -> saqa::eval::planning::PlanningReport {
    let tmp = tempfile::tempdir().unwrap();
    let (g, p) = (tmp.path().join("gt.jsonl"), tmp.path().join("p.jsonl"));
    write_lines(
        &g,
        &gt.iter()
            .map(|r| serde_json::to_string(r).unwrap())
            .collect::<Vec<_>>(),
    );
    write_lines(&p, preds);
    saqa::eval::planning::evaluate(&p, &g).unwrap()
}

#[test]
fn planning_gt_as_prediction_scores_zero() {
    for protocol in [Protocol::Omnidrive, Protocol::Bevplanner] {
        let gt = planning_gt(protocol);
        assert_eq!(
            gt.len(),
            12,
            "3 scenes x (10 - 6) samples with 6 future keyframes"
        );
        assert!(
            gt.iter()
                .all(|g| g.obstacles.len() == 6 && g.obstacles.iter().any(|o| !o.is_empty()))
        );
        let preds: Vec<String> = gt
            .iter()
            .map(|g| {
                serde_json::json!({"sample_token": g.sample_token, "trajectory": g.gt_trajectory})
                    .to_string()
            })
            .collect();
        let r = eval_planning(&gt, &preds);
        assert_eq!((r.n_valid, r.n_unparsed, r.n_missing), (12, 0, 0));
        assert_eq!(r.l2.unwrap().avg, 0.0);
        assert_eq!(r.collision.unwrap().avg, 0.0, "{protocol:?}");
        if protocol == Protocol::Omnidrive {
            assert_eq!(r.intersection.as_ref().unwrap().avg, 0.0);
        }
    }
}

#[test]
fn planning_catches_leaving_the_road_and_hitting_the_car_ahead() {
    let gt = planning_gt(Protocol::Omnidrive);
    // Swerving 20 m to the right leaves the drivable area by 2 s.
    let off: Vec<String> = gt
        .iter()
        .map(|g| {
            let t: Vec<[f64; 2]> = g
                .gt_trajectory
                .iter()
                .enumerate()
                .map(|(k, p)| [p[0], p[1] - 5.0 * (k as f64 + 1.0)])
                .collect();
            serde_json::json!({"sample_token": g.sample_token, "trajectory": t}).to_string()
        })
        .collect();
    let r = eval_planning(&gt, &off);
    let i = r.intersection.unwrap();
    assert_eq!((i.s2, i.s3), (1.0, 1.0), "{i:?}");
    assert!(r.l2.unwrap().s1 > 5.0);
    // Driving 3 x faster than the ego runs into the vehicles ahead in its lane.
    let fast: Vec<String> = gt
        .iter()
        .map(|g| {
            let t: Vec<[f64; 2]> = g
                .gt_trajectory
                .iter()
                .map(|p| [p[0] * 3.0, p[1] * 3.0])
                .collect();
            format!(
                "{{\"sample_token\": \"{}\", \"prediction\": \"[PT, {}]\"}}",
                g.sample_token,
                t.iter()
                    .map(|p| format!("({:+.2}, {:+.2})", p[0], p[1]))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
        .collect();
    let r = eval_planning(&gt, &fast);
    assert_eq!(r.n_valid, 12);
    let c = r.collision.unwrap();
    assert!(c.s3 > 0.3, "{c:?}");
}

fn tmp_file(dir: &Path, name: &str, content: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, content).unwrap();
    p
}

#[test]
fn bad_prediction_files_are_reported_by_line() {
    let bench = grounding_bench();
    let tmp = tempfile::tempdir().unwrap();
    let bench_file = tmp.path().join("bench.jsonl");
    write_lines(
        &bench_file,
        &bench
            .iter()
            .map(|r| serde_json::to_string(r).unwrap())
            .collect::<Vec<_>>(),
    );
    let ok =
        |r: &GroundingRecord| serde_json::json!({"id": r.id, "prediction": r.answer}).to_string();

    // Empty file: an error, not a zero score.
    let empty = tmp_file(tmp.path(), "empty.jsonl", b"");
    let e = saqa::eval::grounding::evaluate(&empty, Some(&bench_file))
        .unwrap_err()
        .to_string();
    assert!(e.contains("empty.jsonl") && e.contains("no records"), "{e}");

    let big = format!(
        "{{\"id\": \"{}\", \"prediction\": \"{}\"}}",
        bench[5].id,
        "x".repeat(10 << 20)
    );
    let lines = [
        ok(&bench[0]),                                                         // 1 fine
        serde_json::json!({"id": bench[1].id, "prediction": 3.5}).to_string(), // 2 wrong type
        ok(&bench[0]),                                                         // 3 duplicate
        "[1, 2, 3]".to_string(),                                               // 4 not an object
        r#"{"id": "x", "prediction": NaN}"#.to_string(),                       // 5 NaN is not JSON
        big,                                                                   // 6 10 MB line
        serde_json::json!({"id": "GR-nope", "prediction": "a"}).to_string(),   // 7 unknown id
        ok(&bench[2]),                                                         // 8 fine
        format!("{{\"id\": \"{}\", \"predic", bench[3].id),                    // 9 truncated
    ];
    let preds = tmp_file(tmp.path(), "bad.jsonl", lines.join("\n").as_bytes());
    let r = saqa::eval::grounding::evaluate(&preds, Some(&bench_file)).unwrap();
    let at = |line: usize| {
        r.problems
            .iter()
            .find(|p| p.line == line)
            .map(|p| p.message.clone())
            .unwrap_or_default()
    };
    assert!(
        at(2).contains("`prediction` must be a string"),
        "{:?}",
        r.problems
    );
    assert!(at(3).contains("duplicate"));
    assert!(at(4).contains("expected a JSON object"));
    assert!(at(5).contains("not valid JSON"));
    assert!(at(6).contains("byte limit"));
    assert!(at(7).contains("not in the benchmark"));
    assert!(at(9).contains("truncated"), "{}", at(9));
    assert!(r.problems.iter().all(|p| p.file.ends_with("bad.jsonl")));
    assert_eq!(r.problems.len(), 7);
    // The valid rest is evaluated: records 0 and 2 scored, everything else unparsed.
    assert_eq!(r.n, bench.len());
    assert_eq!(r.n_unparsed, bench.len() - 2);
    assert!(r.miou > 0.0);

    // Planning and language on garbage: messages, no panic.
    let gt = planning_gt(Protocol::Omnidrive);
    let g = tmp.path().join("gt.jsonl");
    write_lines(
        &g,
        &gt.iter()
            .map(|r| serde_json::to_string(r).unwrap())
            .collect::<Vec<_>>(),
    );
    let plan = [
        serde_json::json!({"sample_token": gt[0].sample_token, "trajectory": [[1.0, 0.0], [2.0, 0.0]]}).to_string(),
        serde_json::json!({"sample_token": gt[1].sample_token, "trajectory": "fast"}).to_string(),
        serde_json::json!({"sample_token": gt[2].sample_token, "prediction": "[PT, (+1.00, 0.00)]"}).to_string(),
        serde_json::json!({"sample_token": gt[3].sample_token, "trajectory": gt[3].gt_trajectory}).to_string(),
    ];
    let p = tmp_file(tmp.path(), "plan.jsonl", plan.join("\n").as_bytes());
    let r = saqa::eval::planning::evaluate(&p, &g).unwrap();
    assert_eq!((r.n_valid, r.n_unparsed, r.n_missing), (1, 3, 8));
    assert!(
        r.problems
            .iter()
            .any(|p| p.line == 1 && p.message.contains("needs 6"))
    );
    let lang = tmp_file(tmp.path(), "lang.jsonl", b"{\"id\": \"a\", \"prediction\": \"go\", \"references\": []}\n{\"id\": \"b\", \"prediction\": \"go\", \"references\": [\"go on\"]}\n");
    let r = saqa::eval::language::evaluate(&lang, false).unwrap();
    assert_eq!(r.scores.n, 1);
    assert!(r.problems[0].line == 1 && r.problems[0].message.contains("empty"));
}

#[test]
fn qa_scores_perfect_and_wrong_answers() {
    let tmp = tempfile::tempdir().unwrap();
    let mut config = common::gen_config(&["synth-0001", "synth-0003"], tmp.path(), 2, 9);
    config.images = false; // scores read the text only
    common::generate_on_fixtures(&config);
    let qa = tmp.path().join("qa.jsonl");
    let records = common::read_records(&qa);
    // Every answer graded against its own target is perfect up to the 0.1 rounding.
    let own: Vec<String> = records
        .iter()
        .map(|r| serde_json::json!({"id": r.id, "prediction": r.answer}).to_string())
        .collect();
    let p = tmp.path().join("own.jsonl");
    write_lines(&p, &own);
    let rep = saqa::eval::qa::evaluate(&p, Some(&qa)).unwrap();
    assert!(rep.problems.is_empty(), "{:?}", rep.problems);
    assert_eq!(rep.tasks.len(), 8);
    use saqa::tasks::TaskId::*;
    let m = |t, k: &str| rep.tasks[&t].metrics[k];
    assert_eq!(m(Sp01, "accuracy"), 1.0);
    for t in [Sp02, Sp03, Sp04] {
        assert_eq!(m(t, "class_accuracy"), 1.0);
        assert!(m(t, "iou") > 0.8);
        assert!(m(t, "center_error_m") < 0.071);
        assert!(m(t, "yaw_error_deg") <= 0.05 + 1e-9);
    }
    assert_eq!((m(Sr01, "precision"), m(Sr01, "recall")), (1.0, 1.0));
    assert_eq!(m(Sr02, "accuracy"), 1.0);
    assert!(m(Sr03, "abs_error_m") <= 0.05 + 1e-9);
    assert!(m(Sr04, "displacement_error_m") < 0.071);
    assert!(rep.tasks.values().all(|s| s.n_unparsed == 0));
    // Nonsense answers: every task's unparsed count is its size, accuracy 0.
    let junk: Vec<String> = records
        .iter()
        .map(|r| serde_json::json!({"id": r.id, "prediction": "I am not sure."}).to_string())
        .collect();
    write_lines(&p, &junk);
    let rep = saqa::eval::qa::evaluate(&p, Some(&qa)).unwrap();
    assert_eq!(rep.tasks[&Sp02].n_unparsed, rep.tasks[&Sp02].n);
    assert_eq!(rep.tasks[&Sp02].metrics["iou"], 0.0);
    assert_eq!(rep.tasks[&Sr02].metrics["accuracy"], 0.0);
}

/// One predictions join serves all four evaluators: an unreadable answer on
/// a known id is unparsed (not missing), and an unknown id, a second
/// prediction and a line without its key read the same in every report.
#[test]
fn every_evaluator_joins_predictions_the_same_way() {
    use saqa::eval::input::JsonLines;
    use serde_json::json;
    let lines = |name: &str, v: Vec<serde_json::Value>| JsonLines::from_values(name, v).unwrap();
    let messages = |problems: &[saqa::eval::input::Problem]| -> Vec<(usize, String)> {
        problems
            .iter()
            .map(|p| (p.line, p.message.clone()))
            .collect()
    };
    let expect = |key: &str, id: &str, reference: &str, bad: &str| {
        vec![
            (1, format!("{bad}; scored as unparsed")),
            (
                2,
                format!("duplicate prediction for {id:?} (first at line 1); ignored"),
            ),
            (3, format!("{key} \"nope\" is not in {reference}; ignored")),
            (4, format!("missing field `{key}`")),
        ]
    };

    let bench = grounding_bench();
    let id = bench[0].id.clone();
    let preds = vec![
        json!({"id": id, "prediction": 3}),
        json!({"id": id, "prediction": "x"}),
        json!({"id": "nope", "prediction": "x"}),
        json!({"prediction": "x"}),
    ];
    let bench_lines = lines(
        "bench",
        bench
            .iter()
            .map(|r| serde_json::to_value(r).unwrap())
            .collect(),
    );
    let g = saqa::eval::grounding::evaluate_lines(&lines("p", preds.clone()), Some(&bench_lines));
    assert_eq!((g.n_missing, g.n_unparsed), (bench.len() - 1, bench.len()));
    let bad = "field `prediction` must be a string, found a number";
    assert_eq!(
        messages(&g.problems),
        expect("id", &id, "the benchmark", bad)
    );

    let tmp = tempfile::tempdir().unwrap();
    let mut config = common::gen_config(&["synth-0001"], tmp.path(), 1, 9);
    config.images = false; // the join reads the text only
    common::generate_on_fixtures(&config);
    let records = common::read_records(&tmp.path().join("qa.jsonl"));
    let qa_lines = lines(
        "qa",
        records
            .iter()
            .map(|r| serde_json::to_value(r).unwrap())
            .collect(),
    );
    let preds: Vec<_> = preds
        .into_iter()
        .map(|mut p| {
            if p["id"] == json!(id) {
                p["id"] = json!(records[0].id);
            }
            p
        })
        .collect();
    let q = saqa::eval::qa::evaluate_lines(&lines("p", preds), Some(&qa_lines));
    assert_eq!(q.n_missing, records.len() - 1);
    assert_eq!(
        messages(&q.problems),
        expect("id", &records[0].id, "the QA file", bad)
    );

    let gt = planning_gt(Protocol::Omnidrive);
    let token = gt[0].sample_token.clone();
    let gt_lines = lines(
        "gt",
        gt.iter()
            .map(|r| serde_json::to_value(r).unwrap())
            .collect(),
    );
    let preds = vec![
        json!({"sample_token": token, "trajectory": "fast"}),
        json!({"sample_token": token, "trajectory": gt[0].gt_trajectory}),
        json!({"sample_token": "nope", "trajectory": gt[0].gt_trajectory}),
        json!({"trajectory": gt[0].gt_trajectory}),
    ];
    let p = saqa::eval::planning::evaluate_lines(&lines("p", preds), &gt_lines);
    assert_eq!((p.n_valid, p.n_unparsed, p.n_missing), (0, 1, gt.len() - 1));
    assert_eq!(
        messages(&p.problems),
        expect(
            "sample_token",
            &token,
            "the GT",
            "`trajectory` must be an array of [x, y], found a string"
        )
    );

    let l = saqa::eval::language::evaluate_lines(
        &lines(
            "p",
            vec![
                json!({"id": "a", "prediction": 3, "references": ["go"]}),
                json!({"id": "a", "prediction": "go", "references": ["go"]}),
                json!({"id": "b", "prediction": "go", "references": ["go"]}),
                json!({"prediction": "go", "references": ["go"]}),
            ],
        ),
        false,
    );
    assert_eq!(
        messages(&l.problems),
        vec![
            (1, format!("{bad}; left out")),
            (
                2,
                "duplicate prediction for \"a\" (first at line 1); ignored".to_string()
            ),
            (4, "missing field `id`".to_string()),
        ]
    );
}

#[test]
fn an_embedded_prediction_is_read_from_its_own_records_line_only() {
    use saqa::eval::input::JsonLines;
    use serde_json::json;
    let tmp = tempfile::tempdir().unwrap();
    let mut config = common::gen_config(&["synth-0001"], tmp.path(), 1, 9);
    config.tasks = vec![saqa::tasks::TaskId::Sp02];
    config.images = false; // the join reads the text only
    common::generate_on_fixtures(&config);
    let r = common::read_records(&tmp.path().join("qa.jsonl")).remove(0);
    let mut good = serde_json::to_value(&r).unwrap();
    good["prediction"] = json!(r.answer);
    // The same id first on a line whose target is not one (rejected), with a
    // wrong answer, then on a valid line with the right one.
    let mut rejected = good.clone();
    rejected["target"] = json!("not a target");
    rejected["prediction"] = json!("I see nothing.");
    let q = saqa::eval::qa::evaluate_lines(
        &JsonLines::from_values("qa", vec![rejected.clone(), good.clone()]).unwrap(),
        None,
    );
    let s = &q.tasks[&saqa::tasks::TaskId::Sp02];
    assert_eq!((q.n, s.n_unparsed), (1, 0), "{:?}", q.problems);
    assert!(
        s.metrics["class_accuracy"] == 1.0 && s.metrics["iou"] > 0.5,
        "{s:?}"
    );
    assert_eq!(q.problems.len(), 1, "{:?}", q.problems);
    assert_eq!(q.problems[0].line, 1);
    // The grounding benchmark alike: a left-out line's answer is not used.
    let bench = grounding_bench();
    let mut good = serde_json::to_value(&bench[0]).unwrap();
    let answer = good["answer"].clone();
    good["prediction"] = answer;
    let mut rejected = good.clone();
    rejected["target"] = json!(null);
    rejected["prediction"] = json!("I see nothing.");
    let g = saqa::eval::grounding::evaluate_lines(
        &JsonLines::from_values("bench", vec![rejected, good]).unwrap(),
        None,
    );
    assert_eq!((g.n, g.n_unparsed), (1, 0), "{:?}", g.problems);
    assert!(g.miou > 0.5 && g.class_accuracy == 1.0, "{g:?}");
}

#[test]
fn the_fields_success_within_25_percent_and_mean_absolute_errors_by_hand() {
    use saqa::tasks::TaskId::{Sp02, Sr02, Sr03};
    let tmp = tempfile::tempdir().unwrap();
    let mut config = common::gen_config(&["synth-0001"], &tmp.path().join("g"), 1, 3);
    config.images = false; // scores read the text only
    common::generate_on_fixtures(&config);
    let records = common::read_records(&tmp.path().join("g/qa.jsonl"));
    let of = |t: saqa::tasks::TaskId| records.iter().find(|r| r.task == t).unwrap().clone();
    // SR-03 at a true distance of 20 m: 15 and 25 m are in (both ends
    // count), 14.9 m is not, an unparsed answer is a failure.
    let mut qa = Vec::new();
    let mut preds = Vec::new();
    for (i, answer) in ["15 m", "25 m", "14.9 m", "not sure"].iter().enumerate() {
        let mut r = serde_json::to_value(of(Sr03)).unwrap();
        r["id"] = format!("d{i}").into();
        r["target"]["distance_m"] = 20.0.into();
        qa.push(r.to_string());
        preds.push(serde_json::json!({"id": format!("d{i}"), "prediction": answer}).to_string());
    }
    // SP-02 and SR-02 with the object at (30, 40), 50 m away, 4 x 2 x 1.5 m:
    // the centre is within 25 % up to 12.5 m off, each size within 25 %.
    let object = |x: f64, y: f64, l: f64, w: f64, h: f64| {
        format!(
            "The object is a car in the front left, same direction as you, location: ({x:+.1}, {y:+.1}), length: {l:.1}, width: {w:.1}, height: {h:.1}, angles in degree: 0.0."
        )
    };
    let answers = [
        object(30.0, 52.5, 5.0, 1.5, 1.5), // centre 12.5 m off: in; sizes at +25 % / -25 %: in
        object(30.0, 53.0, 4.0, 2.6, 1.5), // centre 13 m off: out; width +30 %: out
        "no idea".to_string(),             // unparsed: both failures
    ];
    for t in [Sp02, Sr02] {
        for (i, answer) in answers.iter().enumerate() {
            let mut r = serde_json::to_value(of(t)).unwrap();
            let id = format!("{}-{i}", t.code());
            r["id"] = id.clone().into();
            r["target"]["object"]["center"] = serde_json::json!([30.0, 40.0, 0.5]);
            r["target"]["object"]["size_lwh"] = serde_json::json!([4.0, 2.0, 1.5]);
            qa.push(r.to_string());
            preds.push(serde_json::json!({"id": id, "prediction": answer}).to_string());
        }
    }
    let (q, p) = (tmp.path().join("qa.jsonl"), tmp.path().join("p.jsonl"));
    write_lines(&q, &qa);
    write_lines(&p, &preds);
    let rep = saqa::eval::qa::evaluate(&p, Some(&q)).unwrap();
    assert!(rep.problems.is_empty(), "{:?}", rep.problems);
    let m = |t, k: &str| rep.tasks[&t].metrics[k];
    assert_eq!(m(Sr03, "success_25"), 0.5);
    assert!((m(Sr03, "abs_error_m") - 15.1 / 3.0).abs() < 1e-12);
    assert!((m(Sr03, "rel_error") - 0.755 / 3.0).abs() < 1e-12);
    assert!(
        saqa::eval::qa::within_25_percent(15.0, 20.0)
            && !saqa::eval::qa::within_25_percent(25.01, 20.0)
    );
    for t in [Sp02, Sr02] {
        assert!((m(t, "size_success_25") - 1.0 / 3.0).abs() < 1e-12, "{t}");
        assert!((m(t, "center_success_25") - 1.0 / 3.0).abs() < 1e-12, "{t}");
        // Over the two parsed answers: centre 12.5 and 13 m off; sizes
        // (1 + 0.5 + 0) / 3 and (0 + 0.6 + 0) / 3.
        assert!((m(t, "center_error_m") - 12.75).abs() < 1e-9, "{t}");
        assert!(
            (m(t, "size_error_m") - (1.5 / 3.0 + 0.6 / 3.0) / 2.0).abs() < 1e-9,
            "{t}"
        );
        assert_eq!(rep.tasks[&t].n_unparsed, 1);
    }
}
