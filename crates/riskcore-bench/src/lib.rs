//! # riskcore-bench — what the benchmarks and profiles of `riskcore` run on (dev only, unpublished)
//!
//! Entry points:
//! - [`workloads`]: the deterministic synthetic scenes (`stress`, `multi_modal`, `dense`), the same
//!   definitions as `benches/workloads.py`;
//! - [`fixtures`]: the recorded planning cycles (`planning`), the same files `benches/bench_scoring.py`
//!   reads.
//!
//! The criterion benches (`cargo bench -p riskcore-bench`) and the profiling examples
//! (`cargo run --release -p riskcore-bench --example profile_workloads`) live beside this crate.
#![deny(missing_docs)]

pub mod fixtures;
pub mod workloads;
