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
        self.0.len() == other.0.len()
            && self
                .0
                .iter()
                .zip(&other.0)
                .all(|(a, b)| a.to_bits() == b.to_bits())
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

/// What the cache knows of a genome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lookup<F = f64> {
    Known(F),
    /// Request `index` of the batch now out will give it.
    Pending(usize),
    Unknown,
}

/// Genome to fitness. Each genome has a slot: slots below `fitness.len()` are known, the others
/// are the requests of the batch now out, in order, so completing a batch needs no hashing.
#[derive(Debug, Clone)]
pub struct FitnessCache<F = f64> {
    map: HashMap<GenesKey, usize, BuildHasherDefault<FxHasher>>,
    fitness: Vec<F>,
    pending: usize,
}

impl<F> Default for FitnessCache<F> {
    fn default() -> Self {
        FitnessCache {
            map: HashMap::default(),
            fitness: Vec::new(),
            pending: 0,
        }
    }
}

impl<F: Clone> FitnessCache<F> {
    pub fn get(&self, key: &GenesKey) -> Lookup<F> {
        match self.map.get(key) {
            None => Lookup::Unknown,
            Some(&slot) if slot < self.fitness.len() => Lookup::Known(self.fitness[slot].clone()),
            Some(&slot) => Lookup::Pending(slot - self.fitness.len()),
        }
    }

    /// Records `key` as the next request of the batch; returns its index in the batch.
    pub fn reserve(&mut self, key: GenesKey) -> usize {
        let request = self.pending;
        self.map.insert(key, self.fitness.len() + request);
        self.pending += 1;
        request
    }

    /// The batch's fitness, one per reserved request, in order.
    pub fn complete(&mut self, fitness: impl IntoIterator<Item = F>) {
        let start = self.fitness.len();
        self.fitness.extend(fitness.into_iter().take(self.pending));
        // Fewer results than requests cannot happen (the archipelago checks the count); were it
        // to, the missing ones would stay unknown rather than take a wrong slot.
        self.fitness.truncate(start + self.pending);
        self.pending = 0;
    }

    /// Records a genome whose fitness is known from elsewhere (an immigrant from an island run
    /// by another process), unless it is known already; only between batches.
    pub fn insert_known(&mut self, genes: &[f64], fitness: F) {
        if self.pending > 0 {
            return;
        }
        let key = GenesKey(genes.to_vec());
        if !self.map.contains_key(&key) {
            self.map.insert(key, self.fitness.len());
            self.fitness.push(fitness);
        }
    }

    /// Every known genome with its fitness, in the order they were first evaluated.
    pub fn entries(&self) -> Vec<(Vec<f64>, F)> {
        let mut known: Vec<(usize, &GenesKey)> = self
            .map
            .iter()
            .filter(|(_, &slot)| slot < self.fitness.len())
            .map(|(k, &slot)| (slot, k))
            .collect();
        known.sort_unstable_by_key(|(slot, _)| *slot);
        known
            .into_iter()
            .map(|(slot, k)| (k.0.clone(), self.fitness[slot].clone()))
            .collect()
    }

    /// A cache holding `entries` (as returned by [`FitnessCache::entries`]).
    pub fn from_entries(entries: Vec<(Vec<f64>, F)>) -> FitnessCache<F> {
        let mut cache = FitnessCache::default();
        for (genes, fitness) in entries {
            cache.map.insert(GenesKey(genes), cache.fitness.len());
            cache.fitness.push(fitness);
        }
        cache
    }

    /// Genomes with a known fitness.
    pub fn len(&self) -> usize {
        self.fitness.len()
    }

    pub fn is_empty(&self) -> bool {
        self.fitness.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_compare_bits_and_batches_resolve() {
        let mut c = FitnessCache::default();
        assert_eq!(c.reserve(GenesKey(vec![1.0, 0.0])), 0);
        assert_eq!(c.reserve(GenesKey(vec![2.0, 0.0])), 1);
        assert_eq!(c.get(&GenesKey(vec![2.0, 0.0])), Lookup::Pending(1));
        c.complete([3.0, 4.0]);
        assert_eq!(c.get(&GenesKey(vec![1.0, 0.0])), Lookup::Known(3.0));
        assert_eq!(c.get(&GenesKey(vec![2.0, 0.0])), Lookup::Known(4.0));
        assert_eq!(c.get(&GenesKey(vec![1.0, -0.0])), Lookup::Unknown);
        assert_eq!(c.get(&GenesKey(vec![1.0])), Lookup::Unknown);
        assert_eq!(c.reserve(GenesKey(vec![5.0])), 0);
        assert_eq!(c.get(&GenesKey(vec![5.0])), Lookup::Pending(0));
        assert_eq!(c.len(), 2);
    }
}
