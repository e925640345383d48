//! The migrant exchange over Zenoh: a process that starts after the emigrants were published
//! still gets them, a batch of another spec stops the run with a clear error, malformed migrant
//! messages are refused and counted, and the asynchronous mode never waits.

use std::time::{Duration, Instant};

use crate::bus_common::{client_session, free_endpoint, listener_session, within};
use dlga_bus::wire::{self, Header, MigrantBatch};
use dlga_bus::{MigrantBus, MigrationMode};
use dlga_ga::island::Member;
use dlga_ga::migration::{Emigrants, ExchangeError, MigrantExchange};

const RUN: &str = "migrants-test";
const T: Duration = Duration::from_secs(20);

fn emigrants(generation: u64, island: u32) -> Emigrants {
    Emigrants {
        island,
        generation,
        members: vec![(
            3,
            Member {
                genes: vec![0.5, -1.25],
                bits: Vec::new(),
                fitness: 2.0,
            },
        )],
        // As a run of two objectives sends them: the second objective and the violation.
        further: vec![vec![0.75, 0.0]],
    }
}

/// Runs a (blocking) exchange on a blocking thread.
async fn exchange(
    mut bus: MigrantBus,
    generation: u64,
    outgoing: Vec<Emigrants>,
    needed: Vec<u32>,
) -> (MigrantBus, Result<Vec<Emigrants>, ExchangeError>) {
    crate::bus_common::on_a_thread(move || {
        let r = bus.exchange(generation, &outgoing, &needed);
        (bus, r)
    })
    .await
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_late_joiner_gets_what_was_published_before_it_started() {
    let endpoint = free_endpoint();
    let s1 = listener_session(&endpoint).await;
    let a = MigrantBus::start(s1.clone(), RUN, 1, MigrationMode::Synchronous)
        .await
        .unwrap();
    // Island 0 needs nothing from elsewhere: publishing does not wait.
    let (_a, r) = within(
        "publishing",
        T,
        exchange(a, 2, vec![emigrants(2, 0)], vec![]),
    )
    .await;
    assert!(r.unwrap().is_empty());

    let s2 = client_session(&endpoint).await;
    let b = MigrantBus::start(s2.clone(), RUN, 1, MigrationMode::Synchronous)
        .await
        .unwrap();
    let (b, r) = within("the late joiner", T, exchange(b, 2, vec![], vec![0])).await;
    assert_eq!(r.unwrap(), vec![emigrants(2, 0)]);
    assert_eq!(b.rejected(), 0);

    // Another spec's batch: the run cannot go on, and says why.
    let s3 = client_session(&endpoint).await;
    let c = MigrantBus::start(s3.clone(), RUN, 99, MigrationMode::Synchronous)
        .await
        .unwrap();
    let (_c, r) = within("the wrong spec", T, exchange(c, 2, vec![], vec![0])).await;
    let err = r.unwrap_err().to_string();
    assert!(
        err.contains("another config") && err.contains("island 0"),
        "{err}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_synchronous_exchange_gives_up_after_its_timeout_naming_the_islands() {
    let endpoint = free_endpoint();
    let s1 = listener_session(&endpoint).await;
    let a = MigrantBus::start(s1.clone(), RUN, 1, MigrationMode::Synchronous)
        .await
        .unwrap()
        .give_up_after(Some(Duration::from_millis(300)));
    // Nobody hosts islands 1 and 3: after 0.3 s the exchange fails and says which.
    let (_a, r) = within(
        "the timeout",
        T,
        exchange(a, 4, vec![emigrants(4, 0)], vec![1, 3]),
    )
    .await;
    let err = r.unwrap_err().to_string();
    assert!(
        err.contains("islands 1, 3 of generation 4") && err.contains("--migration-timeout"),
        "{err}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_migrants_are_counted_and_async_never_waits() {
    let endpoint = free_endpoint();
    let s1 = listener_session(&endpoint).await;
    let s2 = client_session(&endpoint).await;
    let b = MigrantBus::start(s2.clone(), RUN, 1, MigrationMode::Asynchronous)
        .await
        .unwrap();
    // Nothing has arrived: the asynchronous exchange goes on at once without immigrants.
    let (b, r) = within("async", T, exchange(b, 5, vec![], vec![0, 1])).await;
    assert!(r.unwrap().is_empty());

    let valid = wire::encode(&MigrantBatch {
        header: Header::new(RUN),
        spec_hash: 1,
        generation: 5,
        island: 1,
        migrants: Vec::new(),
    })
    .unwrap();
    // Peers need a moment to learn of each other's subscriptions: repeat until counted.
    let garbage_key = format!("dlga/{RUN}/migrants/5/0");
    let wrong_key = format!("dlga/{RUN}/migrants/5/7");
    let deadline = Instant::now() + T;
    while b.rejected() < 2 {
        assert!(Instant::now() < deadline, "nothing refused");
        s1.put(&garbage_key, vec![1u8, 2, 3]).await.unwrap();
        s1.put(&wrong_key, valid.clone()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // A valid one under its own key is taken by the next asynchronous exchange after it arrives.
    s1.put(format!("dlga/{RUN}/migrants/5/1"), valid)
        .await
        .unwrap();
    let mut b = b;
    loop {
        let (bus, r) = exchange(b, 5, vec![], vec![1]).await;
        b = bus;
        let got = r.unwrap();
        if !got.is_empty() {
            assert_eq!((got[0].island, got[0].generation), (1, 5));
            break;
        }
        assert!(Instant::now() < deadline, "the valid batch never arrived");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}
