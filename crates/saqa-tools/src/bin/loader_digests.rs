//! Digests of the Rust loader's items, for the Python package's test that
//! its items are the Rust loader's bit for bit (python/tests/test_loader.py).
//!
//! `cargo run --example loader_digests -- SEED EPOCH RANK WORLD N [W H]`
//! prints one JSON line per item 0..N of that rank and epoch on the bundled
//! example data's train split: id, task, question, answer, target, and the
//! SHA-256 of each image's RGB bytes, of the points (x, y, z, intensity as
//! little-endian f32) and of the intrinsics / camera_from_ego (f64, row-major).

use std::sync::Arc;

use saqa::loader::{LoaderConfig, SaqaDataset};
use saqa::source::{OpenOptions, Source};
use sha2::{Digest, Sha256};

fn hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let num = |i: usize| -> Result<u64, Box<dyn std::error::Error>> {
        Ok(args
            .get(i)
            .ok_or("usage: loader_digests SEED EPOCH RANK WORLD N [W H]")?
            .parse()?)
    };
    let (seed, epoch, rank, world, n) = (num(0)?, num(1)?, num(2)?, num(3)?, num(4)?);
    let image_size = if args.len() >= 7 {
        Some((num(5)? as u32, num(6)? as u32))
    } else {
        None
    };
    let source = Source::open(&OpenOptions::default())?;
    let scenes = source.split_scenes("train")?;
    let ds = SaqaDataset::new(
        Arc::clone(&source.db),
        source.openlane.clone(),
        Arc::new(saqa::tasks::Templates::bundled()?),
        &scenes,
        LoaderConfig {
            seed,
            partition: saqa::loader::Partition::new(rank as usize, world as usize)?,
            image_size,
            ..LoaderConfig::default()
        },
    )?;
    for i in 0..(n as usize).min(ds.len()) {
        let item = ds.item(epoch, i)?;
        let mut k = Vec::new();
        let mut e = Vec::new();
        let images: Vec<String> = item
            .images
            .iter()
            .map(|c| {
                for r in 0..3 {
                    for col in 0..3 {
                        k.extend_from_slice(&c.intrinsic[(r, col)].to_le_bytes());
                    }
                }
                let m = c.camera_from_ego.to_homogeneous();
                for r in 0..4 {
                    for col in 0..4 {
                        e.extend_from_slice(&m[(r, col)].to_le_bytes());
                    }
                }
                hex(c.rgb.as_raw())
            })
            .collect();
        let points = item.points.as_ref().map(|pts| {
            let mut b = Vec::with_capacity(pts.len() * 16);
            for p in pts {
                for v in [
                    p.xyz_in_ego[0],
                    p.xyz_in_ego[1],
                    p.xyz_in_ego[2],
                    p.intensity,
                ] {
                    b.extend_from_slice(&v.to_le_bytes());
                }
            }
            hex(&b)
        });
        println!(
            "{}",
            serde_json::json!({
                "id": item.id,
                "index": item.index,
                "task": item.task,
                "question": item.question,
                "answer": item.answer,
                "target": item.target,
                "images": images,
                "shapes": item.images.iter().map(|c| [c.rgb.height(), c.rgb.width()]).collect::<Vec<_>>(),
                "points": points,
                "intrinsics": hex(&k),
                "camera_from_ego": hex(&e),
            })
        );
    }
    Ok(())
}
