//! `saqa bench baseline`: the sensor-blind answers are the training split's
//! statistics, every one is read by the evaluator, and the scores they get
//! are the ones those statistics imply.

use crate::common;

use common::{fixture_world, gen_config, read_records, run_in_pool, samples_of};
use saqa::eval::baseline::{Baseline, RecordKind};
use saqa::tasks::{Target, TaskConfig, TaskId, Templates, format::round1};

/// The example world's two training scenes.
const TRAIN_SCENES: [&str; 2] = ["synth-0001", "synth-0002"];

/// The blind statistics of the training scenes (seed 0).
fn train_stats(db: &saqa::nuscenes::NuScenes, index: &saqa::openlane::SubsetIndex) -> Baseline {
    let train: Vec<String> = TRAIN_SCENES
        .iter()
        .flat_map(|s| samples_of(db, s))
        .collect();
    let templates = Templates::bundled().unwrap();
    Baseline::of_split(
        db,
        Some(index),
        &train,
        &templates,
        &TaskConfig::default(),
        0,
    )
    .unwrap()
}

/// The grounding benchmark of the held-out scene (seed 0).
fn heldout_bench(db: &saqa::nuscenes::NuScenes) -> Vec<saqa::bench::grounding::GroundingRecord> {
    let templates = Templates::bundled().unwrap();
    saqa::bench::grounding::benchmark(
        db,
        &samples_of(db, "synth-0003"),
        0,
        &templates,
        &TaskConfig::default(),
    )
    .unwrap()
}

#[test]
fn blind_answers_are_the_training_statistics_and_score_as_they_imply() {
    let (db, index) = fixture_world();
    let templates = Templates::bundled().unwrap();
    let stats = train_stats(&db, &index);

    // The same statistics as the pairs `generate` writes for those scenes.
    let tmp = tempfile::tempdir().unwrap();
    let mut config = gen_config(&TRAIN_SCENES, &tmp.path().join("train"), 1, 0);
    config.images = false;
    run_in_pool(2, &config);
    let train_records = read_records(&tmp.path().join("train/qa.jsonl"));
    assert_eq!(
        Baseline::from_targets(train_records.iter().map(|r| (r.task, &r.target))),
        stats
    );

    // Answer another scene's records.
    let mut config = gen_config(&["synth-0003"], &tmp.path().join("eval"), 1, 0);
    config.images = false;
    run_in_pool(2, &config);
    let qa_path = tmp.path().join("eval/qa.jsonl");
    let lines = saqa::eval::input::read_jsonl(&qa_path).unwrap();
    let answers = stats.answer_records(&db, &lines, RecordKind::Qa, &templates);
    assert!(answers.problems.is_empty(), "{:?}", answers.problems);
    let records = read_records(&qa_path);
    assert_eq!(answers.answers.len(), records.len());
    let preds = tmp.path().join("blind.jsonl");
    common::write_lines(
        &preds,
        &answers
            .answers
            .iter()
            .map(|(id, p)| serde_json::json!({"id": id, "prediction": p}).to_string())
            .collect::<Vec<_>>(),
    );
    let report = saqa::eval::qa::evaluate(&preds, Some(&qa_path)).unwrap();
    for (task, s) in &report.tasks {
        assert_eq!(s.n_unparsed, 0, "{task}: every blind answer is read");
    }
    let metric = |t: TaskId, m: &str| report.tasks[&t].metrics[m];
    let of = |t: TaskId| records.iter().filter(move |r| r.task == t);

    // SP-01: the training majority, right as often as the eval split agrees with it.
    let yes = train_records
        .iter()
        .filter(|r| matches!(r.target, Target::DrivablePoint { drivable: true, .. }))
        .count();
    let n_sp01 = train_records
        .iter()
        .filter(|r| r.task == TaskId::Sp01)
        .count();
    let majority = 2 * yes >= n_sp01;
    let agree = of(TaskId::Sp01)
        .filter(
            |r| matches!(r.target, Target::DrivablePoint { drivable, .. } if drivable == majority),
        )
        .count();
    let n = of(TaskId::Sp01).count() as f64;
    assert!((metric(TaskId::Sp01, "accuracy") - agree as f64 / n).abs() < 1e-12);

    // SR-03: the training mean (as written, to 0.1 m) for every pair.
    let distances: Vec<f64> = train_records
        .iter()
        .filter_map(|r| match r.target {
            Target::Distance { distance_m, .. } => Some(distance_m),
            _ => None,
        })
        .collect();
    let mean = round1(distances.iter().sum::<f64>() / distances.len() as f64);
    let errors: Vec<f64> = of(TaskId::Sr03)
        .filter_map(|r| match r.target {
            Target::Distance { distance_m, .. } => Some((mean - distance_m).abs()),
            _ => None,
        })
        .collect();
    let want = errors.iter().sum::<f64>() / errors.len() as f64;
    assert!((metric(TaskId::Sr03, "abs_error_m") - want).abs() < 1e-9);

    // SR-04: the object where it is now: the error is how far it moves.
    let moves: Vec<f64> = of(TaskId::Sr04)
        .filter_map(|r| match &r.target {
            Target::FuturePosition {
                object, position, ..
            } => Some(
                (round1(object.center[0]) - position[0])
                    .hypot(round1(object.center[1]) - position[1]),
            ),
            _ => None,
        })
        .collect();
    let want = moves.iter().sum::<f64>() / moves.len() as f64;
    assert!((metric(TaskId::Sr04, "displacement_error_m") - want).abs() < 1e-9);

    // SP-02: the training split's most frequent class, so its class
    // accuracy is that class's share of the eval records.
    let class = stats.object_means(TaskId::Sp02).unwrap().class;
    let same = of(TaskId::Sp02)
        .filter(|r| matches!(&r.target, Target::Object { object } if object.class == class))
        .count();
    let n = of(TaskId::Sp02).count() as f64;
    assert!((metric(TaskId::Sp02, "class_accuracy") - same as f64 / n).abs() < 1e-12);

    // The grounding benchmark gets an answer for every record too.
    let bench = heldout_bench(&db);
    let bench_path = tmp.path().join("bench.jsonl");
    common::write_lines(
        &bench_path,
        &bench
            .iter()
            .map(|r| serde_json::to_string(r).unwrap())
            .collect::<Vec<_>>(),
    );
    let lines = saqa::eval::input::read_jsonl(&bench_path).unwrap();
    let answers = stats.answer_records(&db, &lines, RecordKind::Grounding, &templates);
    assert!(answers.problems.is_empty(), "{:?}", answers.problems);
    assert_eq!(answers.answers.len(), bench.len());

    // A record of a sample the tables lack: said so, and given the empty
    // answer (scored as unparsed), so the file still answers every record.
    let mut stranger = serde_json::to_value(&bench[0]).unwrap();
    stranger["id"] = "GR-stranger-0-15".into();
    stranger["sample_token"] = "not-a-sample".into();
    let lines = saqa::eval::input::JsonLines::from_values("bench", vec![stranger]).unwrap();
    let answers = stats.answer_records(&db, &lines, RecordKind::Grounding, &templates);
    assert_eq!(
        answers.answers,
        vec![("GR-stranger-0-15".to_string(), String::new())]
    );
    assert_eq!(answers.unanswered, 1);
    assert!(
        answers.problems[0]
            .message
            .contains("sample \"not-a-sample\" is not in the tables"),
        "{:?}",
        answers.problems
    );
}

#[test]
fn the_lidar_readout_reads_the_sweep_and_beats_the_blind_answers() {
    use saqa::eval::baseline::Readout;
    let (db, index) = fixture_world();
    let templates = Templates::bundled().unwrap();
    let stats = train_stats(&db, &index);
    let bench = heldout_bench(&db);
    let records: Vec<serde_json::Value> = bench
        .iter()
        .map(|r| serde_json::to_value(r).unwrap())
        .collect();
    let lines = saqa::eval::input::JsonLines::from_values("bench", records.clone()).unwrap();
    let score = |readout| {
        let a = stats.answer_records_with(&db, &lines, RecordKind::Grounding, &templates, readout);
        assert!(a.problems.is_empty(), "{:?}", a.problems);
        assert_eq!(a.answers.len(), bench.len());
        let with: Vec<serde_json::Value> = records
            .iter()
            .zip(&a.answers)
            .map(|(r, (id, p))| {
                assert_eq!(r["id"], id.as_str());
                let mut r = r.clone();
                r["prediction"] = p.clone().into();
                r
            })
            .collect();
        let l = saqa::eval::input::JsonLines::from_values("pred", with).unwrap();
        (
            saqa::eval::grounding::evaluate_lines(&l, None),
            a.lidar_fallbacks,
        )
    };
    let (blind, none) = score(Readout::Blind);
    let (lidar, fallbacks) = score(Readout::Lidar);
    assert_eq!(none, 0);
    assert!(
        fallbacks < bench.len() / 2,
        "{fallbacks} of {} boxes without a point",
        bench.len()
    );
    // The same class and size, nearer the truth: a higher mIoU and closer centres.
    assert_eq!(blind.class_accuracy, lidar.class_accuracy);
    assert!(
        lidar.miou > blind.miou + 0.05,
        "LiDAR {} vs blind {}",
        lidar.miou,
        blind.miou
    );
    assert!(
        lidar.detection.overall.precision["2"] > blind.detection.overall.precision["2"],
        "{:?} vs {:?}",
        lidar.detection.overall,
        blind.detection.overall
    );
}
