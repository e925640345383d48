//! The run's fitness cache: a genome already evaluated (an elite's copy, a duplicate child, a
//! genome met again) is looked up instead of being evaluated again. Genomes are compared bit for
//! bit on their decoded genes, so the cache never confuses two different points (at worst it
//! re-evaluates `0.0` and `-0.0` separately). A genome sent out in the current batch is in the
//! cache as *pending*, so an equal genome later in the same batch waits for the same result.
//!
//! The hash is a fixed multiply-rotate (FxHash style) rather than std's SipHash: the keys are the
//! run's own genomes, so flooding is not a concern, and hashing was the GA's largest overhead.

use std::hash::{Hash, Hasher};

use hashbrown::HashTable;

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

/// Genome to fitness. Each genome has a slot, in the order it was first met: slots below
/// `fitness.len()` are known, the others are the requests of the batch now out, in order, so
/// completing a batch needs no hashing. The genes are kept once, in slot order, and the table
/// finds a slot by their hash: the entries since a slot (what a checkpoint adds to the last one)
/// are a slice, not a sort of the whole cache.
#[derive(Debug, Clone)]
pub struct FitnessCache<F = f64> {
    /// (hash, slot): the hash kept so that growing the table does not read the genes again.
    table: HashTable<(u64, usize)>,
    genes: Vec<GenesKey>,
    fitness: Vec<F>,
}

impl<F> Default for FitnessCache<F> {
    fn default() -> Self {
        FitnessCache {
            table: HashTable::new(),
            genes: Vec::new(),
            fitness: Vec::new(),
        }
    }
}

fn hash_of(key: &GenesKey) -> u64 {
    let mut hasher = FxHasher::default();
    key.hash(&mut hasher);
    hasher.finish()
}

impl<F: Clone> FitnessCache<F> {
    fn slot(&self, key: &GenesKey) -> Option<usize> {
        let (genes, hash) = (&self.genes, hash_of(key));
        self.table
            .find(hash, |&(h, slot)| h == hash && genes[slot] == *key)
            .map(|&(_, slot)| slot)
    }

    fn push(&mut self, key: GenesKey) {
        let (hash, slot) = (hash_of(&key), self.genes.len());
        self.genes.push(key);
        self.table.insert_unique(hash, (hash, slot), |&(h, _)| h);
    }

    /// Requests of the batch now out.
    fn pending(&self) -> usize {
        self.genes.len() - self.fitness.len()
    }

    pub fn get(&self, key: &GenesKey) -> Lookup<F> {
        match self.slot(key) {
            None => Lookup::Unknown,
            Some(slot) if slot < self.fitness.len() => Lookup::Known(self.fitness[slot].clone()),
            Some(slot) => Lookup::Pending(slot - self.fitness.len()),
        }
    }

    /// Records `key` as the next request of the batch; returns its index in the batch.
    pub fn reserve(&mut self, key: GenesKey) -> usize {
        let request = self.pending();
        self.push(key);
        request
    }

    /// The batch's fitness, one per reserved request, in order.
    pub fn complete(&mut self, fitness: impl IntoIterator<Item = F>) {
        let reserved = self.genes.len();
        self.fitness
            .extend(fitness.into_iter().take(self.pending()));
        // Fewer results than requests cannot happen (the archipelago checks the count); were it
        // to, the missing ones are forgotten rather than left pending for the next batch.
        for slot in self.fitness.len()..reserved {
            let hash = hash_of(&self.genes[slot]);
            if let Ok(entry) = self.table.find_entry(hash, |&(_, s)| s == slot) {
                entry.remove();
            }
        }
        self.genes.truncate(self.fitness.len());
    }

    /// Records a genome whose fitness is known from elsewhere (an immigrant from an island run
    /// by another process), unless it is known already; only between batches.
    pub fn insert_known(&mut self, genes: &[f64], fitness: F) {
        if self.pending() > 0 {
            return;
        }
        let key = GenesKey(genes.to_vec());
        if self.slot(&key).is_none() {
            self.push(key);
            self.fitness.push(fitness);
        }
    }

    /// The known genomes with their fitness from the `first`-th on (none if there are not that
    /// many), in the order they were first evaluated; from 0, all of them.
    pub fn entries_from(&self, first: usize) -> Vec<(Vec<f64>, F)> {
        let known = self.fitness.len();
        (self.genes[..known].iter().zip(&self.fitness))
            .skip(first)
            .map(|(key, fitness)| (key.0.clone(), fitness.clone()))
            .collect()
    }

    /// A cache holding `entries` (as returned by [`FitnessCache::entries_from`]).
    pub fn from_entries(entries: Vec<(Vec<f64>, F)>) -> FitnessCache<F> {
        let mut cache = FitnessCache::default();
        for (genes, fitness) in entries {
            cache.insert_known(&genes, fitness);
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

    #[test]
    fn entries_come_in_the_order_first_met_and_from_any_point() {
        let mut c = FitnessCache::default();
        c.insert_known(&[9.0], 0.5);
        for (round, genes) in [[[1.0], [2.0]], [[3.0], [1.0]]].into_iter().enumerate() {
            for g in genes {
                if c.get(&GenesKey(g.to_vec())) == Lookup::Unknown {
                    c.reserve(GenesKey(g.to_vec()));
                }
            }
            c.complete([round as f64 + 1.0, round as f64 + 2.0]);
        }
        let all = c.entries_from(0);
        assert_eq!(
            all,
            vec![
                (vec![9.0], 0.5),
                (vec![1.0], 1.0),
                (vec![2.0], 2.0),
                (vec![3.0], 2.0)
            ]
        );
        assert_eq!(c.entries_from(2), all[2..].to_vec());
        assert!(c.entries_from(9).is_empty());
        // A pending request is not an entry, and a batch that came back short forgets it.
        c.reserve(GenesKey(vec![4.0]));
        c.reserve(GenesKey(vec![5.0]));
        assert_eq!(c.entries_from(0).len(), 4);
        c.complete([7.0]);
        assert_eq!(c.get(&GenesKey(vec![4.0])), Lookup::Known(7.0));
        assert_eq!(c.get(&GenesKey(vec![5.0])), Lookup::Unknown);
        let copy = FitnessCache::from_entries(c.entries_from(0));
        assert_eq!(copy.entries_from(0), c.entries_from(0));
    }
}
