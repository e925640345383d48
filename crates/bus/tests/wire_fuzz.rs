//! Every wire decoder (work requests and batches, results, the spec, migrants) against hostile bytes: random bytes, valid messages with bytes flipped,
//! inserted, deleted or cut, and messages whose length prefixes claim huge vectors and strings.
//! Decoding must return (an error or a message, never a panic), must refuse any message that
//! is not exactly one whole message, and must not allocate much more than the bytes it was given:
//! a 20-byte message claiming 2^40 genes must not reserve gigabytes.
//!
//! Memory is measured with a counting global allocator, per thread, around each decode.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use dlga_bus::wire::{
    self, spec_hash, Header, ItemKey, Migrant, MigrantBatch, ResultBatch, ResultItem, SpecReply,
    WireError, WorkBatch, WorkItem, WorkRequest, MAX_MESSAGE_BYTES,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;

struct Counting;

thread_local! {
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}

fn track(delta: isize) {
    // try_with: the allocator also runs while thread locals are being torn down.
    let _ = LIVE.try_with(|live| {
        let now = live.get() + delta;
        live.set(now);
        let _ = PEAK.try_with(|peak| peak.set(peak.get().max(now)));
    });
}

// SAFETY: every call is forwarded to the system allocator unchanged; only sizes are counted.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            track(layout.size() as isize);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        track(-(layout.size() as isize));
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Most bytes a decode of a small message may hold at once beyond its input: serde reserves at
/// most 1 MiB for a sequence whose elements it has not seen yet, then grows only as they really
/// arrive, and the wire decoder's size-dependent limit (8 KiB for these inputs) bounds strings.
const ALLOWANCE: isize = (1 << 20) + (64 << 10);

/// Decodes `bytes` as `T` and returns the result with the peak extra memory it held.
fn decode_measured<T: DeserializeOwned>(bytes: &[u8]) -> (Result<T, WireError>, isize) {
    let start = LIVE.with(Cell::get);
    PEAK.with(|p| p.set(start));
    let result = wire::decode::<T>(bytes);
    (result, PEAK.with(Cell::get) - start)
}

/// One decoder under test, with valid samples to mutate.
struct Decoder {
    name: &'static str,
    samples: Vec<Vec<u8>>,
    /// Decodes; true if a message came out, with the peak extra memory.
    run: fn(&[u8]) -> (bool, isize),
}

fn check<T: DeserializeOwned + serde::Serialize>(bytes: &[u8]) -> (bool, isize) {
    let (result, peak) = decode_measured::<T>(bytes);
    match result {
        Ok(message) => {
            // Only a whole message decodes: its canonical encoding (shortest varints) is no
            // longer than the input, so no bytes were left over.
            let again = wire::encode(&message).unwrap();
            assert!(
                again.len() <= bytes.len(),
                "decoded a message from part of the input"
            );
            (true, peak)
        }
        Err(_) => (false, peak),
    }
}

fn header() -> Header {
    Header::new("fuzz-run")
}

fn key(i: u32) -> ItemKey {
    ItemKey {
        island: i % 4,
        generation: 17,
        index: i,
    }
}

fn decoders() -> Vec<Decoder> {
    let request = WorkRequest {
        header: header(),
        evaluator: "e-1".into(),
        max_items: 8,
        threads: 1,
        capacity: 2,
        host: "a-host".into(),
        grain: 1,
        results: vec![vec![0xab; 5]],
    };
    let work = |n: u32| WorkBatch {
        header: header(),
        spec_hash: spec_hash("x = 1"),
        ticket: u128::MAX / 3,
        items: (0..n)
            .map(|i| WorkItem {
                key: key(i),
                genes: vec![0.25 * f64::from(i), -1.0, f64::NAN],
            })
            .collect(),
    };
    let results = |n: u32| ResultBatch {
        header: header(),
        spec_hash: 42,
        evaluator: "e-2".into(),
        results: (0..n)
            .map(|i| ResultItem {
                key: key(i),
                fitness: f64::from(i).sqrt(),
                extra: Vec::new(),
            })
            .collect(),
        declined: (0..n / 2).map(key).collect(),
        mac: 7,
    };
    let spec = SpecReply {
        header: header(),
        spec_hash: spec_hash("[problem]\nkind = \"sphere\"\n"),
        text: "[problem]\nkind = \"sphere\"\n".into(),
    };
    let migrants = |n: u32, bits: bool| MigrantBatch {
        header: header(),
        spec_hash: 9,
        generation: 4,
        island: 2,
        migrants: (0..n)
            .map(|i| Migrant {
                index: i,
                genes: vec![f64::from(i), 0.5],
                bits: if bits {
                    vec![true, false, true]
                } else {
                    Vec::new()
                },
                fitness: -f64::from(i),
                further: vec![f64::from(i) * 0.5, 0.0],
            })
            .collect(),
    };
    let enc = |bytes: Result<Vec<u8>, WireError>| bytes.unwrap();
    vec![
        Decoder {
            name: "WorkRequest",
            samples: vec![enc(wire::encode(&request))],
            run: check::<WorkRequest>,
        },
        Decoder {
            name: "WorkBatch",
            samples: vec![
                enc(wire::encode(&work(0))),
                enc(wire::encode(&work(1))),
                enc(wire::encode(&work(5))),
            ],
            run: check::<WorkBatch>,
        },
        Decoder {
            name: "ResultBatch",
            samples: vec![
                enc(wire::encode(&results(1))),
                enc(wire::encode(&results(7))),
            ],
            run: check::<ResultBatch>,
        },
        Decoder {
            name: "MigrantBatch",
            samples: vec![
                enc(wire::encode(&migrants(1, false))),
                enc(wire::encode(&migrants(3, true))),
            ],
            run: check::<MigrantBatch>,
        },
        Decoder {
            name: "SpecReply",
            samples: vec![enc(wire::encode(&spec))],
            run: check::<SpecReply>,
        },
    ]
}

fn mutate(rng: &mut ChaCha8Rng, sample: &[u8]) -> Vec<u8> {
    let mut bytes = sample.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        match rng.random_range(0..5) {
            0 if !bytes.is_empty() => {
                let i = rng.random_range(0..bytes.len());
                bytes[i] ^= 1 << rng.random_range(0..8);
            }
            1 if !bytes.is_empty() => {
                let i = rng.random_range(0..bytes.len());
                bytes[i] = rng.random();
            }
            2 => {
                let i = rng.random_range(0..=bytes.len());
                bytes.insert(i, rng.random());
            }
            3 if !bytes.is_empty() => {
                bytes.remove(rng.random_range(0..bytes.len()));
            }
            _ => {
                let cut = rng.random_range(0..=bytes.len());
                bytes.truncate(cut);
            }
        }
    }
    bytes
}

/// A varint of bincode's standard config (the encoding of every length prefix).
fn varint(n: u64) -> Vec<u8> {
    match n {
        0..=250 => vec![n as u8],
        251..=0xffff => [vec![251], (n as u16).to_le_bytes().to_vec()].concat(),
        0x1_0000..=0xffff_ffff => [vec![252], (n as u32).to_le_bytes().to_vec()].concat(),
        _ => [vec![253], n.to_le_bytes().to_vec()].concat(),
    }
}

#[test]
fn random_and_mutated_bytes_never_panic_and_stay_small() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed);
    let version = varint(u64::from(wire::PROTOCOL_VERSION));
    for decoder in decoders() {
        let mut decoded = 0;
        let mut worst = 0;
        for round in 0..20_000 {
            let bytes = match round % 3 {
                // Pure noise, mostly refused at the version.
                0 => (0..rng.random_range(0..300))
                    .map(|_| rng.random())
                    .collect(),
                // Noise behind a valid version, so the decoder proper sees it.
                1 => {
                    let mut b = version.clone();
                    b.extend((0..rng.random_range(0..300)).map(|_| rng.random::<u8>()));
                    b
                }
                _ => {
                    let sample = &decoder.samples[round % decoder.samples.len()];
                    mutate(&mut rng, sample)
                }
            };
            let (ok, peak) = (decoder.run)(&bytes);
            decoded += usize::from(ok);
            worst = worst.max(peak - bytes.len() as isize);
        }
        assert!(
            worst <= ALLOWANCE,
            "{}: a decode held {worst} bytes beyond its input",
            decoder.name
        );
        // The valid samples still decode, so the loop above really reached the decoders.
        for sample in &decoder.samples {
            assert!(
                (decoder.run)(sample).0,
                "{}: a valid sample was refused",
                decoder.name
            );
        }
        eprintln!(
            "{}: 20000 hostile inputs, {decoded} decoded as a (different) valid message, worst extra memory {worst} bytes",
            decoder.name
        );
    }
}

#[test]
fn huge_length_prefixes_are_refused_without_reserving_them() {
    let mut base = varint(u64::from(wire::PROTOCOL_VERSION));
    base.extend(varint(8));
    base.extend(b"fuzz-run");
    for claimed in [1u64 << 20, 15 << 20, 1 << 32, 1 << 40, u64::MAX] {
        // A WorkBatch: header, spec hash, then a vector of `claimed` items that is not there.
        let mut work = base.clone();
        work.extend(varint(7));
        work.extend(varint(claimed));
        let (result, peak) = decode_measured::<WorkBatch>(&work);
        assert!(result.is_err(), "{claimed} items from {} bytes", work.len());
        assert!(
            peak <= ALLOWANCE,
            "claimed {claimed} items: held {peak} bytes"
        );
        // A WorkRequest whose evaluator id claims `claimed` bytes.
        let mut request = base.clone();
        request.extend(varint(claimed));
        let (result, peak) = decode_measured::<WorkRequest>(&request);
        assert!(result.is_err());
        assert!(
            peak <= ALLOWANCE,
            "claimed a {claimed}-byte string: held {peak} bytes"
        );
        // A run id that claims more than the message holds.
        let mut run = varint(u64::from(wire::PROTOCOL_VERSION));
        run.extend(varint(claimed));
        let (result, peak) = decode_measured::<SpecReply>(&run);
        assert!(result.is_err());
        assert!(peak <= ALLOWANCE);
    }
}

#[test]
fn oversized_messages_are_refused_before_decoding() {
    let bytes = vec![0u8; MAX_MESSAGE_BYTES + 1];
    let (result, peak) = decode_measured::<ResultBatch>(&bytes);
    assert_eq!(
        result.unwrap_err(),
        WireError::TooLarge(MAX_MESSAGE_BYTES + 1)
    );
    assert!(peak < 1024, "held {peak} bytes to refuse it");
}

#[test]
fn every_decoder_names_both_versions_for_another_protocol() {
    for decoder in decoders() {
        let mut bytes = decoder.samples[0].clone();
        // The version is the first varint (one byte while it is below 251).
        bytes[0] = (wire::PROTOCOL_VERSION + 1) as u8;
        let err = match decoder.name {
            "WorkRequest" => wire::decode::<WorkRequest>(&bytes).map(drop),
            "WorkBatch" => wire::decode::<WorkBatch>(&bytes).map(drop),
            "ResultBatch" => wire::decode::<ResultBatch>(&bytes).map(drop),
            "MigrantBatch" => wire::decode::<MigrantBatch>(&bytes).map(drop),
            _ => wire::decode::<SpecReply>(&bytes).map(drop),
        }
        .unwrap_err()
        .to_string();
        let found = format!("protocol version {}", wire::PROTOCOL_VERSION + 1);
        let expected = format!("expected {}", wire::PROTOCOL_VERSION);
        assert!(
            err.contains(&found) && err.contains(&expected),
            "{}: {err}",
            decoder.name
        );
    }
}

#[test]
fn valid_messages_of_every_size_class_decode() {
    // Around each step of the decoder's size-dependent limit, and up to the largest allowed.
    for len in [
        0usize,
        1000,
        1024,
        1030,
        65_000,
        65_536,
        65_600,
        1_048_000,
        1_048_600,
        5 << 20,
    ] {
        let spec = SpecReply {
            header: Header::new("r"),
            spec_hash: 1,
            text: "x".repeat(len),
        };
        let bytes = wire::encode(&spec).unwrap();
        assert_eq!(
            wire::decode::<SpecReply>(&bytes).unwrap(),
            spec,
            "text of {len} bytes"
        );
    }
    for n in [
        1u32, 30, 40, 130, 560, 2_000, 2_800, 9_000, 40_000, 60_000, 140_000, 400_000,
    ] {
        let batch = WorkBatch {
            header: Header::new("r"),
            spec_hash: 1,
            ticket: 5,
            items: (0..n)
                .map(|i| WorkItem {
                    key: key(i),
                    genes: vec![f64::from(i); 3],
                })
                .collect(),
        };
        let bytes = wire::encode(&batch).unwrap();
        let back = wire::decode::<WorkBatch>(&bytes).unwrap();
        assert_eq!(back.items.len(), n as usize, "{} bytes", bytes.len());
    }
}
