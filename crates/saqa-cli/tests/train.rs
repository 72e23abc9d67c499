//! The training demo, `saqa train` (`crates/saqa-cli/src/train/`): one step
//! lowers the loss, the zero gate's bitwise identity at injection, the
//! ablation rows' configs, and a short run whose report the grounding
//! evaluator reproduces from the files it wrote.
#![cfg(feature = "model")]

#[path = "../../../tests/common/mod.rs"]
mod common;

use saqa_cli::train;

/// A demo world of one train and one val scene, written once for these tests.
fn demo_world() -> &'static saqa::nuscenes::NuScenes {
    static WORLD: std::sync::OnceLock<(tempfile::TempDir, saqa::nuscenes::NuScenes)> =
        std::sync::OnceLock::new();
    &WORLD
        .get_or_init(|| {
            let tmp = tempfile::tempdir().unwrap();
            let out = tmp.path().join("world");
            saqa_synth::generate(
                &out,
                saqa_synth::Preset::Demo {
                    train_scenes: 1,
                    val_scenes: 1,
                },
                false,
                &|_, _| {},
            )
            .unwrap();
            let db = saqa::nuscenes::NuScenes::load(out.join("nuscenes"), "v1.0-mini").unwrap();
            (tmp, db)
        })
        .1
}

fn base_config(epochs: usize) -> train::ablation::RunConfig {
    train::ablation::RunConfig {
        seed: 5,
        epochs,
        lr: 1e-3,
        qformer: saqa::model::grounding::config(),
        gate: saqa::model::GateMode::PerHead,
        lidar_from_epoch: None,
    }
}

#[test]
fn one_training_step_on_the_demo_world_decreases_the_loss() {
    use saqa::model::grounding::loss;
    let db = demo_world();
    let frames =
        train::ablation::training_frames(db, &common::samples_of(db, "demo-0001")[..2], 4).unwrap();
    assert!(frames[0].len() >= 3, "a demo frame has several prompts");
    let (_vm, net, mut opt) = train::ablation::model(&base_config(1)).unwrap();
    let before = loss(&net, &frames[0], false).unwrap();
    candle_nn::Optimizer::backward_step(&mut opt, &before).unwrap();
    let after = loss(&net, &frames[0], false).unwrap();
    let (b, a) = (
        before.to_scalar::<f32>().unwrap(),
        after.to_scalar::<f32>().unwrap(),
    );
    assert!(a < b, "loss {b} -> {a}");
}

#[test]
fn at_injection_the_gated_loss_equals_the_image_only_loss_bitwise() {
    use train::ablation::{Row, train_run};
    let db = demo_world();
    let frames =
        train::ablation::training_frames(db, &common::samples_of(db, "demo-0001")[..3], 4).unwrap();
    let base = base_config(2);
    let run = |row: Row| train_run(&row.run_config(&base), &frames, &|_| {}).unwrap();
    let image_only = run(Row::ImageOnly);
    assert_eq!(image_only.loss_before_injection, None);
    for row in [Row::MultiHeadGate, Row::SingleGate] {
        let t = run(row);
        let (b, a) = (
            t.loss_before_injection.unwrap(),
            t.loss_after_injection.unwrap(),
        );
        assert_eq!(
            b.to_bits(),
            a.to_bits(),
            "{row:?}: zero gates change nothing at injection"
        );
        assert_eq!(
            t.loss_curve[0].to_bits(),
            image_only.loss_curve[0].to_bits(),
            "{row:?}: the image-only half is the image-only run"
        );
        assert!(t.gates[0].iter().flatten().all(|g| *g == 0.0));
        assert!(
            t.gates[1].iter().flatten().any(|g| *g != 0.0),
            "{row:?}: gates open with LiDAR"
        );
    }
    let open = run(Row::NoGate);
    assert_ne!(
        open.loss_before_injection.unwrap(),
        open.loss_after_injection.unwrap(),
        "without a gate the points change the loss at once"
    );
    assert!(open.gates[1].iter().flatten().all(|g| *g == 1.0));
}

#[test]
fn ablation_rows_differ_only_in_what_the_row_names() {
    use saqa::model::GateMode;
    use train::ablation::Row;
    let base = base_config(10);
    let expect = |row: Row| match row {
        Row::ImageOnly => (GateMode::PerHead, None),
        Row::NoGate => (GateMode::Open, Some(5)),
        Row::SingleGate => (GateMode::Single, Some(5)),
        Row::MultiHeadGate => (GateMode::PerHead, Some(5)),
    };
    for row in Row::ALL {
        let rc = row.run_config(&base);
        assert_eq!((rc.gate, rc.lidar_from_epoch), expect(row), "{row:?}");
        // Everything else is the shared configuration.
        let shared = train::ablation::RunConfig {
            gate: base.gate,
            lidar_from_epoch: base.lidar_from_epoch,
            ..rc.clone()
        };
        assert_eq!(shared, base, "{row:?}");
    }
    let names: Vec<&str> = Row::ALL.iter().map(|r| r.name()).collect();
    assert_eq!(
        names,
        ["image_only", "no_gate", "single_gate", "multi_head_gate"]
    );
}

#[test]
fn training_demo_runs_and_reports() {
    // Two epochs on the example data: the report has both runs, their curves
    // and the gates, the first epoch (image only in both runs) is identical,
    // and the grounding evaluator reading the written files agrees with it.
    use train::ablation::{Row, TrainConfig, train};
    let db = common::fixtures_db();
    let tmp = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        seeds: vec![3],
        epochs: 2,
        lr: 1e-3,
        rows: vec![Row::ImageOnly, Row::MultiHeadGate],
        out: tmp.path().to_path_buf(),
    };
    let r = train(
        &db,
        &["synth-0001".into()],
        &["synth-0003".into()],
        &cfg,
        &|_| {},
    )
    .unwrap();
    let (image_only, gated) = (&r.rows[0], &r.rows[1]);
    assert_eq!(
        (image_only.row, gated.row),
        (Row::ImageOnly, Row::MultiHeadGate)
    );
    assert_eq!(image_only.loss_curve.len(), 2);
    assert_eq!(
        image_only.loss_curve[0], gated.loss_curve[0],
        "same seed, same first epoch"
    );
    assert!(
        image_only.loss_curve[1] < image_only.loss_curve[0],
        "{:?}",
        image_only.loss_curve
    );
    assert_eq!(gated.lidar_from_epoch, Some(1));
    assert!(
        image_only
            .gates
            .iter()
            .flatten()
            .flatten()
            .all(|g| *g == 0.0),
        "image-only training never moves the gates"
    );
    assert!(
        gated.gates[1].iter().flatten().any(|g| *g != 0.0),
        "with LiDAR the gates open"
    );
    assert!(image_only.heldout_records > 0);
    let bench = tmp.path().join("heldout_bench.jsonl");
    for row in &r.rows {
        let preds = tmp.path().join(&row.predictions);
        let again = saqa::eval::grounding::evaluate(&preds, Some(&bench)).unwrap();
        assert_eq!(again.miou.to_bits(), row.heldout_miou.to_bits());
        assert_eq!(again.n, row.heldout_records);
    }
    for f in [
        "report.json",
        "image_only-seed3.safetensors",
        "multi_head_gate-seed3.safetensors",
        "image_only-seed3.grounding.jsonl",
    ] {
        assert!(tmp.path().join(f).is_file(), "{f}");
    }
    for f in ["loss.png", "gates.png", "miou_by_range.png"] {
        let img = image::open(tmp.path().join(f)).unwrap().to_rgb8();
        assert_eq!(img.width(), 900, "{f}");
        let colours: std::collections::HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
        assert!(colours.len() > 5, "{f} has lines, bars and text");
    }
}
