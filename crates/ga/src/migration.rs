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

pub use super::policies::{EmigrantPolicy, ReplacementPolicy};

use super::island::{Island, Member};
use super::selection::ranked;
use super::topology::Topology;
use rand::Rng;
use serde::{Deserialize, Serialize};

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

/// The emigrants one island sends at one migration: copies of its members as they were at the
/// boundary, with their index there and their fitness. This is what crosses between processes
/// when islands are spread over several coordinators.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Emigrants {
    /// The source island.
    pub island: u32,
    /// The generation at whose end they leave.
    pub generation: u64,
    /// (index in the source island, the member), in the order the policy chose them.
    pub members: Vec<(usize, Member)>,
    /// For a run of several objectives, per member: its further objectives then its violation,
    /// the member's `fitness` holding its first objective (an evaluation as it travels between
    /// processes, [`crate::problem::Problem::evaluate_values`]); empty for one objective.
    pub further: Vec<Vec<f64>>,
}

/// Moves emigrants between this process's islands and those of other processes of the same run.
/// The GA calls it at every migration and does no I/O itself; the bus layer implements it.
pub trait MigrantExchange {
    /// `outgoing` are the emigrants of the hosted islands that send to an island hosted
    /// elsewhere, at the migration at the end of `generation`; the result holds emigrants of
    /// islands listed in `needed` (a synchronous exchange returns exactly one per needed island,
    /// of this `generation`; an asynchronous one whatever has arrived). An error stops the run.
    fn exchange(
        &mut self,
        generation: u64,
        outgoing: &[Emigrants],
        needed: &[u32],
    ) -> Result<Vec<Emigrants>, ExchangeError>;
}

/// Why the exchange of migrants with the other processes failed; the run stops with it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ExchangeError(pub String);

/// The exchange of a process that hosts every island: nothing to send, nothing arrives.
pub struct NoExchange;

impl MigrantExchange for NoExchange {
    fn exchange(
        &mut self,
        _: u64,
        _: &[Emigrants],
        _: &[u32],
    ) -> Result<Vec<Emigrants>, ExchangeError> {
        Ok(Vec::new())
    }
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
            .map(|island| self.emigrants_of(island, topology))
            .collect();
        let mut moves = Vec::new();
        for (to, island) in islands.iter_mut().enumerate() {
            let incoming = topology
                .sources(to)
                .into_iter()
                .map(|from| (from as u32, chosen[from].as_slice()));
            moves.extend(self.immigrate(island, incoming));
        }
        moves.sort_by_key(|m| (m.from, m.to));
        moves
    }

    /// The members `island` sends at a migration (none if it sends to no island). Draws only
    /// from the island's own stream, so it does not matter where the other islands live.
    pub fn emigrants_of(&self, island: &mut Island, topology: &Topology) -> Vec<(usize, Member)> {
        if self.migrants == 0 || topology.destinations(island.index() as usize).is_empty() {
            return Vec::new();
        }
        let picks = self.choose_emigrants(island);
        picks
            .into_iter()
            .map(|e| (e, island.members()[e].clone()))
            .collect()
    }

    /// Takes the emigrants of `sources` (source island, its emigrants; in increasing source
    /// order) into `island`; returns the moves, in source order. Draws only from the island's
    /// own stream.
    pub fn immigrate<'a>(
        &self,
        island: &mut Island,
        sources: impl IntoIterator<Item = (u32, &'a [(usize, Member)])>,
    ) -> Vec<Move> {
        let to = island.index();
        let mut incoming: Vec<(u32, usize, &Member)> = Vec::new();
        for (from, emigrants) in sources {
            for (e, member) in emigrants {
                incoming.push((from, *e, member));
            }
        }
        if incoming.is_empty() {
            return Vec::new();
        }
        // Best first (stable: ties keep source order), so that a cap keeps the best.
        incoming.sort_by(|a, b| a.2.fitness.total_cmp(&b.2.fitness));
        let places = self.replace(island, incoming.iter().map(|m| m.2.fitness));
        let mut moves = Vec::with_capacity(incoming.len());
        for ((from, e, member), place) in incoming.into_iter().zip(places) {
            moves.push(Move {
                from,
                to,
                emigrant: e,
                replaced: place,
                genes: member.genes.clone(),
                fitness: member.fitness,
            });
            if let Some(p) = place {
                island.members_mut()[p] = member.clone();
            }
        }
        moves.sort_by_key(|m| m.from);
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
