//! `saqa bench grounding|planning`: build the evaluation benchmarks of a split.

use std::path::PathBuf;

use super::dataset::DatasetArgs;
use saqa::bench::{grounding, planning};
use saqa::eval::planning::Protocol;
use saqa::output::AtomicFile;
use saqa::tasks::{TaskConfig, Templates};

#[derive(Debug, clap::Subcommand)]
pub enum Which {
    /// The 3D-grounding benchmark: one object per distance group per frame.
    Grounding(GroundingArgs),
    /// Open-loop planning GT: trajectories, obstacles, drivable area.
    Planning(PlanningArgs),
    /// The number to beat: answers that ignore the images and points (the
    /// training split's statistics), as a predictions file for `saqa eval`.
    Baseline(BaselineArgs),
}

#[derive(Debug, clap::Args)]
pub struct BaselineArgs {
    #[command(flatten)]
    dataset: DatasetArgs,
    /// The split whose pairs give the statistics.
    #[arg(long, default_value = saqa::source::DEFAULT_SPLIT)]
    split: String,
    /// OpenLane-V2 subset_B root (lanes for SP-01 and SR-01). Default: the
    /// bundled fixtures/openlane when reading the bundled example data.
    #[arg(long)]
    openlane: Option<PathBuf>,
    /// Splits JSON (default: DATAROOT/splits.json).
    #[arg(long)]
    splits: Option<PathBuf>,
    /// A generated qa.jsonl whose records to answer.
    #[arg(
        long,
        required_unless_present = "grounding",
        conflicts_with = "grounding"
    )]
    qa: Option<PathBuf>,
    /// A grounding benchmark (`saqa bench grounding`) whose records to answer.
    #[arg(long)]
    grounding: Option<PathBuf>,
    /// The seed of the training pairs drawn (draw 0 of every task on every sample).
    #[arg(long, default_value_t = saqa::seed::DEFAULT_SEED)]
    seed: u64,
    /// Answer the grounding records from the LIDAR_TOP sweep instead of
    /// blind: the blind class, size and yaw on the ray through the box's
    /// centre, at the median camera depth of the points in the box's central
    /// half plus half the class's length (a box without a point: blind).
    #[arg(long)]
    lidar: bool,
    /// The predictions file written: `{id, prediction}` per record.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct Common {
    #[command(flatten)]
    dataset: DatasetArgs,
    #[arg(long, default_value = saqa::bench::DEFAULT_SPLIT)]
    split: String,
    /// OpenLane-V2 subset_B root: its index gives the splits where the
    /// dataroot has no splits.json (as for generate). Default: the bundled
    /// fixtures/openlane when reading the bundled example data.
    #[arg(long)]
    openlane: Option<PathBuf>,
    /// Splits JSON. Default: DATAROOT/splits.json, else the OpenLane-V2
    /// index when --openlane is given.
    #[arg(long)]
    splits: Option<PathBuf>,
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct GroundingArgs {
    #[command(flatten)]
    common: Common,
    #[arg(long, default_value_t = saqa::seed::DEFAULT_SEED)]
    seed: u64,
}

#[derive(Debug, clap::Args)]
pub struct PlanningArgs {
    #[command(flatten)]
    common: Common,
    /// Add the drivable area from DATAROOT/maps/expansion/<location>.json.
    #[arg(long)]
    map: bool,
    /// A folder holding `expansion/<location>.json` instead of DATAROOT/maps (implies --map).
    #[arg(long)]
    map_dir: Option<PathBuf>,
    #[arg(long, default_value = Protocol::default().name(), value_parser = crate::named::<Protocol>(&Protocol::NAMES))]
    protocol: Protocol,
}

/// The dataset and the split's samples, opened as every subcommand and the
/// Python package open them ([`saqa::source::Source::open`]).
fn samples(c: &Common) -> anyhow::Result<(saqa::source::Source, Vec<String>)> {
    let source = c.dataset.open(c.openlane.clone(), c.splits.clone())?;
    let split = source.split_samples(&c.split)?;
    if split.scenes_not_in_tables > 0 {
        eprintln!(
            "note: {} scenes of split {:?} are not in the tables",
            split.scenes_not_in_tables, c.split
        );
    }
    Ok((source, split.samples))
}

pub fn run(which: Which) -> anyhow::Result<()> {
    match which {
        Which::Grounding(a) => {
            let (source, tokens) = samples(&a.common)?;
            let db = &source.db;
            let templates = Templates::bundled()?;
            let config = TaskConfig::default();
            let records = grounding::benchmark(db, &tokens, a.seed, &templates, &config)?;
            let mut bytes = Vec::new();
            let mut counts = std::collections::BTreeMap::new();
            for r in records {
                *counts.entry(r.range).or_insert(0usize) += 1;
                serde_json::to_writer(&mut bytes, &r)?;
                bytes.push(b'\n');
            }
            let options = std::collections::BTreeMap::from([
                ("templates".to_string(), serde_json::json!("bundled")),
                (
                    "task_config".to_string(),
                    serde_json::json!(config.settings()),
                ),
            ]);
            let manifest = write_benchmark(
                &a.common,
                &source,
                "grounding",
                Some(a.seed),
                options,
                &bytes,
            )?;
            let total: usize = counts.values().sum();
            println!(
                "{} frames -> {total} grounding records in {} (benchmark {})",
                tokens.len(),
                a.common.out.display(),
                manifest.id
            );
            for (range, n) in counts {
                println!("  {range:<7} {n:>7}");
            }
        }
        Which::Baseline(a) => baseline(a)?,
        Which::Planning(a) => {
            let (source, tokens) = samples(&a.common)?;
            let protocol = a.protocol;
            let map_dir = planning::map_folder(&source.dataroot, a.map, a.map_dir.clone());
            let bench = planning::benchmark(&source.db, &tokens, protocol, map_dir.as_deref())?;
            let (written, skipped) = (bench.records.len(), bench.skipped);
            let mut bytes = Vec::new();
            for r in &bench.records {
                serde_json::to_writer(&mut bytes, r)?;
                bytes.push(b'\n');
            }
            let mut options = std::collections::BTreeMap::from([(
                "protocol".to_string(),
                serde_json::json!(protocol.name()),
            )]);
            // The map files a drivable area can come from, by SHA-256.
            let maps = match &map_dir {
                Some(dir) => Some(map_digests(&dir.join("expansion"))?),
                None => None,
            };
            options.insert("maps".to_string(), serde_json::json!(maps));
            let manifest = write_benchmark(&a.common, &source, "planning", None, options, &bytes)?;
            println!(
                "{written} planning GT records ({skipped} samples without 6 future keyframes skipped) in {} (benchmark {}){}",
                a.common.out.display(),
                manifest.id,
                if map_dir.is_none() {
                    "; no --map: intersection rate will not be computed"
                } else {
                    ""
                }
            );
        }
    }
    Ok(())
}

/// Write a benchmark's records and then its manifest beside them (each
/// atomically); the manifest is what `saqa eval` checks the file against.
fn write_benchmark(
    c: &Common,
    source: &saqa::source::Source,
    kind: &str,
    seed: Option<u64>,
    options: std::collections::BTreeMap<String, serde_json::Value>,
    bytes: &[u8],
) -> anyhow::Result<saqa::bench::manifest::Manifest> {
    use saqa::bench::manifest::{DataDigest, Manifest, SUFFIX, path_of};
    if c.out.to_string_lossy().ends_with(SUFFIX) {
        anyhow::bail!(
            "--out {}: names ending in {SUFFIX} are benchmark manifests; give the benchmark file's own name",
            c.out.display()
        );
    }
    // Both paths must be writable before either is written.
    saqa::output::check_replaceable(&c.out)?;
    saqa::output::check_replaceable(&path_of(&c.out))?;
    let scenes = source.split_scenes(&c.split)?;
    let data = DataDigest::of(
        &source.dataroot,
        &source.version,
        source.openlane.as_deref().map(|i| i.path()),
        &scenes,
    )?;
    let manifest = Manifest::new(kind, &c.split, seed, options, bytes, data);
    let mut out = AtomicFile::create(&c.out)?;
    out.write(bytes)?;
    out.commit()?;
    saqa::output::write_json(&path_of(&c.out), &manifest)?;
    Ok(manifest)
}

/// SHA-256 of every `.json` map file in `dir`, by file name (none when the folder does not exist).
fn map_digests(
    dir: &std::path::Path,
) -> anyhow::Result<std::collections::BTreeMap<String, String>> {
    let mut out = std::collections::BTreeMap::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(out);
    };
    for e in entries {
        let p = e?.path();
        if p.extension().is_some_and(|x| x == "json") && p.is_file() {
            let name = p
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            out.insert(name, saqa::bench::manifest::file_sha256(&p)?);
        }
    }
    Ok(out)
}

fn baseline(a: BaselineArgs) -> anyhow::Result<()> {
    use saqa::eval::baseline::{Baseline, RecordKind};
    let (input, kind) = match (&a.qa, &a.grounding) {
        (Some(q), _) => (q.clone(), RecordKind::Qa),
        (None, Some(g)) => (g.clone(), RecordKind::Grounding),
        (None, None) => anyhow::bail!("give the records to answer: --qa FILE or --grounding FILE"),
    };
    let same = |x: &std::path::Path, y: &std::path::Path| match (x.canonicalize(), y.canonicalize())
    {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    };
    if same(&a.out, &input) {
        anyhow::bail!(
            "--out {} is the file of records to answer; write the predictions elsewhere",
            a.out.display()
        );
    }
    let source = a.dataset.open(a.openlane.clone(), a.splits.clone())?;
    let split = source.split_samples(&a.split)?;
    let templates = Templates::bundled()?;
    let stats = Baseline::of_split(
        &source.db,
        source.openlane.as_deref(),
        &split.samples,
        &templates,
        &TaskConfig::default(),
        a.seed,
    )?;
    let lines = saqa::eval::input::read_jsonl(&input)?;
    // A benchmark with a manifest (or a qa.jsonl with its run record) is
    // checked first, and its answers carry its id.
    let benchmark = saqa::eval::baseline::benchmark_of(&input, kind)?;
    if a.lidar && kind != RecordKind::Grounding {
        anyhow::bail!(
            "--lidar: the LiDAR readout answers the grounding benchmark's records (--grounding FILE)"
        );
    }
    let readout = if a.lidar {
        saqa::eval::baseline::Readout::Lidar
    } else {
        saqa::eval::baseline::Readout::Blind
    };
    let answers = stats.answer_records_with(&source.db, &lines, kind, &templates, readout);
    if let Some(why) = saqa::eval::baseline::no_records(&lines, kind, &answers) {
        anyhow::bail!(why);
    }
    if let Some(why) = saqa::eval::baseline::unread_sweeps(&answers) {
        anyhow::bail!(why);
    }
    let mut out = AtomicFile::create(&a.out)?;
    for (id, prediction) in &answers.answers {
        let record = saqa::eval::baseline::prediction_record(id, prediction, benchmark.as_ref());
        let mut line = serde_json::to_vec(&record)?;
        line.push(b'\n');
        out.write(&line)?;
    }
    out.commit()?;
    // Said once the file is written (a closed stderr cannot cost the file).
    if !answers.problems.is_empty() {
        eprintln!("{} input problems:", answers.problems.len());
        for p in answers.problems.iter().take(20) {
            eprintln!("  {p}");
        }
    }
    for w in saqa::eval::baseline::warnings(&lines, &a.split, &split.samples) {
        eprintln!("warning: {w}");
    }
    let pairs: usize = stats.pairs.values().sum();
    println!(
        "{} {} answers in {} (statistics of {pairs} pairs of split {:?}, {} samples){}{}",
        answers.answers.len(),
        if a.lidar { "LiDAR readout" } else { "blind" },
        a.out.display(),
        a.split,
        split.samples.len(),
        if answers.unanswered == 0 {
            String::new()
        } else {
            format!(
                "; {} of them empty (records that could not be answered, listed above: scored as \
                 unparsed)",
                answers.unanswered
            )
        },
        if a.lidar {
            format!(
                "; {} boxes without a LIDAR_TOP point in their central half answered blind",
                answers.lidar_fallbacks
            )
        } else {
            String::new()
        }
    );
    Ok(())
}
