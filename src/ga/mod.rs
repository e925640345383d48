//! The genetic algorithm, without I/O: encodings, operators, islands, topologies and migration.
//! It hands out batches of genomes and takes back their fitness through [`evaluate`]; it does not
//! know who computed them. With a seed it is deterministic.

pub mod evaluate;
