//! `saqa synth`: regenerate the bundled example data.

use std::path::PathBuf;

use anyhow::Context;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output folder; replaced atomically when complete.
    #[arg(long, default_value = "fixtures")]
    out: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:30}] {pos}/{len} keyframes ({elapsed})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message("rendering");
    let progress = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let summary = crate::synth::generate(&args.out, &progress)
        .with_context(|| format!("writing the example world to {}", args.out.display()))?;
    bar.finish_and_clear();
    eprintln!(
        "wrote {}: {} scenes, {} keyframes, {} annotations, {} images, {} sweeps ({} points), {} OpenLane-V2 frames, {} files",
        args.out.display(),
        summary.scenes,
        summary.samples,
        summary.annotations,
        summary.images,
        summary.sweeps,
        summary.lidar_points,
        summary.openlane_frames,
        summary.files
    );
    Ok(())
}
