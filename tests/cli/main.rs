//! The `ducklane` binary as a user runs it: `config` ([`config`]), `run` and `hw` without the
//! robot's devices ([`robot`]), `sim` ([`sim`]).

#[path = "../common/mod.rs"]
mod common;

mod config;
mod robot;
mod sim;
