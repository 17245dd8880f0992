//! The hot paths of the DB21M drivers allocate nothing: the motor command, the V4L2 drain, the
//! capture thread's copy into the triple buffer and the loop's fetch from it, the auto-exposure
//! and the encoder counter, measured on the test's thread with a counting global allocator
//! after a warm-up. One test function, because the allocator is global to this test binary.

use std::io;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use ducklane_hal::encoders::{TickCounter, Wheel, WheelDirections};
use ducklane_hal::gpio::OutputLine;
use ducklane_hal::hut::{HutDrive, HutParams, PwmMapping, RightLines};
use ducklane_hal::i2c::I2cBus;
use ducklane_hal::triple::triple;
use ducklane_hal::v4l2::exposure::{AeParams, AutoExposure, roi_brightness};
use ducklane_hal::v4l2::queue::{BufferQueue, Dequeued, Drain, FLAG_TIMESTAMP_MONOTONIC};
use ducklane_hal::{Drive, Frame, HalError, PixelFormat, WheelDuty};

// The main crate's zero-allocation tests use the same file.
#[path = "support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::{CountingAlloc, count_here};

// Only the test's own thread counts: the test harness's threads allocate in their own right (a
// loaded machine's CI counted 2 such allocations in the window).
#[global_allocator]
static A: CountingAlloc = CountingAlloc;

/// A bus that only counts (a recording bus would allocate its log).
#[derive(Clone, Default)]
struct CountingBus(Arc<AtomicU64>);

impl I2cBus for CountingBus {
    fn write_block(&mut self, _reg: u8, data: &[u8; 4]) -> io::Result<()> {
        self.0.fetch_add(u64::from(data[3]) + 1, Ordering::Relaxed);
        Ok(())
    }
    fn read_byte(&mut self, _reg: u8) -> io::Result<u8> {
        Ok(0)
    }
}

struct CountingLine(AtomicU64);

impl OutputLine for CountingLine {
    fn set_level(&self, high: bool) -> io::Result<()> {
        self.0.fetch_add(u64::from(high), Ordering::Relaxed);
        Ok(())
    }
    fn offset(&self) -> u32 {
        0
    }
}

/// A driver queue of 4 buffers in fixed arrays: `fill` captures into queued buffers.
struct ArrayQueue {
    queued: [bool; 4],
    filled: [Option<Dequeued>; 4],
    sequence: u32,
}

impl ArrayQueue {
    fn fill(&mut self, k: usize) {
        for _ in 0..k {
            if let Some(i) = (0..4).find(|&i| self.queued[i]) {
                self.queued[i] = false;
                self.filled[i] = Some(Dequeued {
                    index: i as u32,
                    bytesused: 64 * 16,
                    flags: FLAG_TIMESTAMP_MONOTONIC,
                    sequence: self.sequence,
                    timestamp_ns: 0,
                });
            }
            self.sequence += 1;
        }
    }
}

impl BufferQueue for ArrayQueue {
    fn dequeue(&mut self) -> Result<Option<Dequeued>, HalError> {
        let oldest = self
            .filled
            .iter()
            .flatten()
            .min_by_key(|b| b.sequence)
            .copied();
        if let Some(b) = oldest {
            self.filled[b.index as usize] = None;
        }
        Ok(oldest)
    }
    fn queue(&mut self, index: u32) -> Result<(), HalError> {
        self.queued[index as usize] = true;
        Ok(())
    }
}

#[test]
fn driver_hot_paths_do_not_allocate() {
    let bus = CountingBus::default();
    let right = RightLines {
        in1: Arc::new(CountingLine(AtomicU64::new(0))),
        in2: Arc::new(CountingLine(AtomicU64::new(0))),
    };
    let params = HutParams {
        mapping: PwmMapping::DUCKIETOWN,
        invert_left: true,
        invert_right: false,
        retries: 2,
        fault_cycles: 5,
    };
    let mut drive = HutDrive::new(
        bus.clone(),
        bus.clone(),
        right,
        Arc::new(CountingLine(AtomicU64::new(0))),
        params,
    )
    .unwrap();
    let estop = drive.emergency_stop();
    let counter = TickCounter::new(Arc::new(WheelDirections::default()));
    let mut queue = ArrayQueue {
        queued: [true; 4],
        filled: [None; 4],
        sequence: 0,
    };
    let mut drain = Drain::new(64 * 16);
    let mut ae = AutoExposure::new(
        AeParams {
            target: 0.4,
            deadband: 0.05,
            max_step: 1.5,
            interval_ns: 1,
            min_us: 10,
            max_us: 20_000,
        },
        1000,
    );
    let image = vec![77u8; 32 * 16 * 2];
    let (mut writer, mut reader) = triple(|| Vec::<u8>::with_capacity(image.len()));
    let mut copy = Drain::new(64 * 16);
    let mut fetched = 0u64;

    let mut cycle = |i: u32| {
        let d = (i % 21) as f32 / 10.0 - 1.0;
        drive.set(WheelDuty::new(d, -d)).unwrap();
        counter.edge(if i.is_multiple_of(2) {
            Wheel::Left
        } else {
            Wheel::Right
        });
        queue.fill((i % 4) as usize);
        if drain.next(&mut queue).unwrap().is_some() {
            let f = Frame::new(&image, 32, 16, 64, PixelFormat::BayerRggb10, 0, 0).unwrap();
            let b = roi_brightness(&f, 0.5).unwrap();
            ae.update(b, u64::from(i) * 10);
        }
        // The capture thread's work (copy, requeue at once, publish) and the loop's fetch.
        queue.fill(1);
        if copy.next(&mut queue).unwrap().is_some() {
            let slot = writer.input();
            slot.clear();
            slot.extend_from_slice(&image);
            copy.release(&mut queue).unwrap();
            writer.publish();
        }
        if let Some(slot) = reader.fetch() {
            fetched += u64::from(slot.len() == image.len());
        }
        drive.stop().unwrap();
    };
    for i in 0..100 {
        cycle(i);
    }
    let (_, installed) = count_here(|| std::hint::black_box(Box::new(1u8)));
    assert_eq!(installed.allocs, 1, "the counting allocator is installed");
    let (_, counted) = count_here(|| {
        for i in 100..2100 {
            cycle(i);
        }
    });
    assert_eq!(counted.allocs, 0, "allocations in 2000 driver cycles");
    // The emergency stop latches the drive (later commands are refused), so it comes last.
    let (_, counted) = count_here(|| {
        for _ in 0..100 {
            estop.stop_now();
            assert!(drive.set(WheelDuty::new(0.5, 0.5)).is_err());
            drive.stop().unwrap();
        }
    });
    assert_eq!(
        counted.allocs, 0,
        "allocations in emergency stops and refused commands"
    );
    assert!(drain.stats().delivered > 1000);
    assert!(drain.stats().dropped > 0);
    assert!(fetched > 1000, "the triple buffer passed frames: {fetched}");
    assert!(bus.0.load(Ordering::Relaxed) > 0);
}
