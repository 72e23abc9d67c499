//! Items per second of the native loader (`SaqaDataset::epoch`, one batch of
//! 16 decoded ahead on the rayon pool) on the bundled example data's train
//! split, for `scripts/bench-python`'s comparison with the Python package.
//!
//! `cargo run --release --example loader_throughput -- EPOCHS [W H]` prints
//! `{"items": N, "seconds": S}`.

use std::sync::Arc;

use saqa::loader::{LoaderConfig, SaqaDataset};
use saqa::source::{OpenOptions, Source};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<u64> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let epochs = *args
        .first()
        .ok_or("usage: loader_throughput EPOCHS [W H]")?;
    let image_size = (args.len() >= 3).then(|| (args[1] as u32, args[2] as u32));
    let source = Source::open(&OpenOptions::default())?;
    let ds = Arc::new(SaqaDataset::new(
        Arc::clone(&source.db),
        source.openlane.clone(),
        Arc::new(saqa::tasks::Templates::bundled()?),
        &source.split_scenes("train")?,
        LoaderConfig {
            image_size,
            prefetch: 16,
            ..LoaderConfig::default()
        },
    )?);
    let t0 = std::time::Instant::now();
    let mut items = 0;
    for e in 0..epochs {
        for item in ds.epoch(e) {
            std::hint::black_box(item?);
            items += 1;
        }
    }
    println!(
        "{}",
        serde_json::json!({"items": items, "seconds": t0.elapsed().as_secs_f64()})
    );
    Ok(())
}
