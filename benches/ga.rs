//! GA overhead: a whole 4 x 20 x 100 run on a trivial objective, evaluated in the calling thread,
//! so the time is the GA's own (breeding, cache, records, migration) per individual.
fn main() {}
