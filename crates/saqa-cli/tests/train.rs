//! The training demo, `saqa train` (`crates/saqa-cli/src/train/`): one step
//! lowers the loss, the zero gate's bitwise identity at injection, the
//! ablation rows' configs, and a short run whose report the grounding
//! evaluator reproduces from the files it wrote.
#![cfg(feature = "model")]

#[path = "../../../tests/common/mod.rs"]
mod common;

use saqa::model::GateMode;
use saqa::model::grounding::Fusion;
use saqa_cli::train;
use saqa_cli::train::inputs::PromptImage;

/// A demo world of one train and one val scene, written once for these tests.
fn demo_world() -> &'static saqa::nuscenes::NuScenes {
    static WORLD: std::sync::OnceLock<saqa::nuscenes::NuScenes> = std::sync::OnceLock::new();
    WORLD.get_or_init(|| {
        let out = common::process_dir().join("demo-world");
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
        saqa::nuscenes::NuScenes::load(out.join("nuscenes"), "v1.0-mini").unwrap()
    })
}

/// Training batches of the first `n` frames of the demo world's train
/// scene, plain prompts, through an untrained encoder.
fn plain_frames(n: usize) -> Vec<train::inputs::FrameBatch> {
    let db = demo_world();
    train::ablation::training_frames(
        db,
        &common::samples_of(db, "demo-0001")[..n],
        &train::encoder::untrained(0).unwrap(),
        4,
        PromptImage::Plain,
    )
    .unwrap()
}

fn base_config(epochs: usize) -> train::ablation::RunConfig {
    train::ablation::RunConfig {
        seed: 5,
        epochs,
        lr: 1e-3,
        gate_lr_scale: 1.0,
        qformer: saqa::model::grounding::config(),
        fusion: Fusion::Gated(GateMode::PerHead),
        lidar_from_epoch: None,
    }
}

#[test]
fn one_training_step_on_the_demo_world_decreases_the_loss() {
    use train::inputs::loss;
    let frames = plain_frames(2);
    assert!(frames[0].len() >= 3, "a demo frame has several prompts");
    let (_vm, net, mut opt) = train::ablation::model(&base_config(1)).unwrap();
    let before = loss(&net, &frames[0], false).unwrap().answer;
    opt.backward_step(&before, true).unwrap();
    let after = loss(&net, &frames[0], false).unwrap().answer;
    let (b, a) = (
        before.to_scalar::<f32>().unwrap(),
        after.to_scalar::<f32>().unwrap(),
    );
    assert!(a < b, "loss {b} -> {a}");
}

#[test]
fn the_pointers_gate_learns_from_its_soft_miss_alone() {
    use train::inputs::loss;
    let frames = plain_frames(1);
    let rc = train::ablation::Row::MultiHeadGate.run_config(&base_config(2));
    let (vm, net, _) = train::ablation::model(&rc).unwrap();
    let vars: Vec<(String, candle_core::Var)> = vm
        .data()
        .lock()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let reached = |t: &candle_core::Tensor| -> Vec<String> {
        let grads = t.backward().unwrap();
        let mut names: Vec<String> = vars
            .iter()
            .filter(|(_, v)| grads.get(v.as_tensor()).is_some())
            .map(|(k, _)| k.clone())
            .collect();
        names.sort();
        names
    };
    let parts = loss(&net, &frames[0], true).unwrap();
    let gate = parts
        .gate
        .as_ref()
        .expect("a gated row with points has a gate loss");
    assert_eq!(reached(gate), ["pointer.gate"]);
    let heads = parts.heads.as_ref().expect("and the heads' own loss");
    assert!(!reached(heads).contains(&"pointer.gate".to_string()));
    // A soft miss rate is a share: in [0, 1).
    let miss = gate.to_scalar::<f32>().unwrap();
    assert!((0.0..1.0).contains(&miss), "soft miss {miss}");
    // Without points, or without a gate, nothing is blended.
    assert!(loss(&net, &frames[0], false).unwrap().gate.is_none());
    let open = train::ablation::Row::NoGate.run_config(&base_config(2));
    let (_, net, _) = train::ablation::model(&open).unwrap();
    let parts = loss(&net, &frames[0], true).unwrap();
    assert!(parts.gate.is_none() && parts.heads.is_none());
}

#[test]
fn at_injection_the_gated_loss_equals_the_image_only_loss_bitwise() {
    use train::ablation::{Row, train_run};
    let frames = plain_frames(3);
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
    // Two Q-Formers: the image half is the image-only run, and the points'
    // Q-Former's tokens change the loss at once (nothing gates them).
    let two = run(Row::TwoQFormers);
    assert_eq!(
        two.loss_curve[0].to_bits(),
        image_only.loss_curve[0].to_bits(),
        "two Q-Formers: the image-only half is the image-only run"
    );
    assert_ne!(two.loss_before_injection, two.loss_after_injection);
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
    use train::ablation::Row;
    let base = base_config(10);
    let expect = |row: Row| match row {
        Row::ImageOnly => (Fusion::Gated(GateMode::PerHead), None),
        Row::NoGate => (Fusion::Gated(GateMode::Open), Some(5)),
        Row::SingleGate => (Fusion::Gated(GateMode::Single), Some(5)),
        Row::MultiHeadGate => (Fusion::Gated(GateMode::PerHead), Some(5)),
        Row::TwoQFormers => (Fusion::TwoQFormers, Some(5)),
    };
    for row in Row::ALL {
        let rc = row.run_config(&base);
        assert_eq!((rc.fusion, rc.lidar_from_epoch), expect(row), "{row:?}");
        // Everything else is the shared configuration.
        let shared = train::ablation::RunConfig {
            fusion: base.fusion,
            lidar_from_epoch: base.lidar_from_epoch,
            ..rc.clone()
        };
        assert_eq!(shared, base, "{row:?}");
    }
    let names: Vec<&str> = Row::ALL.iter().map(|r| r.name()).collect();
    assert_eq!(
        names,
        [
            "image_only",
            "no_gate",
            "single_gate",
            "multi_head_gate",
            "two_qformers"
        ]
    );
}

#[test]
fn a_rows_name_in_report_json_is_its_file_name() {
    use train::ablation::Row;
    for row in Row::ALL {
        let json = serde_json::to_string(&row).unwrap();
        assert_eq!(json, format!("\"{}\"", row.name()), "{row:?}");
        assert_eq!(serde_json::from_str::<Row>(&json).unwrap(), row);
    }
}

#[test]
fn masked_prompts_are_the_plain_prompts_of_the_image_with_the_box_filled() {
    // The masked view computes only the prompt's window of the filled image;
    // it must equal the plain view of that image with the box filled grey as
    // SP-04 fills it, and differ from the unmasked image only in what the
    // image path reads (the points are the same).
    use train::inputs::{Prompt, frame_batch};
    let db = demo_world();
    let token = &common::samples_of(db, "demo-0001")[0];
    let scene = db
        .build_keyframe(token, saqa::nuscenes::KeyframeOptions { load_points: true })
        .unwrap();
    let images: Vec<image::RgbImage> = scene
        .cameras
        .iter()
        .map(|c| {
            saqa::render::read_camera_image(&c.image_path, c.pinhole.width_px, c.pinhole.height_px)
                .unwrap()
        })
        .collect();
    let prompts: Vec<Prompt> = saqa::tasks::candidates(&scene, &saqa::tasks::TaskConfig::default())
        .iter()
        .map(|c| Prompt {
            camera: scene
                .cameras
                .iter()
                .position(|v| v.channel == c.camera)
                .unwrap(),
            box_2d: c.box_2d.to_array(),
        })
        .collect();
    assert!(prompts.len() >= 3, "a demo frame has several prompts");
    let bev = train::encoder::bev_map(&train::encoder::untrained(0).unwrap(), &scene).unwrap();
    let batch = |images: &[image::RgbImage], prompts: Vec<Prompt>, view| {
        frame_batch(&scene, images, &bev, prompts, Vec::new(), 4, view).unwrap()
    };
    let rows = |t: &candle_core::Tensor, i: usize| common::bits(&t.get(i).unwrap());
    let masked = batch(&images, prompts.clone(), PromptImage::Masked);
    let plain = batch(&images, prompts.clone(), PromptImage::Plain);
    for (i, p) in prompts.iter().enumerate() {
        let mut filled = images.clone();
        let [x1, y1, x2, y2] = p.box_2d;
        saqa::render::fill_box(
            &mut filled[p.camera],
            &saqa::geometry::Rect { x1, y1, x2, y2 },
            saqa::render::MASK_RGB,
        );
        let one = batch(&filled, vec![p.clone()], PromptImage::Plain);
        for (k, (a, b)) in masked.tensors().iter().zip(one.tensors()).enumerate() {
            assert_eq!(rows(a, i), rows(b, 0), "prompt {i}, tensor {k}");
        }
        let (m, u) = (masked.tensors(), plain.tensors());
        assert_ne!(
            rows(m[0], i),
            rows(u[0], i),
            "prompt {i}: the window changes"
        );
        assert_ne!(
            rows(m[2], i),
            rows(u[2], i),
            "prompt {i}: the colour inside changes"
        );
        for k in [1, 3, 4, 5, 6] {
            assert_eq!(
                rows(m[k], i),
                rows(u[k], i),
                "prompt {i}: tensor {k} is kept"
            );
        }
    }
}

#[test]
fn summary_and_target_follow_the_runs() {
    use train::ablation::{Row, RowReport, summarise, target};
    let run = |row: Row, seed: u64, miou: f64| RowReport {
        row,
        seed,
        heldout_miou: miou,
        heldout_ranges: Default::default(),
        class_accuracy: 0.5,
        heldout_records: 10,
        final_train_loss: 1.0,
        loss_curve: vec![1.0],
        loss_before_injection: None,
        loss_after_injection: None,
        lidar_from_epoch: None,
        gates: Vec::new(),
        pointer_gate: Vec::new(),
        seconds: 1.0,
        predictions: String::new(),
    };
    let rows = vec![
        run(Row::ImageOnly, 0, 0.10),
        run(Row::MultiHeadGate, 0, 0.20),
        run(Row::NoGate, 0, 0.15),
        run(Row::ImageOnly, 1, 0.14),
        run(Row::MultiHeadGate, 1, 0.22),
        run(Row::NoGate, 1, 0.21),
    ];
    let s = summarise(&rows);
    let names: Vec<Row> = s.iter().map(|r| r.row).collect();
    assert_eq!(names, [Row::ImageOnly, Row::NoGate, Row::MultiHeadGate]);
    assert!((s[0].miou_mean - 0.12).abs() < 1e-12);
    assert!((s[0].miou_spread - 0.04).abs() < 1e-12);
    // Sample standard deviation of 0.10 and 0.14.
    assert!((s[0].miou_std - 0.02 * 2f64.sqrt()).abs() < 1e-12);
    assert_eq!(s[0].seeds, [0, 1]);
    let t = target(&s).unwrap();
    assert!((t.ratio_to_image_only - 0.21 / 0.12).abs() < 1e-12);
    // 0.21 - 0.12 = 0.09 > 0.04 (image only's spread); 0.21 - 0.18 = 0.03 < 0.06 (no gate's).
    assert!(t.margins[0].beaten);
    assert!(!t.margins[1].beaten, "{:?}", t.margins[1]);
    assert!(!t.met);
    assert!(target(&s[..2]).is_none(), "no multi-head row, no target");
    let one_seed = summarise(&rows[..3]);
    assert!(
        target(&one_seed).is_none(),
        "one seed has no spread to beat"
    );
}

#[test]
fn training_demo_runs_and_reports() {
    // Two epochs on the example data: the report has both runs, their curves
    // and the gates, the first epoch (image only in both runs) is identical,
    // and the grounding evaluator reading the written files agrees with it.
    use train::ablation::{Row, TrainConfig};
    let db = common::fixtures_db();
    let tmp = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        seeds: vec![3],
        epochs: 2,
        lr: 1e-3,
        gate_lr_scale: 1.0,
        rows: vec![Row::ImageOnly, Row::MultiHeadGate],
        prompt_image: PromptImage::Plain,
        out: tmp.path().to_path_buf(),
        encoder: train::encoder::EncoderConfig {
            epochs: 1,
            lr: 2e-3,
            seed: 0,
        },
    };
    let r = train::train_and_plot(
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

#[test]
fn detection_ap_is_nuscenes_calc_ap() {
    // Two boxes; three detections by score: a hit, a miss 70 m away, a hit.
    // nuscenes-devkit's accumulate + calc_ap (numpy) give 0.7376543209876544.
    let gts = [(0, 0.0, 0.0), (0, 10.0, 0.0)];
    let dets = [
        (0.9, 0, 0.5, 0.0),
        (0.8, 0, 50.0, 50.0),
        (0.7, 0, 10.2, 0.0),
    ];
    let ap = train::encoder::average_precision(&dets, &gts);
    assert!((ap - 0.7376543209876544).abs() < 1e-12, "{ap}");
    // A detection of another frame, or 2 m away or more, is no hit.
    assert_eq!(
        train::encoder::average_precision(&[(0.9, 1, 0.0, 0.0)], &gts[..1]),
        0.0
    );
    assert_eq!(
        train::encoder::average_precision(&[(0.9, 0, 2.0, 0.0)], &gts[..1]),
        0.0
    );
    let hit = train::encoder::average_precision(&[(0.9, 0, 1.9, 0.0)], &gts[..1]);
    assert!((hit - 1.0).abs() < 1e-12, "{hit}");
    assert_eq!(train::encoder::average_precision(&[], &gts), 0.0);
}

#[test]
fn the_pretrained_encoder_finds_the_boxes_of_its_frames() {
    // A short pretraining on three frames: the heatmap peaks at every
    // well-seen box (20 LiDAR points or more): the feature cell holding its
    // centre (whose middle is within 1.13 m of it) scores its class at least
    // 0.3, highest of all classes there and of all its 8 neighbours' classes
    // (an untrained encoder scores 0.1 everywhere).
    use saqa::model::lidar::{BEV_CELLS, feature_cell};
    use train::encoder::{EncoderConfig, bev_map, keyframes, pretrain};
    let db = demo_world();
    let frames = keyframes(db, &common::samples_of(db, "demo-0001")[..3]).unwrap();
    let cfg = EncoderConfig {
        epochs: 40,
        lr: 3e-3,
        seed: 0,
    };
    let (_vm, enc, curve) = pretrain(&frames, &cfg, &|_| {}).unwrap();
    assert!(curve[curve.len() - 1] < curve[0] / 2.0, "{curve:?}");
    let (mut seen, mut found) = (0, 0);
    let n = BEV_CELLS;
    for scene in &frames {
        let map = bev_map(&enc, scene).unwrap();
        for o in &scene.objects {
            let Some(k) = saqa::scene::DetectionClass::ALL
                .iter()
                .position(|c| Some(*c) == o.class)
            else {
                continue;
            };
            let c = o.box_in_ego.center;
            let Some((r, col)) = feature_cell(c.x, c.y) else {
                continue;
            };
            if o.num_lidar_pts.is_some_and(|p| p < 20) {
                continue;
            }
            seen += 1;
            let (score, class) = map.best_class(r * n + col);
            let peak = (r.saturating_sub(1)..(r + 2).min(n)).all(|rr| {
                (col.saturating_sub(1)..(col + 2).min(n))
                    .all(|cc| map.best_class(rr * n + cc).0 <= score)
            });
            found += usize::from(class == k && score >= 0.3 && peak);
        }
    }
    assert!(seen >= 4, "{seen} well-seen boxes");
    assert_eq!(
        found, seen,
        "boxes whose cell is a heatmap peak of their class"
    );
    let untrained = train::encoder::untrained(0).unwrap();
    assert!(
        bev_map(&untrained, &frames[0])
            .unwrap()
            .heat
            .iter()
            .all(|h| *h < 0.3)
    );
}

#[test]
fn the_encoders_cache_key_follows_the_sweeps_and_boxes_not_only_the_sample_names() {
    use train::encoder::frames_digest;
    let db = demo_world();
    let samples = &common::samples_of(db, "demo-0001")[..3];
    let digest = frames_digest(db, samples).unwrap();
    // The same world elsewhere: the same digest.
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("nuscenes");
    common::copy_tree(&db.dataroot, &copy);
    let moved = saqa::nuscenes::NuScenes::load(&copy, "v1.0-mini").unwrap();
    assert_eq!(frames_digest(&moved, samples).unwrap(), digest);
    // One sweep's bytes changed under the same sample token: another digest.
    let sweep = moved
        .build_keyframe(
            &samples[1],
            saqa::nuscenes::KeyframeOptions { load_points: false },
        )
        .unwrap()
        .lidar
        .path;
    let mut bytes = std::fs::read(&sweep).unwrap();
    bytes[0] ^= 1;
    std::fs::write(&sweep, bytes).unwrap();
    assert_ne!(frames_digest(&moved, samples).unwrap(), digest);
    // A box of another size, the sweeps as they were: another digest too.
    common::copy_tree(&db.dataroot, &copy);
    let table = copy.join("v1.0-mini/sample_annotation.json");
    let mut rows: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(&table).unwrap()).unwrap();
    let first = samples[0].as_str();
    let row = rows
        .iter_mut()
        .find(|r| r["sample_token"] == first)
        .unwrap();
    row["size"][0] = serde_json::json!(row["size"][0].as_f64().unwrap() + 0.5);
    std::fs::write(&table, serde_json::to_vec(&rows).unwrap()).unwrap();
    let edited = saqa::nuscenes::NuScenes::load(&copy, "v1.0-mini").unwrap();
    assert_eq!(
        frames_digest(&edited, &samples[1..]).unwrap(),
        frames_digest(db, &samples[1..]).unwrap()
    );
    assert_ne!(frames_digest(&edited, samples).unwrap(), digest);
}
