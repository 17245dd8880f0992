//! The recorder's loop side never allocates: after warm-up, recording thousands of cycles with
//! full frames costs zero heap allocations on the calling thread.

use ducklane::hal::{PixelFormat, WheelDuty};
use ducklane::record::{CycleLog, LogCounters, LoggedFrame, Recorder, RecorderOptions};

use crate::common::counting_alloc::count_here;

#[test]
fn recording_cycles_allocates_nothing_on_the_loop_thread() {
    let _one_at_a_time = crate::one_at_a_time();
    let (w, h) = (640u32, 480u32);
    let frame = vec![128u8; PixelFormat::Yuyv.min_stride(w) * h as usize];
    // Into nowhere: 3100 full frames would be 1.9 GB on disk.
    let mut rec = Recorder::start(
        std::io::sink(),
        std::path::Path::new("discarded.dlog"),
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
    // The writer thread allocates in its own right (e.g. inside the OS write path): not the loop.
    let ((), counts) = count_here(|| {
        for i in 100..3100 {
            rec.record(&cycle(i));
        }
    });
    let allocations = counts.allocs + counts.frees;
    let stats = rec.finish().unwrap();
    assert_eq!(
        allocations, 0,
        "allocations on the loop thread while recording"
    );
    assert_eq!(stats.records_written + stats.records_dropped, 3100);
    assert!(stats.records_written > 0);
}
