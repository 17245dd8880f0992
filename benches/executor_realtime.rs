//! The executor in real time: the loop at `executor.rate_hz` (30 Hz) on `CLOCK_MONOTONIC` for
//! 60 s (`DUCKLANE_BENCH_SECS` to change), pinned to core 0, while a child process burns the
//! other core. Reports period jitter p99/max, deadline misses, CPU time per second of run
//! (`getrusage`, this process only: loop, watchdog and reporter threads) and peak RSS (`VmHWM`).
//!
//! `cargo bench --bench executor_realtime` runs it with the normal scheduler, then with
//! `SCHED_FIFO` 50 and `mlockall` (which carry on with a warning where not permitted), each
//! without and with the live view: its tap on the loop (a frame copied at `[view] frame_hz`, the
//! status every cycle) and a second process pulling state, overlays and the PNG frame from its
//! server as fast as it answers; and once more with the viewer pulling as the page does (all of
//! it every 100 ms). The view's CPU and memory are the differences to the runs without.
//!
//! The stages are stand-ins, so this measures the executor's own cost: a 640×480 RGB camera
//! that publishes a frame every 33.3 ms (like a V4L2 drain, computed from the clock), a
//! perception stage that reads one row of it, a proportional controller and a drive that only
//! records. The vision pipeline's cost is measured by its own benchmarks.
//!
//! Targets on the development machine: 0 misses, p99 jitter < 0.5 ms, < 3 % of one core,
//! peak RSS < 16 MB.

use std::process::{Child, Command};
use std::time::Duration;

use ducklane::compose::FrameShape;
use ducklane::config::Config;
use ducklane::executor::{ControlInput, Executor, RunLimits, RunReport};
use ducklane::hal::mock::RecordingDrive;
use ducklane::hal::{
    Camera, CaptureStats, Clock, FaultKind, Frame, HalError, MonotonicClock, PixelFormat, WheelDuty,
};
use ducklane::lane::{LaneEstimate, LinesFound};
use ducklane::view::{Session, TapObserver, WorldKind};

/// A camera whose frames complete every `period_ns` from `origin_ns`, on the monotonic clock.
struct ClockedCamera {
    image: Vec<u8>,
    width: u32,
    height: u32,
    /// Set at the first call: frames complete `lead_ns` before each of the loop's releases.
    origin_ns: Option<u64>,
    lead_ns: u64,
    period_ns: u64,
    last_index: Option<u64>,
    stats: CaptureStats,
}

impl Camera for ClockedCamera {
    fn latest(&mut self) -> Result<Option<Frame<'_>>, HalError> {
        let now = MonotonicClock.now_ns();
        let origin_ns = *self
            .origin_ns
            .get_or_insert(now + self.period_ns - self.lead_ns);
        if now < origin_ns {
            return Ok(None);
        }
        let index = (now - origin_ns) / self.period_ns;
        if let Some(last) = self.last_index {
            if index == last {
                return Ok(None);
            }
            self.stats.dropped += index - last - 1;
        }
        self.last_index = Some(index);
        self.stats.delivered += 1;
        let stride = PixelFormat::Rgb24.min_stride(self.width);
        Frame::new(
            &self.image,
            self.width,
            self.height,
            stride,
            PixelFormat::Rgb24,
            index,
            origin_ns + index * self.period_ns,
        )
        .map(Some)
        .map_err(|_| HalError::new(FaultKind::BadData, "bench camera", "bad geometry"))
    }

    fn stats(&self) -> CaptureStats {
        self.stats
    }
}

fn perceive(frame: &Frame<'_>, now_ns: u64) -> LaneEstimate {
    let row = frame.row(frame.height() - 1);
    let mean = row.iter().map(|&b| u32::from(b)).sum::<u32>() as f32 / row.len() as f32;
    LaneEstimate {
        offset_m: (mean - 128.0) * 1e-4,
        confidence: 1.0,
        found: LinesFound {
            yellow: true,
            white: true,
        },
        frame_seq: frame.sequence,
        frame_timestamp_ns: frame.timestamp_ns,
        frame_age_ns: now_ns.saturating_sub(frame.timestamp_ns),
        ..LaneEstimate::default()
    }
}

fn controller() -> impl FnMut(&ControlInput) -> WheelDuty {
    let mut last = WheelDuty::STOP;
    move |input: &ControlInput| {
        if let Some(e) = input.estimate {
            let omega = -4.0 * e.offset_m;
            last = WheelDuty::new(0.3 - omega, 0.3 + omega);
        }
        last
    }
}

fn rusage() -> libc::rusage {
    // SAFETY: getrusage fills the zeroed struct.
    unsafe {
        let mut r: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_SELF, &mut r);
        r
    }
}

fn cpu_s(r: &libc::rusage) -> f64 {
    let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 / 1e6;
    t(r.ru_utime) + t(r.ru_stime)
}

/// Peak resident set size of this process [kB]: `VmHWM` of /proc/self/status. Not
/// `getrusage().ru_maxrss`, which keeps the high-water mark of the image before `exec` (here:
/// cargo's own ~40 MB when run through `cargo bench`).
fn peak_rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        })
        .unwrap_or(0)
}

/// A child process that spins on core 1 until killed.
fn burner() -> Child {
    Command::new(std::env::current_exe().expect("own path"))
        .arg("--burn")
        .spawn()
        .expect("spawn the CPU burner")
}

fn burn() -> ! {
    // SAFETY: a zeroed cpu_set_t with bit 1 set; applies to this (child) process's thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(1, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
    let mut x = 0u64;
    loop {
        x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
    }
}

/// How the viewer pulls.
#[derive(Clone, Copy, PartialEq)]
enum Viewer {
    None,
    /// As fast as the server answers.
    FullRate,
    /// As the page does: everything every 100 ms.
    Page,
}

/// The viewer: a child process that asks the view at `addr` for everything the page shows, one
/// request after another on one connection, every `pause_ms` (0: as fast as the server
/// answers), until killed.
fn pull(addr: &str, pause_ms: u64) -> ! {
    use std::io::{BufRead, BufReader, Read, Write};
    let stream = std::net::TcpStream::connect(addr).expect("connect to the view");
    stream.set_nodelay(true).expect("TCP_NODELAY");
    let mut reader = BufReader::new(stream.try_clone().expect("clone the socket"));
    let mut writer = stream;
    let mut body = Vec::new();
    loop {
        for path in ["/api/state", "/api/shot", "/api/frame.png"] {
            // One write per request, as a browser sends it.
            let request = format!("GET {path} HTTP/1.1\r\nHost: bench\r\n\r\n");
            writer.write_all(request.as_bytes()).expect("request");
            let mut length = 0usize;
            loop {
                let mut line = String::new();
                reader.read_line(&mut line).expect("response head");
                if let Some(v) = line.strip_prefix("Content-Length: ") {
                    length = v.trim().parse().expect("a length");
                }
                if line == "\r\n" {
                    break;
                }
            }
            body.resize(length, 0);
            reader.read_exact(&mut body).expect("response body");
        }
        std::thread::sleep(Duration::from_millis(pause_ms));
    }
}

/// One run: the report, CPU per second of run (this process), peak RSS \[MB\], and with a
/// view, the requests it answered per second.
fn run(label: &str, realtime: bool, seconds: u64, viewer: Viewer) -> (RunReport, f64, f64, f64) {
    let view = viewer != Viewer::None;
    let mut config = Config::default();
    config.executor.cpu_core = 0;
    config.executor.report_interval_s = 10.0;
    if realtime {
        config.executor.realtime_priority = 50;
        config.executor.lock_memory = true;
    }
    let (width, height) = (config.camera.width, config.camera.height);
    let period_ns = config.executor.period_ns();
    let start_ns = MonotonicClock.now_ns();
    let camera = ClockedCamera {
        image: (0..(width * height * 3) as usize)
            .map(|i| (i % 251) as u8)
            .collect(),
        width,
        height,
        // Frames complete 5 ms before each release, so each cycle finds exactly one.
        origin_ns: None,
        lead_ns: 5_000_000,
        period_ns,
        last_index: None,
        stats: CaptureStats::default(),
    };
    let drive = RecordingDrive::new(0); // counts, stores nothing
    let session = view.then(|| Session::start(&config, "127.0.0.1:0", WorldKind::Robot).unwrap());
    let tap = session.as_ref().and_then(|s| s.live().tap);
    let tapped = tap.clone();
    let perceive = move |frame: &Frame<'_>, now_ns: u64| {
        let e = perceive(frame, now_ns);
        if let Some(tap) = &tapped {
            tap.offer_frame(frame, now_ns, None, &e);
        }
        e
    };
    let mut ex = Executor::new(
        &config,
        camera,
        drive,
        MonotonicClock,
        perceive,
        controller(),
    )
    .with_observer(tap.clone().map(TapObserver));
    if let Some(tap) = &tap {
        let shape = FrameShape::of_camera(&config);
        let camera = config.camera_projection(width, height);
        tap.prepare(shape, None, ex.snapshot(), camera);
    }
    let mut viewer = session.as_ref().map(|s| {
        Command::new(std::env::current_exe().expect("own path"))
            .args(["--pull", &s.addr().to_string()])
            .arg(if viewer == Viewer::Page { "100" } else { "0" })
            .spawn()
            .expect("spawn the viewer")
    });
    let before = rusage();
    let wall_start = MonotonicClock.now_ns();
    let report = ex.run(RunLimits::until_ns(start_ns + seconds * 1_000_000_000));
    let wall_s = (MonotonicClock.now_ns() - wall_start) as f64 / 1e9;
    let after = rusage();
    if let Some(v) = &mut viewer {
        let _ = v.kill();
        let _ = v.wait();
    }
    let requests_per_s = session
        .as_ref()
        .map_or(0.0, |s| s.traffic().0 as f64 / wall_s);
    let cpu_per_s = (cpu_s(&after) - cpu_s(&before)) / wall_s;
    let rss_mb = peak_rss_kb() as f64 / 1024.0;
    println!("== {label}\n{}", report.to_text());
    (report, cpu_per_s, rss_mb, requests_per_s)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.iter().any(|a| a == "--burn") {
        burn();
    }
    if let Some(i) = args.iter().position(|a| a == "--pull") {
        pull(&args[i + 1], args[i + 2].parse().expect("a pause in ms"));
    }
    // `cargo bench` passes `--bench`; anything else we ignore.
    let seconds: u64 = std::env::var("DUCKLANE_BENCH_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    let mut child = burner();
    std::thread::sleep(Duration::from_millis(200));
    let results = [
        // Peak RSS only grows within the process: the page's run comes before the others'.
        ("normal scheduler", false, Viewer::None),
        ("normal + page at 10 Hz", false, Viewer::Page),
        ("normal + viewer", false, Viewer::FullRate),
        ("SCHED_FIFO 50 + mlockall", true, Viewer::None),
        ("SCHED_FIFO + viewer", true, Viewer::FullRate),
    ]
    .map(|(label, realtime, view)| (label, run(label, realtime, seconds, view)));
    let _ = child.kill();
    let _ = child.wait();
    println!(
        "\n{:<26} {:>6} {:>7} {:>10} {:>10} {:>9} {:>8} {:>9}  (target: 0 misses, p99 < 0.5 ms, < 3 %, < 16 MB; with a viewer: the same)",
        "executor_realtime", "cycles", "misses", "jit p99", "jit max", "CPU", "RSS", "view req/s"
    );
    for (label, (report, cpu_per_s, rss_mb, requests_per_s)) in &results {
        let j = report.monitor.stages.jitter.summary();
        println!(
            "{:<26} {:>6} {:>7} {:>7.3} ms {:>7.3} ms {:>7.2} % {:>5.1} MB {:>9.0}{}",
            label,
            report.monitor.counters.cycles,
            report.monitor.counters.deadline_misses,
            j.p99_ns as f64 / 1e6,
            j.max_ns as f64 / 1e6,
            cpu_per_s * 100.0,
            rss_mb,
            requests_per_s,
            if report.realtime.warnings.is_empty() {
                ""
            } else {
                "  (real-time settings refused, see warnings)"
            }
        );
    }
    for (i, j) in [(0, 1), (0, 2), (3, 4)] {
        let ((without, a), (with, b)) = (&results[i], &results[j]);
        let (ja, jb) = (
            a.0.monitor.stages.jitter.summary(),
            b.0.monitor.stages.jitter.summary(),
        );
        println!(
            "view cost ({with} vs {without}): CPU {:+.2} % of a core, peak RSS {:+.1} MB, \
             misses {:+}, jitter p99 {:+.3} ms",
            (b.1 - a.1) * 100.0,
            b.2 - a.2,
            b.0.monitor.counters.deadline_misses as i64
                - a.0.monitor.counters.deadline_misses as i64,
            (jb.p99_ns as f64 - ja.p99_ns as f64) / 1e6,
        );
    }
}
