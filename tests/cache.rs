//! The table cache: a load through it gives exactly what the JSON gives; an
//! edited table, a damaged cache or an unwritable place falls back to the
//! JSON, says why, and never panics.

use crate::common;

use std::path::{Path, PathBuf};

use common::{fixtures, shared_data};
use saqa::nuscenes::{CacheStatus, KeyframeOptions, LoadOptions, NuScenes, TableCache};

/// A writable copy of a table folder.
fn copy_tables(from: &Path, version: &str) -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join(version);
    std::fs::create_dir_all(&dir).unwrap();
    for entry in std::fs::read_dir(from.join(version)).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), dir.join(entry.file_name())).unwrap();
    }
    (tmp, dir)
}

fn load(root: &Path, version: &str, cache: TableCache) -> NuScenes {
    NuScenes::load_with(root, version, &LoadOptions { cache }).unwrap()
}

/// Everything a consumer sees: every scene model (without points) and the report's link counts.
fn fingerprint(db: &NuScenes) -> String {
    let mut out = format!("{:?}\n", db.report.dangling_links);
    for t in db.sample_tokens_sorted() {
        let scene = db.build_keyframe(&t, KeyframeOptions::default()).unwrap();
        // The dataroot differs between copies; everything else must not.
        let text = format!("{scene:?}").replace(&db.dataroot.display().to_string(), "ROOT");
        out.push_str(&text);
        out.push('\n');
    }
    for i in 0..db.sample_data.len() {
        out.push_str(&format!("{:?}\n", db.sample_data.get(i)));
    }
    for i in 0..db.ego_pose.len() {
        out.push_str(&format!("{:?}\n", db.ego_pose.get(i)));
    }
    for i in 0..db.sample_annotation.len() {
        out.push_str(&format!("{:?}\n", db.sample_annotation.get(i)));
    }
    out
}

fn round_trip(root: &Path, version: &str) {
    let (tmp, _) = copy_tables(root, version);
    let cache = tmp.path().join("cache/tables.bin");
    let json = load(tmp.path(), version, TableCache::Off);
    assert_eq!(json.report.cache, CacheStatus::NotUsed);
    let first = load(tmp.path(), version, TableCache::At(cache.clone()));
    assert!(
        matches!(&first.report.cache, CacheStatus::Written { path, reason } if path == &cache && reason == "no cache yet"),
        "{:?}",
        first.report.cache
    );
    let warm = load(tmp.path(), version, TableCache::At(cache.clone()));
    assert_eq!(warm.report.cache, CacheStatus::Hit(cache.clone()));
    let expected = fingerprint(&json);
    assert_eq!(fingerprint(&first), expected);
    assert_eq!(fingerprint(&warm), expected);
    // Token lookups work on a table read from the cache (its index is built on demand).
    let last = json.sample_annotation.len() - 1;
    let token = json.sample_annotation.get(last).token;
    assert_eq!(warm.sample_annotation.index_of(token), Some(last));
    assert_eq!(warm.sample_data.index_of("no such token"), None);
}

#[test]
fn cache_round_trips_the_fixtures() {
    round_trip(&fixtures().join("nuscenes"), "v1.0-mini");
}

#[test]
fn cache_round_trips_real_and_lyft_tables() {
    let Some(data) = shared_data("cache_round_trips_real_and_lyft_tables") else {
        return;
    };
    round_trip(&data.join("nuscenes-sample"), "v1.0-mini");
    // Lyft's sample tables have dangling prev/next links: their counts come back from the cache.
    round_trip(&data.join("lyft-sample"), "v1.01-train");
}

#[test]
fn an_edited_table_invalidates_the_cache() {
    let (tmp, dir) = copy_tables(&fixtures().join("nuscenes"), "v1.0-mini");
    let cache = tmp.path().join("tables.bin");
    let before = load(tmp.path(), "v1.0-mini", TableCache::At(cache.clone()));
    let n = before.sample_annotation.get(0).num_lidar_pts;
    // Rewrite the first num_lidar_pts (same length or not: the key has size and mtime).
    let path = dir.join("sample_annotation.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let edited = text.replacen(
        &format!("\"num_lidar_pts\": {n}"),
        &format!("\"num_lidar_pts\": {}", n + 1000),
        1,
    );
    assert_ne!(text, edited);
    std::fs::write(&path, edited).unwrap();
    let after = load(tmp.path(), "v1.0-mini", TableCache::At(cache.clone()));
    match &after.report.cache {
        CacheStatus::Written { reason, .. } => {
            assert!(reason.contains("sample_annotation.json"), "{reason}")
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(after.sample_annotation.get(0).num_lidar_pts, n + 1000);
    let again = load(tmp.path(), "v1.0-mini", TableCache::At(cache));
    assert!(matches!(again.report.cache, CacheStatus::Hit(_)));
    assert_eq!(again.sample_annotation.get(0).num_lidar_pts, n + 1000);
}

#[test]
fn a_damaged_cache_is_rebuilt_never_trusted() {
    let (tmp, _) = copy_tables(&fixtures().join("nuscenes"), "v1.0-mini");
    let cache = tmp.path().join("tables.bin");
    let json = fingerprint(&load(tmp.path(), "v1.0-mini", TableCache::Off));
    load(tmp.path(), "v1.0-mini", TableCache::At(cache.clone()));
    let good = std::fs::read(&cache).unwrap();
    let mut damaged: Vec<(String, Vec<u8>)> = Vec::new();
    for at in [
        20,
        good.len() / 3,
        good.len() / 2,
        good.len() - 40,
        good.len() - 1,
    ] {
        let mut b = good.clone();
        b[at] ^= 0x5a;
        damaged.push((format!("byte {at} flipped"), b));
    }
    for cut in [0, 7, good.len() / 2, good.len() - 8] {
        damaged.push((format!("cut at {cut}"), good[..cut].to_vec()));
    }
    damaged.push(("not a cache".into(), b"hello".repeat(100)));
    for (what, bytes) in damaged {
        std::fs::write(&cache, &bytes).unwrap();
        let db = load(tmp.path(), "v1.0-mini", TableCache::At(cache.clone()));
        match &db.report.cache {
            CacheStatus::Written { reason, .. } => {
                assert!(reason.starts_with("unreadable"), "{what}: {reason}")
            }
            other => panic!("{what}: {other:?}"),
        }
        assert_eq!(fingerprint(&db), json, "{what}");
        // The rewritten cache is good again.
        assert_eq!(std::fs::read(&cache).unwrap(), good, "{what}");
    }
}

#[test]
fn an_unwritable_cache_place_still_loads() {
    let (tmp, _) = copy_tables(&fixtures().join("nuscenes"), "v1.0-mini");
    // A cache "inside" a regular file cannot be created.
    let blocker = tmp.path().join("a-file");
    std::fs::write(&blocker, b"x").unwrap();
    let db = load(
        tmp.path(),
        "v1.0-mini",
        TableCache::At(blocker.join("tables.bin")),
    );
    assert!(
        matches!(db.report.cache, CacheStatus::Unwritable { .. }),
        "{:?}",
        db.report.cache
    );
    assert_eq!(db.sample.len(), 30);
}

#[test]
fn auto_cache_skips_small_tables() {
    let (tmp, _) = copy_tables(&fixtures().join("nuscenes"), "v1.0-mini");
    let db = load(tmp.path(), "v1.0-mini", TableCache::Auto);
    assert_eq!(db.report.cache, CacheStatus::NotUsed);
    assert!(!tmp.path().join(".saqa-cache").exists());
}
