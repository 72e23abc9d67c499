//! `saqa generate`: write the SA-QA dataset of a split.

use std::path::PathBuf;

use super::dataset::DatasetArgs;
use saqa::generate::{Format, GenerateConfig, generate};
use saqa::source::Shard;
use saqa::tasks::{TaskConfig, TaskId, Templates};

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    dataset: DatasetArgs,
    /// Split to generate (a name in the split source: train, val, ...).
    #[arg(long, default_value = saqa::source::DEFAULT_SPLIT)]
    split: String,
    /// OpenLane-V2 subset_B root (lanes for SP-01 and SR-01). Default: the
    /// bundled fixtures/openlane when reading the bundled example data.
    #[arg(long)]
    openlane: Option<PathBuf>,
    /// Splits JSON (scene-name lists). Default: DATAROOT/splits.json, else the
    /// OpenLane-V2 index when --openlane is given.
    #[arg(long)]
    splits: Option<PathBuf>,
    /// Tasks, comma-separated (SP-01,...,SR-04). Default: all eight.
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<String>,
    /// Pairs per task per sample: N for every task, TASK=N for one (the
    /// others 1), or both (2,SP-02=5): the mix of the run. Default: one
    /// pair per task per sample.
    #[arg(long, value_name = "N|TASK=N,...")]
    per_sample: Option<String>,
    #[arg(long, default_value_t = saqa::seed::DEFAULT_SEED)]
    seed: u64,
    /// Write the pairs of the loader's epoch K for this seed: the same ids,
    /// questions, answers, targets and images the loader hands out in epoch
    /// K (0: the seed's own draws).
    #[arg(long, default_value_t = 0, value_name = "K")]
    epoch: u64,
    /// Scene shard of a multi-job run: keep the K-th of N contiguous ranges of
    /// the split's scenes (0 <= K < N, by sorted scene name); `saqa combine`
    /// makes the N parts the unsharded run. (Not --shard-size, the size of
    /// the output files of a shard format.)
    #[arg(long, default_value = "0/1", value_name = "K/N")]
    shard: Shard,
    /// Output folder, replaced as a whole when the run is complete. It must be
    /// absent, empty or an earlier saqa generate output (a .saqa-output marker).
    #[arg(long, default_value = "saqa-out")]
    out: PathBuf,
    /// Replace OUT even when it is a non-empty folder saqa did not write (its
    /// contents are deleted). A file or symbolic link is never replaced.
    #[arg(long)]
    force: bool,
    /// Beside qa.jsonl, the records in a trainer's layout: llava (llava.json),
    /// sharegpt (LLaMA-Factory: sharegpt.json + dataset_info.json), internvl
    /// (internvl.jsonl + internvl_meta.json) or qwen (qwen.json); or in
    /// streaming shards holding the images: webdataset (saqa-NNNNNN.tar) or
    /// parquet (data/saqa-NNNNNN.parquet), both with saqa-index.json.
    #[arg(long, default_value = "jsonl", value_parser = crate::named::<Format>(&Format::NAMES))]
    format: Format,
    /// The size one output file of a shard format (webdataset, parquet) may
    /// reach: a byte count with an optional unit, K/M/G/T in powers of 1000
    /// (64K = 64000 bytes) or KiB/MiB/GiB/TiB in powers of 1024; at least
    /// 64 KiB. (Not --shard, the scene shard of a multi-job run.)
    #[arg(long, value_parser = saqa::generate::shards::parse_size)]
    shard_size: Option<u64>,
    /// Where the trainer layouts' image paths are rooted: OUT (the default;
    /// llava then keeps qa.jsonl's paths), a folder, or `absolute`.
    #[arg(long, value_name = "DIR|absolute")]
    image_root: Option<saqa::generate::trainer::ImageRoot>,
    /// Write the layout's image paths without checking that they resolve to
    /// their files from the image root (without it, one that does not is an error).
    #[arg(long)]
    allow_unresolved: bool,
    /// A folder of <TASK>.json phrasings replacing the bundled templates/.
    #[arg(long)]
    templates: Option<PathBuf>,
    /// Candidate rule: smallest 2D box side in pixels.
    #[arg(long, default_value_t = 16.0)]
    min_box_px: f64,
    /// SP-04: lidar points an object needs.
    #[arg(long, default_value_t = 5)]
    min_lidar_pts: u32,
    /// JPEG quality of rendered images.
    #[arg(long, default_value_t = saqa::generate::DEFAULT_JPEG_QUALITY)]
    jpeg_quality: u8,
    /// Text only: write no images; records of SP-03, SP-04 and SR-03 point at
    /// the original camera images and carry the prompt geometry to draw
    /// (refused with a shard format, which packs the images the model sees).
    #[arg(long)]
    no_images: bool,
    /// SP-01: the wanted fraction of "Yes" answers, 0 to 1 (each pair draws
    /// points until one has its wanted answer; samples where it does not
    /// occur are skipped and counted). Default: the plain draw.
    #[arg(long, value_name = "P")]
    sp01_yes: Option<f64>,
    /// What the object tasks draw their target uniformly over: every
    /// candidate (the paper's draw), each BEV distance group, or each class.
    #[arg(long, default_value = saqa::tasks::TargetBalance::default().name(), value_parser = crate::named::<saqa::tasks::TargetBalance>(&saqa::tasks::TargetBalance::NAMES))]
    balance_targets: saqa::tasks::TargetBalance,
    /// SP-01's drivable area: the lane centerlines buffered by the lane
    /// half-width (the paper's rule), or the union of the lane segments'
    /// surfaces between their lane lines (OpenLane-V2 frames with the
    /// lane-segment form, `<timestamp>-ls.json`; other samples are skipped and counted).
    #[arg(long, default_value = saqa::tasks::DrivableRule::default().name(), value_parser = crate::named::<saqa::tasks::DrivableRule>(&saqa::tasks::DrivableRule::NAMES))]
    sp01_drivable: saqa::tasks::DrivableRule,
    /// Blank the sensors (the text-only check): every camera image dark grey,
    /// prompts still drawn, the same records as without it.
    #[arg(long)]
    blind: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let templates = match &args.templates {
        Some(dir) => Templates::load_dir(dir)?,
        None => Templates::bundled()?,
    };
    let tasks = if args.tasks.is_empty() {
        TaskId::ALL.to_vec()
    } else {
        saqa::tasks::parse_task_list(&args.tasks).map_err(anyhow::Error::msg)?
    };
    // The settings are checked before anything is opened.
    let mut config = GenerateConfig::new(Vec::new(), args.out.clone());
    config.tasks = tasks;
    if let Some(per_sample) = &args.per_sample {
        let (all, per_task) =
            saqa::tasks::parse_per_sample(per_sample).map_err(anyhow::Error::msg)?;
        config.per_sample = all.unwrap_or(config.per_sample);
        config.per_task = per_task;
    }
    config.seed = args.seed;
    config.epoch = args.epoch;
    config.shard = args.shard;
    config.format = args.format;
    config.task_config = TaskConfig {
        min_box_px: args.min_box_px,
        min_lidar_pts_masked: args.min_lidar_pts,
        sp01_yes: args.sp01_yes,
        balance: args.balance_targets,
        sp01_drivable: args.sp01_drivable,
        ..TaskConfig::default()
    };
    config.jpeg_quality = args.jpeg_quality;
    config.images = !args.no_images;
    config.force = args.force;
    config.image_root = args.image_root.clone();
    config.allow_unresolved = args.allow_unresolved;
    config.blind = args.blind;
    config.shard_bytes = saqa::generate::shards::shard_size_for(args.format, args.shard_size)
        .map_err(anyhow::Error::msg)?;
    config.check().map_err(anyhow::Error::msg)?;
    let source = args
        .dataset
        .open(args.openlane.clone(), args.splits.clone())?;
    config.split_scenes = source.split_scenes(&args.split)?;

    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "generating [{bar:30}] {pos}/{len} samples ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let progress = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let summary = generate(
        &source.db,
        source.openlane.as_deref(),
        &templates,
        &config,
        &progress,
    )
    .map_err(|e| match &e {
        saqa::generate::GenerateError::Folder(f) => super::force_advice(f).unwrap_or(e.into()),
        _ => e.into(),
    })?;
    bar.finish_and_clear();

    println!(
        "{} split {:?}: {} scenes, {} samples -> {} pairs, {} rendered images in {}",
        source.dataroot.display(),
        args.split,
        summary.scenes,
        summary.samples,
        summary.records,
        summary.images_rendered,
        args.out.display()
    );
    if summary.scenes_not_in_tables > 0 {
        println!(
            "note: {} scenes of the split are not in the tables",
            summary.scenes_not_in_tables
        );
    }
    if let Some(index) = &source.openlane {
        super::print_openlane_notes(index);
    }
    if summary.scenes_without_samples > 0 {
        println!(
            "note: {} scenes of the split have a first_sample_token that is not in sample.json: \
             they give no samples",
            summary.scenes_without_samples
        );
    }
    if source.openlane.is_some() && summary.samples_without_lanes > 0 {
        println!(
            "note: {} samples have no OpenLane-V2 frame",
            summary.samples_without_lanes
        );
    } else if source.openlane.is_none() && config.tasks.iter().any(|t| t.needs_lanes()) {
        println!("note: no --openlane: SP-01 and SR-01 need lanes and are skipped");
    }
    println!(
        "{:<6} {:>7} {:>8}  skipped because",
        "task", "made", "skipped"
    );
    for (t, c) in &summary.per_task {
        let skipped: usize = c.skipped.values().sum();
        let why: Vec<String> = c
            .skipped
            .iter()
            .map(|(s, n)| format!("{} x{n}", s.reason()))
            .collect();
        println!(
            "{:<6} {:>7} {:>8}  {}",
            t.code(),
            c.made,
            skipped,
            why.join(", ")
        );
    }
    // What a model could game, read back from the records written.
    let balance = saqa::generate::stats::Balance::of_file(&args.out.join("qa.jsonl"))?;
    for w in balance.warnings() {
        eprintln!("warning: {w}");
    }
    if let Some(note) = balance.sp01_note(config.task_config.sp01_yes) {
        eprintln!("note: {note}");
    }
    Ok(())
}
