//! Zero allocation where the loop runs, proved with one counting global allocator
//! (`tests/common/counting_alloc.rs`): the executor ([`executor`]), the recorder's loop side
//! ([`record`]), the simulated world and controller ([`sim`]), the vision pipeline ([`vision`]),
//! and why `fast_image_resize` stays out of the loop ([`fast_image_resize`]). Some count on every
//! thread but the harness's, so the tests of this binary run one at a time ([`one_at_a_time`]).

#[path = "../common/mod.rs"]
mod common;

mod executor;
mod fast_image_resize;
mod record;
mod sim;
mod view;
mod vision;

use std::sync::{Mutex, MutexGuard};

use common::counting_alloc::CountingAlloc;

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// Held for the whole of each test: a count on every thread must not see another test's heap
/// (the harness's own main thread is not counted: `count_everywhere`).
fn one_at_a_time() -> MutexGuard<'static, ()> {
    static SERIAL: Mutex<()> = Mutex::new(());
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}
