//! `saqa gallery`: the page's structure, its pictures, and the prompts drawn
//! for a text-only run. (`scripts/check-gallery` opens it in Chromium.)

use crate::common;

use saqa::tasks::TaskId;

fn run(out: &std::path::Path, images: bool) -> Vec<saqa::generate::QaRecord> {
    let mut config = common::gen_config(&["synth-0001", "synth-0002"], out, 1, 0);
    config.images = images;
    common::generate_on_fixtures(&config);
    common::read_records(&out.join("qa.jsonl"))
}

#[test]
fn gallery_shows_per_task_pairs_with_their_pictures_and_escaped_text() {
    let tmp = tempfile::tempdir().unwrap();
    let records = run(&tmp.path().join("run"), false);
    let (db, index) = common::fixture_world();
    let qa = tmp.path().join("run/qa.jsonl");
    let out = tmp.path().join("gallery");
    let s = saqa::gallery::gallery(&qa, &db, Some(&index), &out, 3, 7, false).unwrap();
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    for task in TaskId::ALL {
        let n = records.iter().filter(|r| r.task == task).count();
        assert_eq!(
            s.per_task.get(&task).copied().unwrap_or(0),
            n.min(3),
            "{task}"
        );
    }
    assert_eq!(html.matches("<article class=\"pair\"").count(), s.pairs);
    assert_eq!(s.pictures, 7 * s.pairs);
    let srcs: Vec<&str> = html
        .split("src=\"")
        .skip(1)
        .map(|t| t.split('"').next().unwrap())
        .collect();
    assert_eq!(srcs.len(), s.pictures);
    for src in &srcs {
        assert!(out.join(src).is_file(), "{src}");
    }
    // SP-02 questions name a box as <CAM, ...>: escaped, never markup.
    assert!(html.contains("&lt;CAM_"), "escaped box prompts");
    assert!(!html.contains("<CAM_"));
    // The same seed chooses the same pairs; the page is byte-identical.
    let again = tmp.path().join("again");
    saqa::gallery::gallery(&qa, &db, Some(&index), &again, 3, 7, false).unwrap();
    assert_eq!(
        html,
        std::fs::read_to_string(again.join("index.html")).unwrap()
    );
    // A text-only run: the prompts are drawn into the thumbnails here (the
    // arrow of an SP-03 pair is red in its camera's picture).
    let sp03 = records
        .iter()
        .find(|r| r.task == TaskId::Sp03 && html.contains(&r.id))
        .unwrap();
    let cam = sp03.images.iter().find(|i| !i.prompts.is_empty()).unwrap();
    let stem = stem_of(&html, &sp03.id);
    let thumb = image::open(out.join(format!("img/{stem}_{}.jpg", cam.camera)))
        .unwrap()
        .to_rgb8();
    let red = thumb
        .pixels()
        .filter(|p| p.0[0] > 180 && p.0[1] < 70 && p.0[2] < 70)
        .count();
    assert!(red > 5, "{} {}: {red} arrow pixels", sp03.id, cam.camera);
}

#[test]
fn a_bad_record_leaves_the_previous_gallery_as_it_was() {
    let tmp = tempfile::tempdir().unwrap();
    run(&tmp.path().join("run"), true);
    let (db, index) = common::fixture_world();
    let qa = tmp.path().join("run/qa.jsonl");
    let out = tmp.path().join("gallery");
    saqa::gallery::gallery(&qa, &db, Some(&index), &out, 2, 0, false).unwrap();
    let before = common::files_under(&out);
    let text = std::fs::read_to_string(&qa).unwrap();
    let bad = tmp.path().join("run/bad.jsonl");
    std::fs::write(
        &bad,
        text.replacen("\"path\":\"samples/", "\"path\":\"/etc/", 1),
    )
    .unwrap();
    let e = saqa::gallery::gallery(&bad, &db, Some(&index), &out, 1000, 0, false).unwrap_err();
    assert!(e.to_string().contains("/etc/"), "{e}");
    assert_eq!(common::files_under(&out), before);
}

/// The picture-name stem of the pair shown for `id` (the first one).
fn stem_of(html: &str, id: &str) -> String {
    let at = html
        .find(&format!("data-id=\"{}\"", saqa::gallery::escape(id)))
        .unwrap_or_else(|| panic!("{id} is not shown"));
    let src = &html[at..][html[at..].find("src=\"img/").unwrap() + 9..];
    src[..src.find('_').unwrap()].to_string()
}

#[test]
fn record_ids_never_name_files_so_the_gallery_writes_only_inside_out() {
    let tmp = tempfile::tempdir().unwrap();
    run(&tmp.path().join("run"), true);
    let (db, index) = common::fixture_world();
    let qa = tmp.path().join("run/qa.jsonl");
    let mut records = common::read_records(&qa);
    records.retain(|r| r.task == TaskId::Sp02);
    records.truncate(5);
    assert_eq!(records.len(), 5);
    let victim = tmp.path().join("victim_CAM_FRONT.jpg");
    std::fs::write(&victim, b"keep me").unwrap();
    let ids = [
        "../../victim".to_string(),
        format!("{}/victim", tmp.path().display()),
        "a#b?c%d e".to_string(),
        "same".to_string(),
        "same".to_string(),
    ];
    let lines: Vec<String> = records
        .iter_mut()
        .zip(&ids)
        .map(|(r, id)| {
            r.id = id.clone();
            serde_json::to_string(r).unwrap()
        })
        .collect();
    let bad = tmp.path().join("run/ids.jsonl");
    common::write_lines(&bad, &lines);
    let out = tmp.path().join("deep/gallery");
    let s = saqa::gallery::gallery(&bad, &db, Some(&index), &out, 10, 0, false).unwrap();
    assert_eq!((s.pairs, s.pictures), (5, 35));
    assert_eq!(std::fs::read(&victim).unwrap(), b"keep me");
    let outside: Vec<_> = common::files_under(tmp.path())
        .into_keys()
        .filter(|f| !f.starts_with("deep/gallery") && !f.starts_with("run"))
        .collect();
    assert_eq!(
        outside,
        vec![std::path::PathBuf::from("victim_CAM_FRONT.jpg")],
        "files written outside --out"
    );
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    let srcs: Vec<&str> = html
        .split("src=\"")
        .skip(1)
        .map(|t| t.split('"').next().unwrap())
        .collect();
    assert_eq!(srcs.len(), 35);
    let unique: std::collections::BTreeSet<_> = srcs.iter().collect();
    assert_eq!(unique.len(), 35, "two pairs share a picture");
    for src in &srcs {
        assert!(
            src.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b"-_./".contains(&b)),
            "{src} needs URL escaping"
        );
        assert!(out.join(src).is_file(), "{src}");
    }
}
