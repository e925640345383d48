//! Migration between islands at a generation boundary: every island chooses its emigrants (the
//! `m` best, `m` at random, or `m` tournament winners; copies, the island keeps them), then every
//! island takes in the emigrants of the islands that send to it (in increasing source order),
//! replacing its worst members, random members, or its worst members only where an immigrant is
//! better. All choices come from the islands' own random streams, in island order, so migration
//! is deterministic. Immigrants bring their fitness: nothing is evaluated again.
//!
//! The island's best members are protected: an island never gives up its `max(elitism, 1)` best
//! to immigrants, so with elitism the best never gets worse. If more immigrants arrive than there
//! are unprotected places, the best of them are kept.

use super::island::{Island, Member};
use super::selection::ranked;
use super::topology::Topology;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Which members leave.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EmigrantPolicy {
    Best,
    Random,
    /// Each emigrant is the winner of a tournament of `size` among the members not yet chosen.
    Tournament {
        size: usize,
    },
}

/// Which members the immigrants replace.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ReplacementPolicy {
    Worst,
    Random,
    /// The worst, one by one, only while the immigrant is strictly better.
    IfBetter,
}

/// One migrant's journey, for records and tests.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Move {
    pub from: u32,
    pub to: u32,
    /// Its index in the source island.
    pub emigrant: usize,
    /// The index it took in the destination, or `None` if it was turned away.
    pub replaced: Option<usize>,
    pub genes: Vec<f64>,
    pub fitness: f64,
}

/// The migration settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Migration {
    pub migrants: usize,
    pub emigrants: EmigrantPolicy,
    pub replacement: ReplacementPolicy,
    /// Members of each island that immigrants never replace.
    pub protected: usize,
}

impl Migration {
    /// Migrates along `topology`; returns every move, in source order, then destination order.
    pub fn migrate(&self, islands: &mut [Island], topology: &Topology) -> Vec<Move> {
        if self.migrants == 0 {
            return Vec::new();
        }
        // Emigrants first, copied from the populations as they were at the boundary (before any
        // island takes immigrants in).
        let chosen: Vec<Vec<(usize, Member)>> = islands
            .iter_mut()
            .enumerate()
            .map(|(i, island)| {
                if topology.destinations(i).is_empty() {
                    Vec::new()
                } else {
                    let picks = self.choose_emigrants(island);
                    picks
                        .into_iter()
                        .map(|e| (e, island.members()[e].clone()))
                        .collect()
                }
            })
            .collect();
        let mut moves = Vec::new();
        for (to, island) in islands.iter_mut().enumerate() {
            let mut incoming: Vec<(usize, usize, Member)> = Vec::new();
            for from in topology.sources(to) {
                for (e, member) in &chosen[from] {
                    incoming.push((from, *e, member.clone()));
                }
            }
            if incoming.is_empty() {
                continue;
            }
            // Best first (stable: ties keep source order), so that a cap keeps the best.
            incoming.sort_by(|a, b| a.2.fitness.total_cmp(&b.2.fitness));
            let places = self.replace(island, incoming.iter().map(|m| m.2.fitness));
            for ((from, e, member), place) in incoming.into_iter().zip(places) {
                moves.push(Move {
                    from: from as u32,
                    to: to as u32,
                    emigrant: e,
                    replaced: place,
                    genes: member.genes.clone(),
                    fitness: member.fitness,
                });
                if let Some(p) = place {
                    island.members_mut()[p] = member;
                }
            }
        }
        moves.sort_by_key(|m| (m.from, m.to));
        moves
    }

    fn choose_emigrants(&self, island: &mut Island) -> Vec<usize> {
        let n = island.members().len();
        let m = self.migrants.min(n);
        match self.emigrants {
            EmigrantPolicy::Best => ranked(&island.fitness()).into_iter().take(m).collect(),
            EmigrantPolicy::Random => rand::seq::index::sample(island.rng(), n, m).into_vec(),
            EmigrantPolicy::Tournament { size } => {
                let fitness = island.fitness();
                let mut left: Vec<usize> = (0..n).collect();
                let mut out = Vec::with_capacity(m);
                for _ in 0..m {
                    let rng = island.rng();
                    let mut best = rng.random_range(0..left.len());
                    for _ in 1..size {
                        let c = rng.random_range(0..left.len());
                        if fitness[left[c]].total_cmp(&fitness[left[best]]).is_lt() {
                            best = c;
                        }
                    }
                    out.push(left.swap_remove(best));
                }
                out
            }
        }
    }

    /// The place each immigrant (best first) takes in `island`, or `None`.
    fn replace(
        &self,
        island: &mut Island,
        immigrants: impl Iterator<Item = f64>,
    ) -> Vec<Option<usize>> {
        let order = ranked(&island.fitness()); // best first
        let protected = self.protected.max(1).min(order.len());
        let mut open: Vec<usize> = order[protected..].to_vec(); // worst last
        match self.replacement {
            ReplacementPolicy::Worst => immigrants.map(|_| open.pop()).collect(),
            ReplacementPolicy::Random => {
                let rng = island.rng();
                immigrants
                    .map(|_| {
                        (!open.is_empty())
                            .then(|| open.swap_remove(rng.random_range(0..open.len())))
                    })
                    .collect()
            }
            ReplacementPolicy::IfBetter => {
                let fitness = island.fitness();
                immigrants
                    .map(|f| match open.last() {
                        Some(&w) if f < fitness[w] => open.pop(),
                        _ => None,
                    })
                    .collect()
            }
        }
    }
}
