//! A fast hasher with a fixed seed for the crate's integer-keyed maps (edge keys, vertex and
//! triangle indices, grid cells).
//!
//! The standard SipHash with a random seed costs tens of nanoseconds per lookup. That showed in
//! the profiles of the path searches and mesh edits, which look up mesh edges all the time. The
//! keys here are not attacker-chosen, so the multiplicative mix of rustc's `FxHasher` suffices.
//! Its fixed seed also makes the iteration order the same in every run. No result depends on
//! that order, but it rules one source of nondeterminism out.

use std::collections::{HashMap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};

/// The `FxHasher` mix: rotate, xor in the next word, multiply by a large odd constant.
#[derive(Debug, Default, Clone, Copy)]
pub struct IntHasher(u64);

const SEED: u64 = 0x51_7c_c1_b7_27_22_0a_95;

impl IntHasher {
    #[inline]
    fn add(&mut self, word: u64) {
        self.0 = (self.0.rotate_left(5) ^ word).wrapping_mul(SEED);
    }
}

impl Hasher for IntHasher {
    #[inline]
    fn finish(&self) -> u64 {
        self.0
    }

    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.add(u64::from_le_bytes(word));
        }
    }

    #[inline]
    fn write_u8(&mut self, x: u8) {
        self.add(u64::from(x));
    }

    #[inline]
    fn write_u32(&mut self, x: u32) {
        self.add(u64::from(x));
    }

    #[inline]
    fn write_u64(&mut self, x: u64) {
        self.add(x);
    }

    #[inline]
    fn write_i64(&mut self, x: i64) {
        self.add(x as u64);
    }

    #[inline]
    fn write_usize(&mut self, x: usize) {
        self.add(x as u64);
    }
}

/// A `HashMap` with [`IntHasher`].
pub type FastMap<K, V> = HashMap<K, V, BuildHasherDefault<IntHasher>>;
/// A `HashSet` with [`IntHasher`].
pub type FastSet<K> = HashSet<K, BuildHasherDefault<IntHasher>>;

#[cfg(test)]
mod tests {
    use super::*;
    use std::hash::{BuildHasher, Hash};

    fn hash_of<T: Hash>(x: &T) -> u64 {
        BuildHasherDefault::<IntHasher>::default().hash_one(x)
    }

    #[test]
    fn equal_keys_hash_equal_and_nearby_keys_spread() {
        assert_eq!(hash_of(&(3u32, 7u32)), hash_of(&(3u32, 7u32)));
        // Consecutive edge keys must spread over the top bits (hashbrown's control bytes) about
        // as well as random hashes, which fill 4096 · (1 − 1/e) ≈ 2589 of 4096 buckets.
        let buckets: FastSet<u64> = (0..4096u64)
            .map(|k| hash_of(&(k << 32 | 1)) >> 52)
            .collect();
        assert!(
            buckets.len() > 2400,
            "{} distinct top-12-bit buckets",
            buckets.len()
        );
        let mut m: FastMap<u64, u32> = FastMap::default();
        for k in 0..10_000u64 {
            m.insert(k * 0x1_0000_0001, k as u32);
        }
        assert!((0..10_000u64).all(|k| m[&(k * 0x1_0000_0001)] == k as u32));
    }
}
