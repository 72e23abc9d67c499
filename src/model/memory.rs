//! The memory bank of propagated instances (StreamPETR style): each frame
//! keeps its top-k instances by score, newest frames first, up to a capacity
//! (the oldest fall out); entries are moved into the current ego frame as the
//! ego moves, and a new scene clears the bank.

use nalgebra::{Isometry3, Point3};

/// One remembered instance.
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryEntry {
    pub embedding: Vec<f32>,
    /// Its reference point in the CURRENT ego frame, metres.
    pub point_in_ego: [f64; 3],
    pub score: f32,
    pub timestamp_us: i64,
}

#[derive(Debug, Clone)]
pub struct MemoryBank {
    capacity: usize,
    scene: Option<String>,
    /// Newest first.
    entries: Vec<MemoryEntry>,
}

impl MemoryBank {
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

    pub fn len(&self) -> usize {
        self.entries.len()
    }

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
