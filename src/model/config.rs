//! Model sizes.

/// Sizes of the Q-Former. `paper()` is the published configuration,
/// `demo()` a CPU-sized one for the training demo and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QFormerConfig {
    /// Token width.
    pub d_model: usize,
    /// Attention heads.
    pub n_heads: usize,
    /// Gated fusion blocks.
    pub n_layers: usize,
    /// Learnable carrier queries (projected to the language model).
    pub n_carrier: usize,
    /// Learnable instance queries (detection).
    pub n_instance: usize,
    /// Queries propagated from the memory bank.
    pub n_propagated: usize,
    /// Memory tokens appended to the self-attention keys and values.
    pub n_memory: usize,
    /// Hidden width of each block's feed-forward network.
    pub ffn_dim: usize,
    /// Detection classes (the 10 nuScenes classes).
    pub n_classes: usize,
    /// Width of the language model the carrier tokens are projected to.
    pub llm_dim: usize,
    /// Sine frequencies per coordinate in the positional encoding.
    pub pe_freqs: usize,
    /// Depth bins of the image-key frustum (PETR style).
    pub depth_bins: usize,
}

impl QFormerConfig {
    /// The published configuration.
    pub fn paper() -> Self {
        QFormerConfig {
            d_model: 256,
            n_heads: 8,
            n_layers: 6,
            n_carrier: 256,
            n_instance: 600,
            n_propagated: 300,
            n_memory: 600,
            ffn_dim: 2048,
            n_classes: 10,
            llm_dim: 4096,
            pe_freqs: 32,
            depth_bins: 16,
        }
    }

    /// A CPU-sized configuration for the training demo and tests.
    pub fn demo() -> Self {
        QFormerConfig {
            d_model: 32,
            n_heads: 4,
            n_layers: 2,
            n_carrier: 8,
            n_instance: 24,
            n_propagated: 8,
            n_memory: 16,
            ffn_dim: 64,
            n_classes: 10,
            llm_dim: 48,
            pe_freqs: 4,
            depth_bins: 4,
        }
    }

    /// `d_model / n_heads`.
    pub fn head_dim(&self) -> usize {
        self.d_model / self.n_heads
    }

    /// The sizes' rules, as one message: every size but the optional token
    /// counts (`n_instance`, `n_propagated`, `n_memory`) at least 1, and
    /// `d_model` a multiple of `n_heads` (each head takes an equal slice).
    pub fn check(&self) -> Result<(), String> {
        let sizes = [
            ("d_model", self.d_model),
            ("n_heads", self.n_heads),
            ("n_layers", self.n_layers),
            ("n_carrier", self.n_carrier),
            ("ffn_dim", self.ffn_dim),
            ("n_classes", self.n_classes),
            ("llm_dim", self.llm_dim),
            ("pe_freqs", self.pe_freqs),
            ("depth_bins", self.depth_bins),
        ];
        if let Some((name, _)) = sizes.iter().find(|(_, v)| *v == 0) {
            return Err(format!("QFormerConfig {name} 0: expected at least 1"));
        }
        if !self.d_model.is_multiple_of(self.n_heads) {
            return Err(format!(
                "QFormerConfig d_model {} with n_heads {}: d_model must be a multiple of n_heads \
                 (each head takes d_model / n_heads of every token)",
                self.d_model, self.n_heads
            ));
        }
        Ok(())
    }
}
