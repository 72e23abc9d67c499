//! Deterministic seeds and ids from names: the same parts give the same
//! number on every machine, whatever the thread count or run.

/// The seed of a run, a loader, a benchmark and a gallery unless another is given.
pub const DEFAULT_SEED: u64 = 0;

/// A 64-bit hash of the parts (FNV-1a over the bytes with a separator after
/// each part, then the splitmix64 finaliser). Stable across releases: changing
/// it changes every generated dataset.
pub fn hash64(parts: &[&str]) -> u64 {
    hash64_with(FNV_BASIS, parts)
}

pub(crate) fn hash64_with(basis: u64, parts: &[&str]) -> u64 {
    let mut h = basis;
    for p in parts {
        h = fnv1a(h, p.as_bytes());
        h = fnv1a(h, &[0x1f]);
    }
    finalise(h)
}

/// FNV-1a's offset basis: the state before any byte.
pub(crate) const FNV_BASIS: u64 = 0xcbf2_9ce4_8422_2325;

/// FNV-1a state `h` after `bytes`.
pub(crate) fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// The splitmix64 finaliser, which spreads an FNV state's bits.
pub(crate) fn finalise(mut h: u64) -> u64 {
    h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    h ^ (h >> 31)
}

/// The seed of an epoch's draws: the run's seed itself in epoch 0, and a
/// hash of (seed, epoch) in every later one. The loader draws epoch `epoch`
/// with it and `generate --epoch` too, so `generate --seed S --epoch K`
/// writes exactly the pairs of the loader's epoch K (and plain
/// `generate --seed S` is epoch 0). Stable across releases.
pub fn epoch_draw_seed(seed: u64, epoch: u64) -> u64 {
    if epoch == 0 {
        seed
    } else {
        hash64(&[&seed.to_string(), &epoch.to_string(), "loader-draw"])
    }
}

/// A 32-hex-character token from names (two independent 64-bit hashes).
pub fn token32(parts: &[&str]) -> String {
    format!(
        "{:016x}{:016x}",
        hash64_with(FNV_BASIS, parts),
        hash64_with(0x8422_2325_cbf2_9ce4, parts)
    )
}
