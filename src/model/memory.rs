//! The memory bank of propagated instances (StreamPETR style): each frame
//! keeps its top-k instances by score, newest frames first, up to a capacity
//! (the oldest fall out); entries are moved into the current ego frame as the
//! ego moves, and a new scene clears the bank.

use nalgebra::{Isometry3, Point3};

/// One remembered instance.
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryEntry {
    /// Its instance token.
    pub embedding: Vec<f32>,
    /// Its reference point in the CURRENT ego frame, metres.
    pub point_in_ego: [f64; 3],
    /// Its detection confidence.
    pub score: f32,
    /// When it was seen, microseconds.
    pub timestamp_us: i64,
}

/// The instances remembered from earlier frames of one scene, newest first,
/// moved into each new ego frame.
#[derive(Debug, Clone)]
pub struct MemoryBank {
    capacity: usize,
    scene: Option<String>,
    /// Newest first.
    entries: Vec<MemoryEntry>,
}

impl MemoryBank {
    /// An empty bank keeping at most `capacity` entries.
    pub fn new(capacity: usize) -> Self {
        MemoryBank {
            capacity,
            scene: None,
            entries: Vec::new(),
        }
    }

    /// Start a frame: clear on a scene change, else move every entry into the
    /// new ego frame (`current_from_previous`).
    pub fn advance(&mut self, scene_token: &str, current_from_previous: &Isometry3<f64>) {
        if self.scene.as_deref() != Some(scene_token) {
            self.entries.clear();
            self.scene = Some(scene_token.to_string());
            return;
        }
        for e in &mut self.entries {
            let p = current_from_previous * Point3::from(e.point_in_ego);
            e.point_in_ego = [p.x, p.y, p.z];
        }
    }

    /// Remember a frame's instances: its `top_k` by score (highest first, ties
    /// in input order) go in front; the bank keeps the newest `capacity`.
    pub fn push(&mut self, mut frame: Vec<MemoryEntry>, top_k: usize) {
        frame.sort_by(|a, b| b.score.total_cmp(&a.score));
        frame.truncate(top_k);
        frame.append(&mut self.entries);
        frame.truncate(self.capacity);
        self.entries = frame;
    }

    /// All entries, newest first.
    pub fn entries(&self) -> &[MemoryEntry] {
        &self.entries
    }

    /// Entries held.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the bank holds nothing.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The first `n` entries as the model's memory (or propagated) tokens:
    /// embeddings `[1, n, d]` and normalised reference points `[1, n, 3]`.
    /// `None` when the bank is empty.
    pub fn tokens(
        &self,
        n: usize,
    ) -> candle_core::Result<Option<(candle_core::Tensor, candle_core::Tensor)>> {
        let take: Vec<&MemoryEntry> = self.entries.iter().take(n).collect();
        let Some(first) = take.first() else {
            return Ok(None);
        };
        let d = first.embedding.len();
        let emb: Vec<f32> = take
            .iter()
            .flat_map(|e| {
                e.embedding
                    .iter()
                    .copied()
                    .chain(std::iter::repeat(0.0))
                    .take(d)
            })
            .collect();
        let refs: Vec<f32> = take
            .iter()
            .flat_map(|e| super::pe::normalise(e.point_in_ego))
            .collect();
        let dev = candle_core::Device::Cpu;
        Ok(Some((
            candle_core::Tensor::from_vec(emb, (1, take.len(), d), &dev)?,
            candle_core::Tensor::from_vec(refs, (1, take.len(), 3), &dev)?,
        )))
    }
}
