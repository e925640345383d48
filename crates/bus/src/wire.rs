//! Versioned wire messages: serde structs encoded with bincode 2 under a size limit.
//!
//! Every message starts with [`PROTOCOL_VERSION`] so that a peer of another version is told apart
//! from garbage, and carries the run id so that two runs sharing a router cannot mix. Work and
//! results also carry the content hash of the problem spec: an evaluator never computes a fitness
//! for a model other than the coordinator's. A work reply carries the holder's secret ticket and
//! every result batch a MAC keyed with it ([`results_mac`]), so that only the session that received
//! a lease can answer for it. Decoding never panics, refuses more than
//! [`MAX_MESSAGE_BYTES`], refuses trailing bytes, and holds at most about 1 MiB plus 32 times
//! the message's size whatever its length prefixes claim (`tests/wire_fuzz.rs`).

use serde::{de::DeserializeOwned, Deserialize, Serialize};

use dlga_ga::evaluate::EvalRequest;

/// Bumped whenever a message layout changes (2: refusals are [`Refusal`] messages, not text;
/// 3: work replies carry the holder's ticket, results its MAC and the items given back, requests
/// the evaluator's capacity and host, and refusals name a missing token or an untrusted evaluator;
/// 4: a result carries the further objectives and the constraint violation of a problem of several
/// objectives).
pub const PROTOCOL_VERSION: u16 = 6;

/// Upper bound of one encoded message (a work batch of a few thousand genomes fits easily, and a
/// project TOML is far smaller); anything larger is refused before it is decoded.
pub const MAX_MESSAGE_BYTES: usize = 16 << 20;

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_MESSAGE_BYTES>()
}

/// Stable 64-bit FNV-1a hash of the spec text: the same text gives the same hash on every
/// machine and Rust version, which `std`'s `DefaultHasher` does not promise.
pub fn spec_hash(text: &str) -> u64 {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for byte in text.as_bytes() {
        hash ^= u64::from(*byte);
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
    }
    hash
}

/// Why bytes from the network were refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    #[error("message of {0} bytes is larger than the limit of {MAX_MESSAGE_BYTES}")]
    TooLarge(usize),
    #[error("protocol version {found}, expected {PROTOCOL_VERSION}: run the same dlga version on coordinator and evaluators")]
    WrongVersion { found: u16 },
    #[error("malformed message: {0}")]
    Malformed(String),
    #[error("message is for run {found:?}, this is run {expected:?}")]
    WrongRun { found: String, expected: String },
    #[error("message is for problem spec {found:016x}, expected {expected:016x}")]
    WrongSpec { found: u64, expected: u64 },
    #[error("genome has {found} genes, the problem has {expected} variables")]
    WrongDimension { found: usize, expected: usize },
    #[error("could not encode message: {0}")]
    Encode(String),
}

/// The common first fields of every message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub version: u16,
    pub run_id: String,
}

impl Header {
    pub fn new(run_id: &str) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            run_id: run_id.to_string(),
        }
    }

    /// Refuses a message of another run (the version was checked while decoding).
    pub fn check_run(&self, run_id: &str) -> Result<(), WireError> {
        if self.run_id == run_id {
            Ok(())
        } else {
            Err(WireError::WrongRun {
                found: self.run_id.clone(),
                expected: run_id.to_string(),
            })
        }
    }
}

/// An evaluator asks for up to `max_items` items (payload of a query on the work key).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorkRequest {
    pub header: Header,
    pub evaluator: String,
    pub max_items: u32,
    /// The evaluator's worker threads (for the coordinator's figures only).
    pub threads: u32,
    /// Items it holds at most (threads x prefetch): the coordinator never leases it more.
    pub capacity: u32,
    /// The host it runs on, as it says (for the log and the status only; nothing checks it).
    pub host: String,
    /// Items one of its threads evaluates together (the problem's batch size, 1 before it knows
    /// the problem): the coordinator leases whole multiples of it while the queue allows, so
    /// that designs stepped together in lanes come in full groups.
    pub grain: u32,
    /// Result batches the node held when it asked, each encoded as it would be published on the
    /// results key (with its own MAC): one message instead of two, and the coordinator takes
    /// them in before it sizes the lease, so that it counts what the node really holds.
    pub results: Vec<Vec<u8>>,
}

/// The key of one individual: results are matched, and duplicates dropped, by it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ItemKey {
    pub island: u32,
    pub generation: u64,
    pub index: u32,
}

impl ItemKey {
    pub fn of(request: &EvalRequest) -> Self {
        Self {
            island: request.island,
            generation: request.generation,
            index: request.index,
        }
    }
}

/// One individual to evaluate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorkItem {
    pub key: ItemKey,
    pub genes: Vec<f64>,
}

/// The coordinator's reply to a [`WorkRequest`]; `items` may be empty (no work right now).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorkBatch {
    pub header: Header,
    pub spec_hash: u64,
    /// The requester's secret for this run: the key of the MAC its results must carry. A reply
    /// goes only to the session that asked, so another session cannot answer for these items.
    pub ticket: u128,
    pub items: Vec<WorkItem>,
}

/// One fitness; NaN or an infinity means the evaluation failed (the GA penalises it). For a
/// problem of several objectives `fitness` is the first and `extra` the others, then the
/// constraint violation ([`dlga_ga::problem::Problem::evaluate_values`]); empty otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultItem {
    pub key: ItemKey,
    pub fitness: f64,
    pub extra: Vec<f64>,
}

/// Fitness values published by an evaluator on the results key.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultBatch {
    pub header: Header,
    pub spec_hash: u64,
    pub evaluator: String,
    pub results: Vec<ResultItem>,
    /// Items leased to it that it cannot compute (their spec does not build here): the
    /// coordinator gives them to others at once.
    pub declined: Vec<ItemKey>,
    /// [`results_mac`] of this batch under the ticket of the work it answers.
    pub mac: u64,
}

impl ResultBatch {
    /// The MAC this batch must carry under `ticket`.
    pub fn expected_mac(&self, ticket: u128) -> u64 {
        results_mac(
            ticket,
            self.spec_hash,
            &self.evaluator,
            &self.results,
            &self.declined,
        )
    }
}

/// SipHash-2-4, keyed with the holder's ticket, of everything a result batch claims: without the
/// ticket no other batch can be made to pass, and one seen on the wire can only be replayed as it
/// is (then its items are duplicates).
pub fn results_mac(
    ticket: u128,
    spec_hash: u64,
    evaluator: &str,
    results: &[ResultItem],
    declined: &[ItemKey],
) -> u64 {
    use std::hash::Hasher;
    let mut mac = siphasher::sip::SipHasher24::new_with_key(&ticket.to_le_bytes());
    mac.write_u64(spec_hash);
    mac.write_usize(evaluator.len());
    mac.write(evaluator.as_bytes());
    let key = |mac: &mut siphasher::sip::SipHasher24, k: &ItemKey| {
        mac.write_u32(k.island);
        mac.write_u64(k.generation);
        mac.write_u32(k.index);
    };
    mac.write_usize(results.len());
    for r in results {
        key(&mut mac, &r.key);
        mac.write_u64(r.fitness.to_bits());
        mac.write_usize(r.extra.len());
        for x in &r.extra {
            mac.write_u64(x.to_bits());
        }
    }
    mac.write_usize(declined.len());
    for k in declined {
        key(&mut mac, k);
    }
    mac.finish()
}

/// The coordinator's reply on the spec key: the project TOML text and its hash.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpecReply {
    pub header: Header,
    pub spec_hash: u64,
    pub text: String,
}

impl SpecReply {
    /// Refuses a spec whose text does not hash to the hash it claims, or not the one wanted.
    pub fn check(&self, run_id: &str, wanted: u64) -> Result<(), WireError> {
        self.header.check_run(run_id)?;
        let actual = spec_hash(&self.text);
        for found in [self.spec_hash, actual] {
            if found != wanted {
                return Err(WireError::WrongSpec {
                    found,
                    expected: wanted,
                });
            }
        }
        Ok(())
    }
}

/// Why a coordinator will not serve a work request. Only a permanent reason may end an
/// evaluator; an unknown reason (from a newer coordinator) does not decode and counts as transient.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RefusalReason {
    /// The request was of another protocol version; `coordinator` is the coordinator's.
    ProtocolVersion { coordinator: u16 },
    /// Not now (the coordinator is busy or shutting down): ask again later.
    Unavailable,
    /// The coordinator has seen no liveliness token under the requester's id (yet: a token
    /// declared a moment ago may still be on its way): ask again.
    NoToken,
    /// A fitness this evaluator returned did not agree bit for bit with the coordinator's own
    /// evaluation of the same genome (`coordinator --verify`): it gets no more work in this run.
    Untrusted,
}

impl RefusalReason {
    /// True if asking again cannot help: the evaluator should stop (see the evaluator's rule).
    pub fn is_permanent(self) -> bool {
        matches!(
            self,
            RefusalReason::ProtocolVersion { .. } | RefusalReason::Untrusted
        )
    }
}

/// A coordinator's refusal of a work request, the payload of an error reply to the query.
///
/// Its layout is the same in every protocol version, and its header carries the version of the
/// *request* it answers, so that an evaluator of any version can decode why it was refused
/// (`header.run_id` is the run asked for). Error replies that are not a `Refusal` (Zenoh's own
/// `Timeout`, garbage) never end an evaluator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refusal {
    pub header: Header,
    pub reason: RefusalReason,
    /// The coordinator's words: what is wrong and what to do.
    pub text: String,
}

impl Refusal {
    /// The refusal of a request of protocol version `requested` (not ours).
    pub fn wrong_version(run_id: &str, requested: u16) -> Self {
        Refusal {
            header: Header {
                version: requested,
                run_id: run_id.to_string(),
            },
            reason: RefusalReason::ProtocolVersion {
                coordinator: PROTOCOL_VERSION,
            },
            text: format!(
                "protocol version {requested}, expected {PROTOCOL_VERSION}: run the same dlga version on coordinator and evaluators"
            ),
        }
    }
}

impl Refusal {
    /// A refusal of a request of this protocol version.
    pub fn new(run_id: &str, reason: RefusalReason, text: impl Into<String>) -> Self {
        Refusal {
            header: Header::new(run_id),
            reason,
            text: text.into(),
        }
    }

    /// The refusal of a work request under an id without a liveliness token: the same bytes for
    /// every such request (the requester knows its own id), so that the coordinator encodes it
    /// once.
    pub fn no_token(run_id: &str) -> Self {
        Self::new(
            run_id,
            RefusalReason::NoToken,
            "no liveliness token under this evaluator id: an evaluator declares one before it asks (ask again)",
        )
    }
}

/// One emigrant: its index in the source island, its chromosome and its fitness (immigrants are
/// not evaluated again, so the fitness must travel with them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Migrant {
    pub index: u32,
    pub genes: Vec<f64>,
    /// The binary chromosome (empty for the real encoding).
    pub bits: Vec<bool>,
    pub fitness: f64,
    /// For a run of several objectives: the further objectives then the violation (`fitness`
    /// holding the first objective); empty for one objective.
    pub further: Vec<f64>,
}

/// The emigrants of one island at the migration at the end of `generation`, published by the
/// coordinator process that hosts the island on `dlga/<run>/migrants/<generation>/<island>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MigrantBatch {
    pub header: Header,
    /// The spec of the sender: processes of one run must optimise the same document.
    pub spec_hash: u64,
    pub generation: u64,
    pub island: u32,
    pub migrants: Vec<Migrant>,
}

impl MigrantBatch {
    /// Refuses a batch of another run or another spec.
    pub fn check(&self, run_id: &str, spec_hash: u64) -> Result<(), WireError> {
        self.header.check_run(run_id)?;
        if self.spec_hash != spec_hash {
            return Err(WireError::WrongSpec {
                found: self.spec_hash,
                expected: spec_hash,
            });
        }
        Ok(())
    }
}

/// Encodes any message of this module.
pub fn encode<T: Serialize>(message: &T) -> Result<Vec<u8>, WireError> {
    let bytes = bincode::serde::encode_to_vec(message, config())
        .map_err(|e| WireError::Encode(e.to_string()))?;
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::TooLarge(bytes.len()));
    }
    Ok(bytes)
}

/// Checks the size and the protocol version of a message without decoding the rest.
pub fn check_version(bytes: &[u8]) -> Result<(), WireError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::TooLarge(bytes.len()));
    }
    // The version is the first field of every message, so it can be read alone first: a peer of
    // another version gets a clear error rather than "malformed".
    let (version, _): (u16, usize) = bincode::serde::decode_from_slice(bytes, config())
        .map_err(|e| WireError::Malformed(e.to_string()))?;
    if version != PROTOCOL_VERSION {
        return Err(WireError::WrongVersion { found: version });
    }
    Ok(())
}

/// Decodes a message, checking size, version and that every byte was used.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, WireError> {
    check_version(bytes)?;
    // bincode reserves a string's claimed length before reading it, up to the configured limit:
    // with the 16 MiB limit alone, a 20-byte message claiming a 15 MiB run id would make us
    // allocate 15 MiB. So the limit follows the message's size. It counts the decoded size
    // (a one-byte varint decodes to a u64: eight bytes), hence eight times the size class.
    const K: usize = 1024;
    let decoded = match bytes.len() {
        0..=1024 => decode_within::<T, { 8 * K }>(bytes),
        1025..=4096 => decode_within::<T, { 32 * K }>(bytes),
        4097..=16_384 => decode_within::<T, { 128 * K }>(bytes),
        16_385..=65_536 => decode_within::<T, { 512 * K }>(bytes),
        65_537..=262_144 => decode_within::<T, { 2048 * K }>(bytes),
        262_145..=1_048_576 => decode_within::<T, { 8192 * K }>(bytes),
        1_048_577..=4_194_304 => decode_within::<T, { 32_768 * K }>(bytes),
        _ => decode_within::<T, { 8 * MAX_MESSAGE_BYTES }>(bytes),
    };
    let (message, used) = decoded.map_err(|e| WireError::Malformed(e.to_string()))?;
    if used != bytes.len() {
        return Err(WireError::Malformed(format!(
            "{} trailing bytes",
            bytes.len() - used
        )));
    }
    Ok(message)
}

fn decode_within<T: DeserializeOwned, const LIMIT: usize>(
    bytes: &[u8],
) -> Result<(T, usize), bincode::error::DecodeError> {
    bincode::serde::decode_from_slice(bytes, bincode::config::standard().with_limit::<LIMIT>())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch() -> WorkBatch {
        WorkBatch {
            header: Header::new("r"),
            spec_hash: spec_hash("x = 1"),
            ticket: 7,
            items: vec![WorkItem {
                key: ItemKey {
                    island: 1,
                    generation: 2,
                    index: 3,
                },
                genes: vec![0.5, f64::NAN],
            }],
        }
    }

    #[test]
    fn round_trip() {
        let b = batch();
        let back: WorkBatch = decode(&encode(&b).unwrap()).unwrap();
        assert_eq!(back.items[0].key, b.items[0].key);
        assert!(back.items[0].genes[1].is_nan());
    }

    #[test]
    fn other_version_is_named() {
        let mut b = batch();
        b.header.version = 7;
        let err = decode::<WorkBatch>(&encode(&b).unwrap()).unwrap_err();
        assert_eq!(err, WireError::WrongVersion { found: 7 });
    }

    #[test]
    fn truncated_and_trailing_bytes_are_refused() {
        let bytes = encode(&batch()).unwrap();
        for cut in 0..bytes.len() {
            assert!(decode::<WorkBatch>(&bytes[..cut]).is_err());
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(decode::<WorkBatch>(&longer).is_err());
    }

    #[test]
    fn migrants_round_trip_with_their_fitness() {
        let m = MigrantBatch {
            header: Header::new("r"),
            spec_hash: 7,
            generation: 9,
            island: 2,
            migrants: vec![Migrant {
                index: 3,
                genes: vec![0.25, -1.0],
                bits: vec![true, false],
                fitness: f64::INFINITY,
                further: vec![2.5, 0.125],
            }],
        };
        let back: MigrantBatch = decode(&encode(&m).unwrap()).unwrap();
        assert_eq!(back, m);
        assert!(back.check("r", 7).is_ok());
        assert!(back.check("r", 8).is_err() && back.check("q", 7).is_err());
    }

    #[test]
    fn refusal_of_another_version_decodes_in_that_version() {
        let refusal = Refusal::wrong_version("r", PROTOCOL_VERSION);
        let back: Refusal = decode(&encode(&refusal).unwrap()).unwrap();
        assert_eq!(back, refusal);
        assert!(back.reason.is_permanent());
        assert!(!RefusalReason::Unavailable.is_permanent());
        assert!(!RefusalReason::NoToken.is_permanent());
        assert!(RefusalReason::Untrusted.is_permanent());
        // Answering a request of version 9, the refusal speaks version 9.
        let bytes = encode(&Refusal::wrong_version("r", 9)).unwrap();
        assert_eq!(
            check_version(&bytes),
            Err(WireError::WrongVersion { found: 9 })
        );
    }

    #[test]
    fn the_mac_needs_the_ticket_and_covers_every_claim() {
        let mut b = ResultBatch {
            header: Header::new("r"),
            spec_hash: 5,
            evaluator: "e".into(),
            results: vec![ResultItem {
                key: batch().items[0].key,
                fitness: 1.5,
                extra: vec![2.0, 0.0],
            }],
            declined: Vec::new(),
            mac: 0,
        };
        let mac = b.expected_mac(42);
        assert_ne!(mac, b.expected_mac(43), "another ticket");
        b.results[0].fitness = 1.5000000000000002;
        assert_ne!(mac, b.expected_mac(42), "another fitness");
        b.results[0].fitness = 1.5;
        b.results[0].extra[1] = -0.0;
        assert_ne!(mac, b.expected_mac(42), "another violation");
        b.results[0].extra.pop();
        assert_ne!(mac, b.expected_mac(42), "one value fewer");
        b.results[0].extra.push(0.0);
        assert_eq!(mac, b.expected_mac(42));
        b.evaluator = "f".into();
        assert_ne!(mac, b.expected_mac(42), "another evaluator");
        b.evaluator = "e".into();
        b.declined.push(b.results[0].key);
        assert_ne!(mac, b.expected_mac(42), "an item given back");
    }

    #[test]
    fn hash_is_stable() {
        // FNV-1a test vector: the hash must never change between builds.
        assert_eq!(spec_hash("a"), 0xaf63_dc4c_8601_ec8c);
    }
}
