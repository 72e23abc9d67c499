//! Prompts drawn into real and example camera images: arrows land on their
//! targets and stay inside the image; masks fill their box and nothing else.

use crate::common;

use image::RgbImage;
use rand::SeedableRng;
use saqa::geometry::Rect;
use saqa::nuscenes::{KeyframeOptions, NuScenes};
use saqa::render::{MASK_RGB, draw_arrow, fill_box, layout_arrow, pixel_rect};
use saqa::scene::Keyframe;
use saqa::tasks::{TaskConfig, candidates};

fn scenes() -> Vec<Keyframe> {
    let mut out = Vec::new();
    let (db, _) = common::fixture_world();
    for t in db.sample_tokens_sorted().iter().step_by(3) {
        out.push(db.build_keyframe(t, KeyframeOptions::default()).unwrap());
    }
    if let Some(data) = common::shared_data("render (real sample part)") {
        let db = NuScenes::load(data.join("nuscenes-sample"), "v1.0-mini").unwrap();
        out.push(
            db.build_keyframe(
                "ca9a282c9e77460f8360f564131a8af5",
                KeyframeOptions::default(),
            )
            .unwrap(),
        );
    }
    out
}

fn inside(r: &Rect, p: [f64; 2]) -> bool {
    p[0] >= r.x1 && p[0] <= r.x2 && p[1] >= r.y1 && p[1] <= r.y2
}

#[test]
fn arrows_point_into_their_boxes_from_outside() {
    let mut drawn = 0;
    for scene in scenes() {
        for (i, c) in candidates(&scene, &TaskConfig::default())
            .into_iter()
            .enumerate()
        {
            let (camera, rect) = (c.camera, c.box_2d);
            let view = scene.camera(camera).unwrap();
            let source = image::open(&view.image_path).unwrap().to_rgb8();
            let mut rng = rand_pcg::Pcg64::seed_from_u64(i as u64);
            let Some(arrow) = layout_arrow(&rect, source.width(), source.height(), &mut rng) else {
                // Only boxes that fill most of the image may have no room for an arrow.
                assert!(
                    rect.width() > 0.6 * 1600.0 || rect.height() > 0.6 * 900.0,
                    "{rect:?}"
                );
                continue;
            };
            let mut img = source.clone();
            draw_arrow(&mut img, &arrow);
            // The tip pixel is inside the target's 2D box and red.
            let tip = arrow.tip;
            assert!(inside(&rect, tip));
            assert_eq!(
                img.get_pixel(tip[0].round() as u32, tip[1].round() as u32)
                    .0,
                [255, 0, 0]
            );
            // The tail is outside the box; the whole arrow inside the image.
            assert!(!inside(&rect, arrow.tail), "{rect:?} {arrow:?}");
            for v in arrow.vertices() {
                assert!(
                    v[0] >= 0.0 && v[0] <= 1599.0 && v[1] >= 0.0 && v[1] <= 899.0,
                    "{v:?}"
                );
            }
            // Only arrow-red pixels changed, and a solid arrow's worth of them.
            let mut changed = 0;
            for (a, b) in source.pixels().zip(img.pixels()) {
                if a != b {
                    assert_eq!(b.0, [255, 0, 0]);
                    changed += 1;
                }
            }
            assert!(changed > 800, "{changed} pixels");
            drawn += 1;
        }
    }
    assert!(drawn > 100, "{drawn}");
}

#[test]
fn masks_fill_their_box_and_nothing_else() {
    let scene = &scenes()[0];
    for c in candidates(scene, &TaskConfig::default()) {
        let (camera, rect) = (c.camera, c.box_2d);
        let source = image::open(&scene.camera(camera).unwrap().image_path)
            .unwrap()
            .to_rgb8();
        let mut img: RgbImage = source.clone();
        let p = fill_box(&mut img, &rect, MASK_RGB);
        assert_eq!(p, pixel_rect(&rect, 1600, 900));
        assert!(
            p.x0 as f64 <= rect.x1
                && p.x1 as f64 >= rect.x2
                && p.y0 as f64 <= rect.y1
                && p.y1 as f64 >= rect.y2
        );
        for (x, y, px) in img.enumerate_pixels() {
            let in_box = x >= p.x0 && x < p.x1 && y >= p.y0 && y < p.y1;
            if in_box {
                assert_eq!(px.0, MASK_RGB);
            } else {
                assert_eq!(px, source.get_pixel(x, y));
            }
        }
    }
}

#[test]
fn rendered_files_show_their_prompts() {
    // Through `generate`: the JPEGs on disk carry the arrow at its recorded tip, and the mask's grey.
    let tmp = tempfile::tempdir().unwrap();
    let (db, index) = common::fixture_world();
    let mut config = common::gen_config(&["synth-0001"], tmp.path(), 2, 5);
    config.tasks = vec![
        saqa::tasks::TaskId::Sp03,
        saqa::tasks::TaskId::Sp04,
        saqa::tasks::TaskId::Sr03,
    ];
    saqa::generate::generate(
        &db,
        Some(&index),
        &saqa::tasks::Templates::bundled().unwrap(),
        &config,
        &|_, _| {},
    )
    .unwrap();
    let records = common::read_records(&tmp.path().join("qa.jsonl"));
    assert!(records.len() > 40);
    for r in &records {
        let rendered: Vec<_> = r.images.iter().filter(|i| i.rendered).collect();
        assert!(!rendered.is_empty() && rendered.len() <= 2);
        for img in rendered {
            let decoded = image::open(tmp.path().join(&img.path)).unwrap().to_rgb8();
            for p in &img.prompts {
                match p {
                    saqa::generate::PromptGeometry::Arrow { tip, tail } => {
                        // A few pixels back from the tip, inside the head: strongly red even after JPEG.
                        let (dx, dy) = (tail[0] - tip[0], tail[1] - tip[1]);
                        let n = dx.hypot(dy);
                        let q = [tip[0] + dx / n * 12.0, tip[1] + dy / n * 12.0];
                        let px = decoded
                            .get_pixel(q[0].round() as u32, q[1].round() as u32)
                            .0;
                        assert!(px[0] > 180 && px[1] < 90 && px[2] < 90, "{}: {px:?}", r.id);
                    }
                    saqa::generate::PromptGeometry::Mask { pixels, .. } => {
                        let (cx, cy) = ((pixels[0] + pixels[2]) / 2, (pixels[1] + pixels[3]) / 2);
                        let px = decoded.get_pixel(cx, cy).0;
                        assert!(
                            px.iter().all(|v| (*v as i32 - 127).abs() <= 6),
                            "{}: {px:?}",
                            r.id
                        );
                    }
                }
            }
        }
    }
}
