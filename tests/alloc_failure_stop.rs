//! A failed allocation commands the registered emergency stop before the caller aborts. The
//! binary's allocator (`src/main.rs`) is the one under test here; the failure is a real null
//! from the system allocator (a request no machine can satisfy), seen without aborting because
//! the test calls the allocator directly instead of through a collection.

use std::alloc::{GlobalAlloc, Layout};

use ducklane::executor::alloc_guard::{StopOnAllocFailure, register};
use ducklane::hal::Drive;
use ducklane::hal::mock::{DriveEvent, RecordingDrive};

#[global_allocator]
static ALLOCATOR: StopOnAllocFailure = StopOnAllocFailure;

#[test]
fn a_failed_allocation_commands_the_emergency_stop_first() {
    let drive = RecordingDrive::new(16);
    let log = drive.log();
    let guard = register(drive.emergency_stop());
    let impossible = Layout::from_size_align(1 << 62, 8).unwrap();
    // SAFETY: a plain allocation request (a non-null result fails the test). `black_box`:
    // the optimiser may otherwise drop an allocation whose pointer is only compared with null,
    // and fold the comparison (seen in release builds with 16 codegen units).
    let p = std::hint::black_box(unsafe { ALLOCATOR.alloc(impossible) });
    assert!(p.is_null(), "2^62 bytes cannot be allocated");
    assert_eq!(log.lock().unwrap().events, vec![DriveEvent::EmergencyStop]);
    // Ordinary allocations go through untouched, and after the guard is gone nothing is stopped.
    let v: Vec<u64> = (0..1000).collect();
    assert_eq!(v.iter().sum::<u64>(), 499_500);
    drop(guard);
    // SAFETY: as above.
    let p = std::hint::black_box(unsafe { ALLOCATOR.alloc(impossible) });
    assert!(p.is_null());
    assert_eq!(
        log.lock().unwrap().events.len(),
        1,
        "unregistered: no second stop"
    );
}
