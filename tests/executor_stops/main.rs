//! The executor's stops that do not need a process of their own: the watchdog on a stalled
//! camera ([`watchdog`]) and the latch that keeps a stalled stage from commanding after the stop
//! ([`stop_latch`]).

#[path = "../common/mod.rs"]
mod common;

mod stop_latch;
mod watchdog;
