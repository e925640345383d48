//! The bus over real Zenoh sessions and in memory, one test binary (one link of zenoh):
//! the dispatcher's state machine, evaluator nodes and the coordinator side on loopback, peers that
//! lie, migrants between coordinator processes, and the security handshakes.

#[path = "../bus_common/mod.rs"]
mod bus_common;

mod dispatcher;
mod liars;
mod migrants;
mod security;
mod zenoh;
