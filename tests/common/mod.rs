//! Shared helpers for integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// `../shared/data` beside the checkout, or `None` (with a printed notice)
/// on a fresh clone without it. With `SAQA_REQUIRE_SHARED_DATA=1` (CI sets
/// it) a missing folder fails the test instead of skipping it.
pub fn shared_data(test: &str) -> Option<PathBuf> {
    let dir = repo_root().join("../shared/data");
    shared_data_in(test, &dir, required())
}

/// Whether `SAQA_REQUIRE_SHARED_DATA` asks for the real data (set and not `0` or empty).
pub fn required() -> bool {
    std::env::var("SAQA_REQUIRE_SHARED_DATA").is_ok_and(|v| !v.is_empty() && v != "0")
}

/// [`shared_data`] for a given folder and requirement.
pub fn shared_data_in(test: &str, dir: &std::path::Path, required: bool) -> Option<PathBuf> {
    if dir.is_dir() {
        Some(dir.to_path_buf())
    } else if required {
        panic!(
            "{test}: {} is not present, and SAQA_REQUIRE_SHARED_DATA is set: \
             the real-data tests must run here",
            dir.display()
        );
    } else {
        // Written to the stderr handle directly: libtest captures print!/eprint!, not this.
        use std::io::Write;
        let _ = writeln!(
            std::io::stderr().lock(),
            "SKIPPED {test}: ../shared/data is not present (fresh clone); CI has it"
        );
        None
    }
}

/// The repository's root: these helpers serve the library's tests and the
/// CLI's (`crates/saqa-cli/tests`) alike.
pub fn repo_root() -> PathBuf {
    let here = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    match here
        .ancestors()
        .find(|p| p.join("templates").is_dir() && p.join("fixtures").is_dir())
    {
        Some(root) => root.to_path_buf(),
        None => here,
    }
}

pub fn fixtures() -> PathBuf {
    repo_root().join("fixtures")
}

pub fn read_json(path: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

pub fn f64s(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

/// Smallest difference between two angles, radians.
pub fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

/// The example data's database and OpenLane-V2 index.
pub fn fixture_world() -> (saqa::nuscenes::NuScenes, saqa::openlane::SubsetIndex) {
    let db = saqa::nuscenes::NuScenes::load(fixtures().join("nuscenes"), "v1.0-mini")
        .expect("fixtures load");
    let index =
        saqa::openlane::SubsetIndex::load(&fixtures().join("openlane")).expect("openlane index");
    (db, index)
}

/// A generation config over the given scenes.
pub fn gen_config(
    scenes: &[&str],
    out: &std::path::Path,
    per_sample: usize,
    seed: u64,
) -> saqa::generate::GenerateConfig {
    let scenes = scenes.iter().map(|s| s.to_string()).collect();
    saqa::generate::GenerateConfig {
        per_sample,
        seed,
        // Small chunks, so that a run of the example data spans several.
        chunk: 7,
        ..saqa::generate::GenerateConfig::new(scenes, out.to_path_buf())
    }
}

/// `generate` on the example world in a pool of `threads` threads.
pub fn run_in_pool(
    threads: usize,
    config: &saqa::generate::GenerateConfig,
) -> saqa::generate::Summary {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| generate_on_fixtures(config))
}

/// The example data's database alone.
pub fn fixtures_db() -> saqa::nuscenes::NuScenes {
    saqa::nuscenes::NuScenes::load(fixtures().join("nuscenes"), "v1.0-mini").expect("fixtures load")
}

/// The sample tokens of one scene, in time order.
pub fn samples_of(db: &saqa::nuscenes::NuScenes, scene: &str) -> Vec<String> {
    saqa::source::split_samples(db, &[scene.to_string()], saqa::source::Shard::ALL).samples
}

/// Write `lines` as a JSONL file.
pub fn write_lines(path: &std::path::Path, lines: &[String]) {
    use std::io::Write;
    let mut f = std::fs::File::create(path).unwrap();
    for l in lines {
        writeln!(f, "{l}").unwrap();
    }
}

/// `generate` on the example world with the bundled templates.
pub fn generate_on_fixtures(config: &saqa::generate::GenerateConfig) -> saqa::generate::Summary {
    let (db, index) = fixture_world();
    let templates = saqa::tasks::Templates::bundled().expect("bundled templates");
    saqa::generate::generate(&db, Some(&index), &templates, config, &|_, _| {}).expect("generate")
}

pub fn read_records(path: &std::path::Path) -> Vec<saqa::generate::QaRecord> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{}: {e}: {l}", path.display())))
        .collect()
}

/// Every file below `root` (relative path -> bytes), for byte-for-byte comparisons.
pub fn files_under(
    root: &std::path::Path,
) -> std::collections::BTreeMap<std::path::PathBuf, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

/// A copy of the folder `from` at `to`: every folder (empty ones too) and
/// file below it, at the same place.
pub fn copy_tree(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let src = e.unwrap().path();
        let dst = to.join(src.file_name().unwrap());
        if src.is_dir() {
            copy_tree(&src, &dst);
        } else {
            std::fs::copy(&src, &dst).unwrap();
        }
    }
}

/// `n` values uniform in [-1, 1) from a xorshift stream of `seed`: fixed
/// pseudo-random test data, the same on every machine.
pub fn uniform_values(n: usize, seed: u64) -> Vec<f64> {
    let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            ((x >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        })
        .collect()
}

/// A tensor's values as f32 bit patterns, row-major: what "bitwise equal" compares.
#[cfg(feature = "model")]
pub fn bits(t: &candle_core::Tensor) -> Vec<u32> {
    t.flatten_all()
        .unwrap()
        .to_dtype(candle_core::DType::F32)
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
        .iter()
        .map(|v| v.to_bits())
        .collect()
}

/// This test process's own folder in cargo's temporary folder for tests,
/// for what is made once per process and kept to its end (a static TempDir
/// would never be removed); a later process removes the folders of processes
/// that have ended.
pub fn process_dir() -> &'static std::path::Path {
    static BASE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BASE.get_or_init(|| {
        let tmp = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
        let ours = format!("runs-{}", std::process::id());
        if let Ok(entries) = std::fs::read_dir(&tmp) {
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                let ended = name
                    .strip_prefix("runs-")
                    .and_then(|pid| pid.parse::<u32>().ok())
                    .is_some_and(|pid| !std::path::Path::new(&format!("/proc/{pid}")).exists());
                if name == ours || ended {
                    let _ = std::fs::remove_dir_all(e.path());
                }
            }
        }
        let base = tmp.join(ours);
        std::fs::create_dir_all(&base).unwrap();
        base
    })
}

/// A run made once per test process, copied to `to` for each caller: `make`
/// writes it into the folder it is given, the first time `key` is asked for.
/// Generating the example data with rendered images is most of a test's time
/// where the test reads or edits its output, not how it is made. The runs live
/// in [`process_dir`].
pub fn cached_run(key: &str, to: &std::path::Path, make: impl FnOnce(&std::path::Path)) {
    static MADE: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    let made_here = process_dir().join(key);
    {
        let mut made = MADE.lock().unwrap_or_else(|p| p.into_inner());
        if !made.iter().any(|k| k == key) {
            make(&made_here);
            made.push(key.to_string());
        }
    }
    copy_tree(&made_here, to);
}
