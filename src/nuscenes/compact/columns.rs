//! The column primitives of the compact tables: string arenas, the open-
//! addressing token index, and the fast token hasher.

use std::sync::OnceLock;

/// "No record" in a position column.
pub(crate) const NONE: u32 = u32::MAX;

/// Strings end to end in one buffer.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub(crate) struct StrColumn {
    pub(crate) text: String,
    pub(crate) ends: Vec<u64>,
}

impl StrColumn {
    pub(crate) fn push(&mut self, s: &str) {
        self.text.push_str(s);
        self.ends.push(self.text.len() as u64);
    }
    pub(crate) fn get(&self, i: usize) -> &str {
        let start = if i == 0 { 0 } else { self.ends[i - 1] as usize };
        let end = self.ends[i] as usize;
        self.text.get(start..end).unwrap_or_default()
    }
    pub(crate) fn len(&self) -> usize {
        self.ends.len()
    }
    pub(crate) fn reserve(&mut self, n: usize, bytes_each: usize) {
        self.ends.reserve(n);
        self.text.reserve(n * bytes_each);
    }
    /// Check that the ends are in order, inside the text, and on char boundaries.
    pub(crate) fn is_consistent(&self) -> bool {
        let mut prev = 0u64;
        self.ends.iter().all(|&e| {
            let ok = e >= prev
                && (e as usize) <= self.text.len()
                && self.text.is_char_boundary(e as usize);
            prev = e;
            ok
        })
    }
}

/// An open-addressing hash index from token to position.
#[derive(Debug, Clone)]
pub(crate) struct TokenIndex {
    slots: Vec<u32>,
    shift: u32,
}

fn hash(s: &[u8]) -> u64 {
    let mut h = s.len() as u64;
    for chunk in s.chunks(8) {
        let mut w = [0u8; 8];
        w[..chunk.len()].copy_from_slice(chunk);
        h = (h.rotate_left(5) ^ u64::from_le_bytes(w)).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
    h ^ (h >> 29)
}

impl TokenIndex {
    /// Index `tokens`; `Err((i, first))` when token `i` repeats token `first`.
    pub(crate) fn build(tokens: &StrColumn) -> Result<Self, (usize, usize)> {
        let n = tokens.len();
        let bits = (2 * n.max(1)).next_power_of_two().trailing_zeros().max(1);
        let mut slots = vec![NONE; 1usize << bits];
        let shift = 64 - bits;
        let mask = slots.len() - 1;
        for i in 0..n {
            let s = tokens.get(i);
            let mut at = (hash(s.as_bytes()) >> shift) as usize;
            loop {
                match slots[at] {
                    NONE => {
                        slots[at] = i as u32;
                        break;
                    }
                    j if tokens.get(j as usize) == s => return Err((i, j as usize)),
                    _ => at = (at + 1) & mask,
                }
            }
        }
        Ok(TokenIndex { slots, shift })
    }

    pub(crate) fn find(&self, tokens: &StrColumn, s: &str) -> Option<usize> {
        let mask = self.slots.len() - 1;
        let mut at = (hash(s.as_bytes()) >> self.shift) as usize;
        loop {
            match self.slots[at] {
                NONE => return None,
                j if tokens.get(j as usize) == s => return Some(j as usize),
                _ => at = (at + 1) & mask,
            }
        }
    }
}

/// Tokens of a compact table and their index.
#[derive(Debug, Default)]
pub(crate) struct Tokens {
    pub(crate) column: StrColumn,
    index: OnceLock<TokenIndex>,
}

impl Tokens {
    pub(crate) fn new(column: StrColumn) -> Self {
        Tokens {
            column,
            index: OnceLock::new(),
        }
    }
    /// Build the index now, failing on a repeated token.
    pub(crate) fn index_now(&self) -> Result<(), (usize, usize)> {
        if self.index.get().is_none() {
            let index = TokenIndex::build(&self.column)?;
            let _ = self.index.set(index);
        }
        Ok(())
    }
    pub(crate) fn find(&self, s: &str) -> Option<usize> {
        let index = self.index.get_or_init(|| {
            // Tokens were checked unique when the table was first read.
            TokenIndex::build(&self.column).unwrap_or_else(|_| TokenIndex {
                slots: vec![NONE; 2],
                shift: 63,
            })
        });
        index.find(&self.column, s)
    }
}

/// A fast hasher for token strings (the std SipHash is built for untrusted
/// keys; table tokens are data we index, at millions of lookups per load).
#[derive(Default, Clone, Copy)]
pub(crate) struct TokenHasher(u64);

impl std::hash::Hasher for TokenHasher {
    fn write(&mut self, bytes: &[u8]) {
        self.0 = (self.0.rotate_left(7) ^ hash(bytes)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

pub(crate) type TokenHashBuilder = std::hash::BuildHasherDefault<TokenHasher>;
