//! The run's fitness cache: a genome already evaluated (an elite's copy, a duplicate child, a
//! genome met again) is looked up instead of being evaluated again. Genomes are compared bit for
//! bit on their decoded genes, so the cache never confuses two different points (at worst it
//! re-evaluates `0.0` and `-0.0` separately). A genome sent out in the current batch is in the
//! cache as *pending*, so an equal genome later in the same batch waits for the same result.
//!
//! The hash is a fixed multiply-rotate (FxHash style) rather than std's SipHash: the keys are the
//! run's own genomes, so flooding is not a concern, and hashing was the GA's largest overhead.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hash, Hasher};

/// Decoded genes compared and hashed by their bits.
#[derive(Debug, Clone)]
pub struct GenesKey(pub Vec<f64>);

impl PartialEq for GenesKey {
    fn eq(&self, other: &Self) -> bool {
        self.0.len() == other.0.len() && self.0.iter().zip(&other.0).all(|(a, b)| a.to_bits() == b.to_bits())
    }
}

impl Eq for GenesKey {}

impl Hash for GenesKey {
    fn hash<H: Hasher>(&self, state: &mut H) {
        for g in &self.0 {
            state.write_u64(g.to_bits());
        }
    }
}

/// FxHash's word step.
#[derive(Default, Clone, Copy)]
pub struct FxHasher(u64);

impl Hasher for FxHasher {
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(word));
        }
    }

    fn write_u64(&mut self, word: u64) {
        self.0 = (self.0.rotate_left(5) ^ word).wrapping_mul(0x517c_c1b7_2722_0a95);
    }

    fn finish(&self) -> u64 {
        self.0
    }
}

/// Where a cached genome's fitness is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Entry {
    Known(f64),
    /// Request `index` of the batch now out.
    Pending(usize),
}

/// Genome to fitness (or to the pending request that will give it).
#[derive(Debug, Clone, Default)]
pub struct FitnessCache {
    map: HashMap<GenesKey, Entry, BuildHasherDefault<FxHasher>>,
}

impl FitnessCache {
    pub fn get(&self, key: &GenesKey) -> Option<Entry> {
        self.map.get(key).copied()
    }

    pub fn insert(&mut self, key: GenesKey, entry: Entry) {
        self.map.insert(key, entry);
    }

    /// Genomes stored.
    pub fn len(&self) -> usize {
        self.map.len()
    }

    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_compare_bits() {
        let mut c = FitnessCache::default();
        c.insert(GenesKey(vec![1.0, 0.0]), Entry::Known(3.0));
        assert_eq!(c.get(&GenesKey(vec![1.0, 0.0])), Some(Entry::Known(3.0)));
        assert_eq!(c.get(&GenesKey(vec![1.0, -0.0])), None);
        assert_eq!(c.get(&GenesKey(vec![1.0])), None);
        assert_eq!(c.len(), 1);
    }
}
