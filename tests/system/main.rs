//! System tests of the commands as processes: the `driveline` command, coordinator and evaluator
//! processes on loopback (killed, stopped, frozen, resumed, split across processes, routed, and
//! behind a router's ACL), the dashboard (in headless Chromium where it matters), and the report
//! pipeline. One test binary, so that zenoh is linked once.

#[path = "../../crates/bus/tests/bus_common/mod.rs"]
mod bus_common;

mod browser;
mod bus_cluster;
mod bus_process;
mod cli_driveline;
mod coordinator_input;
mod coordinator_islands;
mod coordinator_pareto;
mod coordinator_resume;
mod dashboard;
mod processes;
mod report_quick;
mod router_acl;
