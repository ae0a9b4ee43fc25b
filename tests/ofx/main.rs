//! The OpenFX bundle's binary driven by the minimal host of `host.rs`: the protocol from
//! load to unload, the Reconstruct and Recomposite nodes (camera parameters, labels and the
//! cache, views, progress), the editing nodes and the MatCap node.
//!
//! The host keeps its suites, messages and counters in process-wide statics, and the plugin
//! binary is loaded once per process; each test takes [`common::one_host_at_a_time`] first
//! so that no test sees another's messages or counts.

mod common;
mod host;

mod camera;
mod cryptomatte;
mod edit;
mod edit_behaviour;
mod labels;
mod matcap;
mod protocol;
mod reconstruct;
