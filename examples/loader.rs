//! The loader in a training loop's shape: `cargo run --release --example loader`.
//! Two ranks of a world of two, one epoch each, in batches of 4.

use std::sync::Arc;

use saqa::loader::{LoaderConfig, SaqaDataset};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let scenes = vec!["synth-0001".to_string(), "synth-0002".to_string()];
    for rank in 0..2 {
        let db = saqa::nuscenes::NuScenes::load("fixtures/nuscenes", "v1.0-mini")?;
        let lanes = saqa::openlane::SubsetIndex::load("fixtures/openlane".as_ref())?;
        let config = LoaderConfig {
            partition: saqa::loader::Partition::new(rank, 2)?,
            ..LoaderConfig::default()
        };
        let ds = Arc::new(SaqaDataset::new(
            Arc::new(db),
            Some(Arc::new(lanes)),
            Arc::new(saqa::tasks::Templates::bundled()?),
            &scenes,
            config,
        )?);
        println!("rank {rank}: {} slots this epoch", ds.len());
        for (b, batch) in ds.epoch(0).batches(4).take(2).enumerate() {
            for item in batch? {
                let prompted = item.images.iter().filter(|c| !c.prompts.is_empty()).count();
                println!(
                    "  batch {b} #{:>3} {} {}: {} points, {prompted} prompted image(s)\n      Q: {}\n      A: {}",
                    item.index,
                    item.task,
                    &item.sample_token[..8],
                    item.points.as_ref().map_or(0, Vec::len),
                    item.question,
                    item.answer
                );
            }
        }
    }
    Ok(())
}
