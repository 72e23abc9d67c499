//! The trainval-scale preset at a reduced scale: the record counts it
//! promises, byte-identical regeneration, and a world every reader accepts.

use crate::common;

use common::files_under;
use saqa::nuscenes::{KeyframeOptions, NuScenes};
use saqa::openlane::SubsetIndex;
use saqa::splits::{Splits, default_path};
use saqa_synth::trainval::Counts;
use saqa_synth::{Preset, generate};

#[test]
fn reduced_trainval_world_has_the_promised_counts_and_regenerates() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let scale = 0.01;
    let summary = generate(&a, Preset::Trainval { scale }, false, &|_, _| {}).unwrap();
    generate(&b, Preset::Trainval { scale }, false, &|_, _| {}).unwrap();
    assert!(files_under(&a) == files_under(&b), "regeneration differs");

    let c = Counts::TRAINVAL.scaled(scale);
    let db = NuScenes::load(a.join("nuscenes"), "v1.0-trainval").unwrap();
    assert_eq!(
        (
            db.scene.len(),
            db.log.len(),
            db.sample.len(),
            db.instance.len(),
            db.sample_annotation.len(),
            db.sample_data.len(),
            db.ego_pose.len(),
            db.calibrated_sensor.len(),
            db.sensor.len(),
        ),
        (
            c.scenes,
            c.logs,
            c.samples,
            c.instances,
            c.annotations,
            c.sample_data,
            c.sample_data,
            12 * c.scenes,
            12,
        )
    );
    assert_eq!(summary.annotations, c.annotations);
    assert_eq!(db.report.total_dangling_links(), 0);
    // Every instance's track is a prev/next chain of nbr_annotations records.
    for inst in db.instance.records() {
        let mut i = db
            .sample_annotation
            .index_of(inst.first_annotation_token.as_str());
        let mut n = 0;
        while let Some(k) = i {
            n += 1;
            i = db.sample_annotation.get(k).next;
        }
        assert_eq!(n, inst.nbr_annotations);
    }

    // Splits cover every scene once; OpenLane-V2 has lanes for every keyframe.
    let splits = Splits::load(&default_path(&a.join("nuscenes"))).unwrap();
    let (train, val) = (
        splits.scenes("train").unwrap().len(),
        splits.scenes("val").unwrap().len(),
    );
    assert_eq!(train + val, c.scenes);
    assert!(val > 0 && train > val);
    let index = SubsetIndex::load(&a.join("openlane")).unwrap();
    let mut objects = 0;
    for token in db.sample_tokens_sorted() {
        let scene = saqa::source::keyframe_with_lanes(
            &db,
            Some(&index),
            &token,
            KeyframeOptions::default(),
        )
        .unwrap();
        assert_eq!(scene.lanes.len(), 15, "{token}");
        assert_eq!(scene.cameras.len(), 6);
        objects += scene.objects.len();
    }
    assert_eq!(objects, c.annotations);
}

#[test]
fn trainval_counts_are_nuscenes_v1_0_trainval() {
    let c = Counts::TRAINVAL;
    assert_eq!(
        (
            c.scenes,
            c.samples,
            c.annotations,
            c.sample_data,
            c.instances,
            c.logs
        ),
        (850, 34_149, 1_166_187, 2_631_083, 64_386, 68)
    );
}
