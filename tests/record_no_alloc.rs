//! The recorder's loop side never allocates: after warm-up, recording thousands of cycles with
//! full frames costs zero heap allocations on the calling thread.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use ducklane::hal::{PixelFormat, WheelDuty};
use ducklane::record::{CycleLog, LogCounters, LoggedFrame, Recorder, RecorderOptions};

struct CountingAlloc;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; only counts, on the thread that opted in (the writer
// thread allocates in its own right, e.g. inside the OS write path, and is not the loop).
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if COUNTING.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

#[test]
fn recording_cycles_allocates_nothing_on_the_loop_thread() {
    let (w, h) = (640u32, 480u32);
    let frame = vec![128u8; PixelFormat::Yuyv.min_stride(w) * h as usize];
    let path = std::env::temp_dir().join(format!("ducklane-noalloc-{}.dlog", std::process::id()));
    let mut rec = Recorder::create(
        &path,
        "",
        RecorderOptions {
            slots: 8,
            max_frame_bytes: frame.len(),
            keep_every_nth_frame: 1,
        },
    )
    .unwrap();
    let cycle = |i: u64| CycleLog {
        cycle: i,
        now_ns: i * 33_333_333,
        frame: Some(LoggedFrame {
            sequence: i,
            timestamp_ns: i * 33_333_333,
            width: w,
            height: h,
            format: PixelFormat::Yuyv,
            pixels: &frame,
        }),
        estimate: None,
        command: WheelDuty::new(0.2, 0.3),
        counters: LogCounters::default(),
    };
    for i in 0..100 {
        rec.record(&cycle(i));
    }
    COUNTING.with(|c| c.set(true));
    for i in 100..3100 {
        rec.record(&cycle(i));
    }
    COUNTING.with(|c| c.set(false));
    let allocations = ALLOCS.with(Cell::get);
    let stats = rec.finish().unwrap();
    std::fs::remove_file(&path).unwrap();
    assert_eq!(
        allocations, 0,
        "allocations on the loop thread while recording"
    );
    assert_eq!(stats.records_written + stats.records_dropped, 3100);
    assert!(stats.records_written > 0);
}
