//! `saqa train --out DIR`: the fusion-model training demo (feature `model`).

use std::path::PathBuf;

use super::dataset::{DatasetArgs, bundled_dataroot};
use crate::model::train::{TrainConfig, train};
use crate::nuscenes::NuScenes;
use crate::openlane::SubsetIndex;
use crate::splits::{Splits, default_path};

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    dataset: DatasetArgs,
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 150)]
    epochs: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value_t = 2e-3)]
    lr: f64,
    /// Split to train on; the held-out split is scored.
    #[arg(long, default_value = "train")]
    split: String,
    #[arg(long, default_value = "val")]
    heldout: String,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let bundled = args.dataset.dataroot.is_none();
    let ds = args.dataset.resolve()?;
    let db = NuScenes::load(&ds.dataroot, &ds.version)?;
    let splits = Splits::load(&default_path(&ds.dataroot))?;
    let openlane = if bundled {
        Some(SubsetIndex::load(
            &bundled_dataroot().with_file_name("openlane"),
        )?)
    } else {
        None
    };
    let (tr, ho) = (
        splits.scenes(&args.split)?.to_vec(),
        splits.scenes(&args.heldout)?.to_vec(),
    );
    let cfg = TrainConfig {
        seed: args.seed,
        epochs: args.epochs,
        lr: args.lr,
        out: args.out.clone(),
    };
    let report = train(db, openlane, &tr, &ho, &cfg, &|m| eprintln!("{m}"))?;
    println!(
        "held-out grounding mIoU: image only {:.4}, LiDAR injected {:.4} ({} records); final tanh(g) {:?}; {:.0} s; report in {}",
        report.image_only.heldout_miou,
        report.lidar_injected.heldout_miou,
        report.image_only.heldout_records,
        report
            .lidar_injected
            .gates
            .last()
            .cloned()
            .unwrap_or_default(),
        report.seconds,
        args.out.join("report.json").display()
    );
    Ok(())
}
