//! Lyft Level 5 in the nuScenes schema: generation on a Lyft-layout dataroot
//! (images under `images/`, not `samples/`) writes paths relative to the
//! dataroot or to OUT, never the machine's absolute paths.

use crate::common;

use std::path::Path;

use common::{gen_config, read_records, shared_data};
use saqa::generate::generate;
use saqa::nuscenes::NuScenes;
use saqa::tasks::Templates;

/// A dataroot made of the real Lyft tables and grey camera images of the
/// sizes `sample_data` gives.
fn lyft_world(tables: &Path, root: &Path) {
    let version = root.join("v1.01-train");
    std::fs::create_dir_all(&version).unwrap();
    for e in std::fs::read_dir(tables).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, version.join(p.file_name().unwrap())).unwrap();
    }
    // The excerpt holds one sample of a 126-sample scene: point the scene at it.
    let sample = common::read_json(&version.join("sample.json"))[0]["token"].clone();
    let mut scene = common::read_json(&version.join("scene.json"));
    scene[0]["first_sample_token"] = sample.clone();
    scene[0]["last_sample_token"] = sample;
    scene[0]["nbr_samples"] = 1.into();
    std::fs::write(version.join("scene.json"), scene.to_string()).unwrap();
    let sample_data = common::read_json(&version.join("sample_data.json"));
    for sd in sample_data.as_array().unwrap() {
        if sd["fileformat"] != "jpeg" {
            continue;
        }
        let (w, h) = (
            sd["width"].as_u64().unwrap() as u32,
            sd["height"].as_u64().unwrap() as u32,
        );
        let path = root.join(sd["filename"].as_str().unwrap());
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        image::RgbImage::from_pixel(w, h, image::Rgb([90, 100, 110]))
            .save(&path)
            .unwrap();
    }
}

#[test]
fn lyft_image_paths_are_relative_to_the_dataroot_or_out() {
    let Some(data) = shared_data("lyft_image_paths_are_relative_to_the_dataroot_or_out") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("lyft");
    lyft_world(&data.join("lyft-sample/v1.01-train"), &root);
    let db = NuScenes::load(&root, "v1.01-train").unwrap();
    let scenes: Vec<String> = db.scene.records().iter().map(|s| s.name.clone()).collect();
    let names: Vec<&str> = scenes.iter().map(String::as_str).collect();
    let out = tmp.path().join("out");
    let config = gen_config(&names, &out, 2, 0);
    let templates = Templates::bundled().unwrap();
    let summary = generate(&db, None, &templates, &config, &|_, _| {}).unwrap();
    assert!(summary.records > 0, "{summary:?}");
    let records = read_records(&out.join("qa.jsonl"));
    let mut rendered = 0;
    for r in &records {
        assert!(!r.images.is_empty());
        for i in &r.images {
            assert!(!Path::new(&i.path).is_absolute(), "{}: {}", r.id, i.path);
            if i.rendered {
                rendered += 1;
                assert!(out.join(&i.path).is_file(), "{}: {}", r.id, i.path);
            } else {
                assert!(
                    i.path.starts_with("images/host-"),
                    "{}: {} is not the table's filename",
                    r.id,
                    i.path
                );
                assert!(root.join(&i.path).is_file(), "{}: {}", r.id, i.path);
            }
        }
    }
    assert!(rendered > 0, "some prompt is drawn");
}
