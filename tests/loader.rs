//! The on-the-fly loader: item = f(seed, epoch, index), epochs re-draw,
//! ranks partition, prompts drawn in memory, batches.

use crate::common;

use std::collections::BTreeSet;
use std::sync::Arc;

use saqa::generate::PromptGeometry;
use saqa::loader::{Item, LoaderConfig, LoaderError, MAX_IMAGE_SIDE, Partition, SaqaDataset};
use saqa::tasks::{TaskId, Templates};

fn dataset(config: LoaderConfig) -> Arc<SaqaDataset> {
    let (db, index) = common::fixture_world();
    let scenes = vec!["synth-0001".to_string(), "synth-0003".to_string()];
    Arc::new(
        SaqaDataset::new(
            Arc::new(db),
            Some(Arc::new(index)),
            Arc::new(Templates::bundled().unwrap()),
            &scenes,
            config,
        )
        .unwrap(),
    )
}

fn key(i: &Item) -> String {
    format!(
        "{} {} {} {} {:?}",
        i.task,
        i.sample_token,
        i.question,
        i.answer,
        i.images
            .iter()
            .map(|c| c.prompts.clone())
            .collect::<Vec<_>>()
    )
}

#[test]
fn items_are_a_function_of_seed_epoch_index() {
    let cfg = LoaderConfig {
        load_points: false,
        tasks: vec![TaskId::Sp01, TaskId::Sp03, TaskId::Sr03],
        ..LoaderConfig::default()
    };
    let a = dataset(LoaderConfig {
        prefetch: 1,
        ..cfg.clone()
    });
    let b = dataset(LoaderConfig {
        prefetch: 7,
        ..cfg.clone()
    });
    assert_eq!(a.len(), 20 * 3);
    let ea: Vec<String> = a.epoch(3).map(|r| key(&r.unwrap())).collect();
    let eb: Vec<String> = b.epoch(3).map(|r| key(&r.unwrap())).collect();
    assert_eq!(ea, eb, "prefetch depth does not change the items");
    // Random access gives the same items as iteration.
    let mut it = a.epoch(3);
    let first: Vec<Item> = it.by_ref().take(12).map(Result::unwrap).collect();
    for item in &first {
        let again = match a.get(3, item.index).unwrap() {
            saqa::loader::Slot::Item(i) => *i,
            saqa::loader::Slot::Skipped(s) => panic!("slot {} skipped: {s:?}", item.index),
        };
        assert_eq!(key(&again), key(item));
        for (x, y) in again.images.iter().zip(&item.images) {
            assert!(x.rgb == y.rgb, "decoded and drawn identically");
        }
    }
    // A new epoch re-draws and reorders; a new seed too.
    let e4: Vec<String> = a.epoch(4).map(|r| key(&r.unwrap())).collect();
    assert_ne!(ea, e4);
    let c = dataset(LoaderConfig { seed: 1, ..cfg });
    let c3: Vec<String> = c.epoch(3).map(|r| key(&r.unwrap())).collect();
    assert_ne!(ea, c3);
    // Every slot is an item or a counted skip.
    let mut it = a.epoch(3);
    let n = it.by_ref().count();
    assert_eq!(n + it.skipped(), a.len());
}

#[test]
fn ranks_partition_the_epoch() {
    let world = 3;
    let mut all = BTreeSet::new();
    let mut total = 0;
    for rank in 0..world {
        let ds = dataset(LoaderConfig {
            partition: Partition::new(rank, world).unwrap(),
            load_points: false,
            tasks: vec![TaskId::Sp02, TaskId::Sr02],
            ..LoaderConfig::default()
        });
        total += ds.len();
        for item in ds.epoch(0) {
            let item = item.unwrap();
            assert!(
                all.insert((item.sample_token.clone(), item.task)),
                "a slot seen by two ranks"
            );
        }
    }
    assert_eq!(total, 20 * 2);
    assert_eq!(
        all.len(),
        40,
        "together the ranks see every (sample, task) slot"
    );
}

#[test]
fn images_points_and_prompts_in_memory() {
    let ds = dataset(LoaderConfig {
        tasks: vec![TaskId::Sp03, TaskId::Sp04],
        prefetch: 4,
        ..LoaderConfig::default()
    });
    let mut seen = 0;
    for batch in ds.epoch(0).batches(5) {
        let batch = batch.unwrap();
        assert!(batch.len() <= 5);
        for item in batch {
            assert_eq!(item.images.len(), 6);
            let pts = item.points.as_ref().unwrap();
            assert!(pts.len() > 1000);
            let prompted: Vec<_> = item
                .images
                .iter()
                .filter(|c| !c.prompts.is_empty())
                .collect();
            assert_eq!(prompted.len(), 1);
            let cam = prompted[0];
            assert_eq!((cam.rgb.width(), cam.rgb.height()), (1600, 900));
            match &cam.prompts[0] {
                PromptGeometry::Arrow { tip, .. } => {
                    assert_eq!(
                        cam.rgb
                            .get_pixel(tip[0].round() as u32, tip[1].round() as u32)
                            .0,
                        [255, 0, 0]
                    );
                }
                PromptGeometry::Mask { pixels, .. } => {
                    for y in pixels[1]..pixels[3] {
                        for x in pixels[0]..pixels[2] {
                            assert_eq!(cam.rgb.get_pixel(x, y).0, saqa::render::MASK_RGB);
                        }
                    }
                }
            }
            seen += 1;
        }
    }
    assert!(seen > 30, "{seen}");
}

#[test]
fn item_serves_every_index_and_ranks_stay_disjoint() {
    let make = |rank| {
        dataset(LoaderConfig {
            seed: 5,
            partition: Partition::new(rank, 2).unwrap(),
            load_points: false,
            ..LoaderConfig::default()
        })
    };
    let (a, b) = (make(0), make(1));
    let mut skipped = 0;
    let mut ids = [
        std::collections::BTreeSet::new(),
        std::collections::BTreeSet::new(),
    ];
    for (r, ds) in [&a, &b].into_iter().enumerate() {
        for i in 0..ds.len() {
            let item = ds.item(1, i).unwrap();
            if let saqa::loader::Slot::Skipped(_) = ds.get(1, i).unwrap() {
                skipped += 1;
                assert_ne!(item.index, i, "a skipped slot is served by another");
            } else {
                assert_eq!(item.index, i);
            }
            ids[r].insert(item.id);
        }
    }
    assert!(
        skipped > 0,
        "the example data has slots that cannot be made"
    );
    assert!(ids[0].is_disjoint(&ids[1]));
    let made: std::collections::BTreeSet<String> = [&a, &b]
        .into_iter()
        .flat_map(|ds| ds.epoch(1).map(|i| i.unwrap().id).collect::<Vec<_>>())
        .collect();
    let served: std::collections::BTreeSet<String> = ids[0].union(&ids[1]).cloned().collect();
    assert_eq!(
        served, made,
        "the items served are exactly the makeable pairs"
    );
    let err = a.item(1, a.len()).unwrap_err();
    assert!(
        matches!(err, saqa::loader::LoaderError::OutOfRange { .. }),
        "{err}"
    );
}

#[test]
fn render_into_one_buffer_gives_the_same_pixels_as_render() {
    let mut with_prompts = 0;
    for image_size in [None, Some((448, 252))] {
        let ds = dataset(LoaderConfig {
            image_size,
            ..LoaderConfig::default()
        });
        for index in [0, 3, 7, 12, 19] {
            let prepared = ds.prepare(1, index).unwrap();
            let sizes = prepared.image_sizes();
            assert_eq!(sizes.len(), 6);
            assert!(
                sizes
                    .iter()
                    .all(|&s| s == image_size.unwrap_or((1600, 900))),
                "{sizes:?}"
            );
            let mut out = vec![0u8; prepared.image_bytes()];
            let wrong = prepared.clone().render_into(&mut out[1..]);
            assert!(
                matches!(&wrong, Err(saqa::loader::LoaderError::Image { message, .. }) if message.contains("output buffer")),
                "{wrong:?}"
            );
            let into = prepared.clone().render_into(&mut out).unwrap();
            let whole = prepared.render().unwrap();
            assert_eq!(whole.id, into.id);
            assert_eq!(key(&whole), key(&ds.item(1, index).unwrap()));
            assert!(into.images.iter().all(|c| c.rgb.width() == 0));
            let pixels: Vec<u8> = whole
                .images
                .iter()
                .flat_map(|c| c.rgb.as_raw().clone())
                .collect();
            assert!(pixels == out, "{image_size:?} item {index}: pixels differ");
            with_prompts += usize::from(whole.images.iter().any(|c| !c.prompts.is_empty()));
        }
    }
    assert!(with_prompts > 0, "some item had prompts drawn");
}

/// Settings the loader used to clamp quietly (a world of 0 read as 1, a rank
/// past the world given nothing, 0 draws read as 1) are refused, with the
/// same words every front end shows.
#[test]
fn bad_loader_settings_are_refused_not_clamped() {
    let (db, index) = common::fixture_world();
    let (db, index) = (Arc::new(db), Some(Arc::new(index)));
    let templates = Arc::new(Templates::bundled().unwrap());
    let scenes = vec!["synth-0001".to_string()];
    let make = |config: LoaderConfig| match SaqaDataset::new(
        Arc::clone(&db),
        index.clone(),
        Arc::clone(&templates),
        &scenes,
        config,
    ) {
        Err(LoaderError::Config(message)) => message,
        Err(e) => panic!("not a settings error: {e}"),
        Ok(_) => panic!("accepted"),
    };
    let with_partition = |rank, world_size| LoaderConfig {
        partition: Partition { rank, world_size },
        ..LoaderConfig::default()
    };
    assert_eq!(
        make(with_partition(0, 0)),
        "rank 0 of world size 0: need 0 <= rank < world_size"
    );
    assert_eq!(
        make(with_partition(5, 2)),
        "rank 5 of world size 2: need 0 <= rank < world_size"
    );
    assert!(Partition::new(1, 2).is_ok());
    let message = make(LoaderConfig {
        per_sample: 0,
        ..LoaderConfig::default()
    });
    assert!(
        message.starts_with("per_sample 0: expected 1 to 1000"),
        "{message}"
    );
    for size in [
        (0, 252),
        (448, 0),
        (MAX_IMAGE_SIDE + 1, 252),
        (20000, 20000),
    ] {
        let message = make(LoaderConfig {
            image_size: Some(size),
            ..LoaderConfig::default()
        });
        assert!(message.starts_with("image_size ("), "{message}");
    }
    assert!(
        make(LoaderConfig {
            tasks: vec![TaskId::Sp02, TaskId::Sp02],
            ..LoaderConfig::default()
        })
        .contains("SP-02 is listed twice")
    );
    assert!(
        make(LoaderConfig {
            tasks: Vec::new(),
            ..LoaderConfig::default()
        })
        .starts_with("no tasks given")
    );
    assert!(
        make(LoaderConfig {
            prefetch: 0,
            ..LoaderConfig::default()
        })
        .starts_with("prefetch 0")
    );
}

#[test]
fn blind_items_are_the_same_pairs_on_grey_images_without_points() {
    let seeing = dataset(LoaderConfig::default());
    let blind = dataset(LoaderConfig {
        blind: true,
        ..LoaderConfig::default()
    });
    let size = LoaderConfig {
        blind: true,
        image_size: Some((320, 180)),
        ..LoaderConfig::default()
    };
    let small = dataset(size);
    assert_eq!(seeing.len(), blind.len());
    let mut prompted = 0;
    for i in (0..seeing.len()).step_by(7) {
        let (a, b) = (seeing.item(0, i).unwrap(), blind.item(0, i).unwrap());
        assert_eq!(key(&a), key(&b), "item {i}: the same pair and prompts");
        assert!(a.points.as_ref().is_some_and(|p| !p.is_empty()));
        assert_eq!(
            b.points.as_ref().map(Vec::len),
            Some(0),
            "no points, but a point list"
        );
        for (ca, cb) in a.images.iter().zip(&b.images) {
            assert_eq!(ca.rgb.dimensions(), cb.rgb.dimensions());
            let grey = cb
                .rgb
                .pixels()
                .filter(|p| p.0 == saqa::loader::BLIND_GREY)
                .count();
            let all = (cb.rgb.width() * cb.rgb.height()) as usize;
            if cb.prompts.is_empty() {
                assert_eq!(
                    grey, all,
                    "{}: an unprompted camera is all grey",
                    cb.channel
                );
            } else {
                // The prompt is drawn on the grey, as on the camera image
                // (an SP-04 mask may cover most of it).
                assert!(grey < all && grey > 0, "{}: {grey} of {all}", cb.channel);
                prompted += 1;
            }
        }
        let c = small.item(0, i).unwrap();
        assert!(
            c.images
                .iter()
                .all(|cam| cam.rgb.dimensions() == (320, 180))
        );
        // Into one buffer, as the Python loader decodes a batch.
        let p = blind.prepare(0, i).unwrap();
        let mut buf = vec![0u8; p.image_bytes()];
        let _ = p.render_into(&mut buf).unwrap();
        let raw: Vec<u8> = b
            .images
            .iter()
            .flat_map(|c| c.rgb.as_raw().clone())
            .collect();
        assert_eq!(buf, raw, "item {i}: render_into draws what render does");
    }
    assert!(prompted > 0);
}

#[test]
fn per_task_draws_set_an_epochs_mix_and_keep_the_uniform_layout() {
    // Every task alike through per_task is exactly per_sample: same items.
    let uniform = dataset(LoaderConfig {
        per_sample: 2,
        load_points: false,
        ..LoaderConfig::default()
    });
    let same = dataset(LoaderConfig {
        per_task: TaskId::ALL.iter().map(|t| (*t, 2)).collect(),
        load_points: false,
        ..LoaderConfig::default()
    });
    assert_eq!(uniform.total_slots(), same.total_slots());
    for i in (0..uniform.len()).step_by(5) {
        let (a, b) = (uniform.prepare(1, i).unwrap(), same.prepare(1, i).unwrap());
        assert_eq!(a.id(), b.id(), "slot {i}");
    }
    // SP-02 three times a sample: three times its slots.
    let mix = dataset(LoaderConfig {
        per_task: [(TaskId::Sp02, 3)].into_iter().collect(),
        load_points: false,
        ..LoaderConfig::default()
    });
    let samples = mix.samples().len();
    assert_eq!(mix.total_slots(), samples * (TaskId::ALL.len() + 2));
    let ids: Vec<String> = (0..mix.len())
        .map(|i| mix.prepare(0, i).unwrap().id().to_string())
        .collect();
    let distinct: BTreeSet<&String> = ids.iter().collect();
    let sp02 = distinct
        .iter()
        .filter(|id| id.starts_with("SP-02-"))
        .count();
    let sp03 = distinct
        .iter()
        .filter(|id| id.starts_with("SP-03-"))
        .count();
    assert!(sp02 > 2 * sp03, "{sp02} SP-02 items, {sp03} SP-03");
}

#[test]
fn draws_past_a_samples_choices_are_capped_and_counted_not_padded_with_repeats() {
    let ds = dataset(LoaderConfig {
        tasks: vec![TaskId::Sp02, TaskId::Sr02],
        per_task: [(TaskId::Sp02, 1000), (TaskId::Sr02, 1000)]
            .into_iter()
            .collect(),
        load_points: false,
        ..LoaderConfig::default()
    });
    let samples = ds.samples().len();
    assert!(ds.capped_draws() > 0);
    assert_eq!(ds.total_slots() + ds.capped_draws(), samples * 2000);
    // The slots left are the samples' distinct choices: generate's pairs of
    // the same draws (which skips the rest as exhausted), up to the few
    // slots that skip for another reason.
    let tmp = tempfile::tempdir().unwrap();
    let mut c = common::gen_config(
        &["synth-0001", "synth-0003"],
        &tmp.path().join("o"),
        1000,
        0,
    );
    c.tasks = vec![TaskId::Sp02, TaskId::Sr02];
    c.images = false;
    let summary = common::generate_on_fixtures(&c);
    let exhausted: usize = summary
        .per_task
        .values()
        .map(|t| {
            t.skipped
                .get(&saqa::tasks::Skip::Exhausted)
                .copied()
                .unwrap_or(0)
        })
        .sum();
    assert_eq!(ds.capped_draws(), exhausted);
    // Every index is served, each id at most a few times.
    let mut served = std::collections::BTreeMap::<String, usize>::new();
    for i in 0..ds.len() {
        *served
            .entry(ds.prepare(0, i).unwrap().id().to_string())
            .or_default() += 1;
    }
    let most = served.values().max().copied().unwrap_or(0);
    assert!(
        served.len() * 10 >= ds.len() * 9 && most <= 3,
        "{} distinct of {} items, one served {most} times",
        served.len(),
        ds.len()
    );
}

/// Every item of the loader's `epoch` over synth-0001 (its ranks put
/// together), by id.
fn epoch_items(config: &LoaderConfig, world_size: usize, epoch: u64) -> Vec<Item> {
    let (db, index) = common::fixture_world();
    let (db, index) = (Arc::new(db), Arc::new(index));
    let templates = Arc::new(Templates::bundled().unwrap());
    let mut items = Vec::new();
    for rank in 0..world_size {
        let ds = Arc::new(
            SaqaDataset::new(
                db.clone(),
                Some(index.clone()),
                templates.clone(),
                &["synth-0001".to_string()],
                LoaderConfig {
                    partition: Partition { rank, world_size },
                    ..config.clone()
                },
            )
            .unwrap(),
        );
        items.extend(ds.epoch(epoch).map(|r| r.unwrap()));
    }
    items.sort_by(|a, b| a.id.cmp(&b.id));
    items
}

/// `generate --epoch K` with the loader's options: its records and OUT.
fn generate_epoch(
    blind: bool,
    epoch: u64,
    threads: usize,
    out: &std::path::Path,
) -> Vec<saqa::generate::QaRecord> {
    let mut c = common::gen_config(&["synth-0001"], out, 1, 7);
    c.epoch = epoch;
    c.blind = blind;
    common::run_in_pool(threads, &c);
    let mut records = common::read_records(&out.join("qa.jsonl"));
    records.sort_by(|a, b| a.id.cmp(&b.id));
    records
}

/// The loader's items equal generate's records: ids, texts, targets, prompt
/// geometry, and each image's pixels are those generate wrote (its JPEG
/// bytes for a rendered image, the camera file or the shared blank image
/// for one without prompts).
fn assert_items_are_records(
    items: &[Item],
    records: &[saqa::generate::QaRecord],
    out: &std::path::Path,
    what: &str,
) {
    assert_eq!(
        items.iter().map(|i| i.id.as_str()).collect::<Vec<_>>(),
        records.iter().map(|r| r.id.as_str()).collect::<Vec<_>>(),
        "{what}: the same ids"
    );
    let dataroot = common::fixtures().join("nuscenes");
    // The pixels of each shared file (a blind run's blank image) whose JPEG
    // was found to be its bytes: the same pixels are the same JPEG.
    let mut encoded: std::collections::HashMap<&str, &image::RgbImage> = Default::default();
    for (item, record) in items.iter().zip(records) {
        assert_eq!(item.question, record.question, "{what} {}", item.id);
        assert_eq!(item.answer, record.answer, "{what} {}", item.id);
        assert_eq!(
            serde_json::to_value(&item.target).unwrap(),
            serde_json::to_value(&record.target).unwrap(),
            "{what} {}",
            item.id
        );
        assert_eq!(item.images.len(), record.images.len());
        for (camera, image) in item.images.iter().zip(&record.images) {
            assert_eq!(camera.channel, image.camera);
            assert_eq!(
                camera.prompts,
                image.prompts,
                "{what} {} {}",
                item.id,
                image.camera.name()
            );
            if let Some(&rgb) = encoded.get(image.path.as_str()) {
                assert!(
                    camera.rgb == *rgb,
                    "{what} {}: {} is the shared image's pixels",
                    item.id,
                    image.path
                );
                continue;
            }
            let bytes = if image.rendered {
                std::fs::read(out.join(&image.path)).unwrap()
            } else {
                let file = saqa::render::read_camera_image(
                    &dataroot.join(&image.path),
                    camera.rgb.width(),
                    camera.rgb.height(),
                )
                .unwrap();
                assert_eq!(
                    camera.rgb, file,
                    "{what} {}: {} is the camera file",
                    item.id, image.path
                );
                continue;
            };
            assert_eq!(
                saqa::render::encode_jpeg(&camera.rgb, saqa::generate::DEFAULT_JPEG_QUALITY)
                    .unwrap(),
                bytes,
                "{what} {}: {} is the JPEG of the loader's pixels",
                item.id,
                image.path
            );
            if image.prompts.is_empty() {
                encoded.insert(&image.path, &camera.rgb);
            }
        }
    }
}

#[test]
fn generate_epoch_k_writes_exactly_the_loaders_epoch_k_items() {
    let tmp = tempfile::tempdir().unwrap();
    let config = LoaderConfig {
        seed: 7,
        load_points: false,
        ..LoaderConfig::default()
    };
    // Three epochs on blank sensors (no decoding), over 3, 1 and 2 ranks and
    // 1, 2 and 1 threads; the draws differ from epoch to epoch.
    let blind = LoaderConfig {
        blind: true,
        ..config.clone()
    };
    let mut answers = Vec::new();
    for (epoch, world_size) in [(0, 3), (1, 1), (2, 2)] {
        let out = tmp.path().join(format!("blind{epoch}"));
        let records = generate_epoch(true, epoch, 1 + epoch as usize % 2, &out);
        let items = epoch_items(&blind, world_size, epoch);
        assert_items_are_records(
            &items,
            &records,
            &out,
            &format!("epoch {epoch}, {world_size} ranks"),
        );
        answers.push(records.iter().map(|r| r.answer.clone()).collect::<Vec<_>>());
    }
    assert!(
        answers[0] != answers[1] && answers[1] != answers[2],
        "epochs re-draw"
    );
    // The camera images themselves, in one epoch.
    let out = tmp.path().join("images");
    let records = generate_epoch(false, 2, 2, &out);
    assert_items_are_records(
        &epoch_items(&config, 2, 2),
        &records,
        &out,
        "epoch 2, camera images",
    );
}

#[test]
fn plain_generate_is_the_loaders_epoch_zero() {
    let tmp = tempfile::tempdir().unwrap();
    let plain = tmp.path().join("plain");
    let epoch0 = tmp.path().join("epoch0");
    let mut c = common::gen_config(&["synth-0001"], &plain, 1, 7);
    c.images = false;
    common::generate_on_fixtures(&c);
    c.out = epoch0.clone();
    c.epoch = 0;
    common::generate_on_fixtures(&c);
    assert_eq!(
        std::fs::read(plain.join("qa.jsonl")).unwrap(),
        std::fs::read(epoch0.join("qa.jsonl")).unwrap()
    );
    assert_eq!(saqa::seed::epoch_draw_seed(7, 0), 7);
    assert_ne!(saqa::seed::epoch_draw_seed(7, 1), 7);
}
