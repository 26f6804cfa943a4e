//! One integration-test binary: real `pushback` and `pushback-actor` processes over real gRPC.
//! Build the binaries first (`cargo build --release --workspace`); `.ci/run` does.

mod bad_input;
mod bench;
mod common;
mod compose;
mod deploy_checks;
mod faults;
mod grants;
mod in_process;
mod layering;
mod limits;
mod resume;
mod security;
mod train;
