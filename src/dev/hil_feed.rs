//! `ducklane hil-feed` (hidden): the frame feeder of the hardware-in-the-loop VM (`tools/hil/`).
//!
//! It renders one road (straight, left curve or right curve) with the simulator's own renderer
//! ([`crate::sim::world::scene`]) through the camera of the configuration it is given, encodes it in the
//! configured pixel format, and writes it to a V4L2 *output* device (v4l2loopback) at a fixed rate,
//! so that `ducklane run` captures it through its real V4L2 code on the other side.
//!
//! Why a subcommand of the binary under test rather than pre-rendered files fed by a shell loop:
//! the initramfs already carries the static `ducklane` (no second binary, no second link), the
//! frames always match the size, format and camera geometry of the config the run uses (one file,
//! read by both), and the rate comes from absolute `CLOCK_MONOTONIC` deadlines instead of
//! `usleep` plus a fork per frame, which under TCG would cost more than a frame period. The
//! frame is rendered once: in the VM the robot does not move, so every frame of a road is the
//! same picture (v4l2loopback stamps each `write()` with its own time and sequence number).
//!
//! v4l2loopback needs the writer to set the output format (`VIDIOC_S_FMT`) before `write()`;
//! that one ioctl is done here by hand (the capture side, with its streaming and buffers, is the
//! camera driver's business, not the feeder's).

use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::os::fd::AsRawFd as _;
use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, ValueEnum};

use crate::config::Config;
use crate::exit::{self, OrExit, Outcome};
use crate::hal::PixelFormat;
use crate::sim::world::scene::{self, DEFAULT_PALETTE, FloorTexture, Pose2, Renderer, Scene};

/// Which road the robot sees: it stands on the centre of its (right-hand) lane, heading along it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Road {
    Straight,
    /// The lane bends to the left (counter-clockwise) right in front of the robot.
    Left,
    /// The lane bends to the right.
    Right,
}

/// Arguments of `ducklane hil-feed`.
#[derive(Args, Debug)]
pub struct FeedArgs {
    /// Configuration (laid over the defaults) whose \[camera\] section gives the frame size, pixel
    /// format and camera geometry; the same file `ducklane run` is given.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// V4L2 output device to write to (the v4l2loopback node).
    #[arg(long)]
    pub device: PathBuf,
    /// Road to render.
    #[arg(long, value_enum, default_value = "straight")]
    pub road: Road,
    /// Pixel format instead of the config's camera.pixel_format (rgb24, yuyv, grey, rggb8, rg10).
    #[arg(long, value_parser = parse_format)]
    pub format: Option<PixelFormat>,
    /// Frames per second written \[Hz\]; 0.1..=1000.
    #[arg(long, default_value_t = 30.0, value_parser = crate::cli::in_range(0.1, 1000.0))]
    pub rate_hz: f64,
    /// Stop after this many frames; 0 = until killed.
    #[arg(long, default_value_t = 0)]
    pub frames: u64,
    /// Also write the encoded frame to this file, to compare with what a capture reads back.
    #[arg(long)]
    pub dump: Option<PathBuf>,
    /// Overwrite the first 8 bytes of every frame with the CLOCK_MONOTONIC time of its write
    /// [ns, little-endian] (see [`write_stamp`]): the capture benchmark's true frame age, for
    /// drivers that do not flag their timestamps monotonic (v4l2loopback).
    #[arg(long)]
    pub stamp: bool,
}

/// Bytes at the start of a frame that `--stamp` overwrites.
pub const STAMP_BYTES: usize = 8;

/// The write time `--stamp` put into `frame` [ns on CLOCK_MONOTONIC]; `None` if too short.
pub fn write_stamp(frame: &[u8]) -> Option<u64> {
    let bytes: [u8; STAMP_BYTES] = frame.get(..STAMP_BYTES)?.try_into().ok()?;
    Some(u64::from_le_bytes(bytes))
}

fn parse_format(name: &str) -> Result<PixelFormat, String> {
    PixelFormat::from_config_name(name).ok_or_else(|| {
        let allowed: Vec<&str> = PixelFormat::ALL.iter().map(|f| f.config_name()).collect();
        format!(
            "unknown pixel format {name:?}; allowed: {}",
            allowed.join(", ")
        )
    })
}

/// Radius of the lane centre in a curve \[m\]: a gentle bend, the same both ways so that the
/// left and right frames are mirror tests of each other.
pub const CURVE_RADIUS_M: f64 = 1.0;

/// The floor of `road` in world metres, with the robot's lane centre through the origin heading
/// +x. Half a metre of straight lane lies behind the robot; ahead there are 3 m of straight or a
/// half circle of curve.
pub fn road_scene(road: Road) -> Scene {
    let mut scene = match road {
        Road::Straight => Scene::straight_lane(-0.5, 3.0),
        Road::Left | Road::Right => {
            let mut curve = Scene::curved_lane(
                CURVE_RADIUS_M,
                road == Road::Left,
                0.0,
                std::f64::consts::PI,
            );
            curve
                .markings
                .extend(Scene::straight_lane(-0.5, 0.0).markings);
            curve
        }
    };
    // Black road surface under everything drawn, with a tile's margin of mat around it.
    scene.pave(0.3);
    scene
}

/// Render `road` through the camera of `config` in `format`: one tightly packed frame.
pub fn render_frame(config: &Config, road: Road, format: PixelFormat) -> Vec<u8> {
    let camera = config.camera.model();
    let renderer = Renderer::new(&camera);
    let texture = FloorTexture::rasterize(&road_scene(road), 0.005, 0.1);
    let (w, h) = (renderer.width(), renderer.height());
    let mut rgb = vec![0; w as usize * h as usize * 3];
    renderer.render_rgb(&texture, Pose2::default(), &DEFAULT_PALETTE, &mut rgb);
    let mut out = vec![0; scene::frame_len(format, w, h)];
    scene::encode(&rgb, w, h, format, &mut out);
    out
}

/// `ducklane hil-feed`: render, set the device's output format, then write the frame at the
/// given rate until `frames` were written (or forever). A bad config is a usage failure; a
/// device that cannot be opened, refuses the format or fails a write, a hardware one.
pub fn run(args: &FeedArgs) -> Outcome {
    let config = Config::load_or_default(args.config.as_deref()).or_exit(exit::USAGE)?;
    open_and_feed(args, &config).or_exit(exit::HARDWARE)
}

/// The device opened and fed as `args` asks.
fn open_and_feed(args: &FeedArgs, config: &Config) -> anyhow::Result<i32> {
    let format = args.format.unwrap_or(config.camera.pixel_format);
    let (w, h) = (config.camera.width, config.camera.height);
    let mut frame = render_frame(config, args.road, format);
    if let Some(path) = &args.dump {
        std::fs::write(path, &frame)
            .with_context(|| format!("writing the frame to {}", path.display()))?;
    }
    let mut device = OpenOptions::new()
        .write(true)
        .open(&args.device)
        .with_context(|| {
            format!(
                "opening the V4L2 output device {} (is v4l2loopback loaded?)",
                args.device.display()
            )
        })?;
    set_output_format(&device, w, h, format, frame.len()).with_context(|| {
        format!(
            "setting the output format of {} to {w}x{h} {}",
            args.device.display(),
            format.config_name()
        )
    })?;
    eprintln!(
        "hil-feed: {} {w}x{h} {} ({} bytes), {:?} road, {} Hz, {} frames",
        args.device.display(),
        format.config_name(),
        frame.len(),
        args.road,
        args.rate_hz,
        if args.frames == 0 {
            "unlimited".to_string()
        } else {
            args.frames.to_string()
        }
    );
    let written = feed(
        &mut device,
        &mut frame,
        args.rate_hz,
        args.frames,
        args.stamp,
    )
    .with_context(|| format!("writing frames to {}", args.device.display()))?;
    eprintln!("hil-feed: wrote {written} frames");
    Ok(crate::exit::OK)
}

/// Write `frame` once per period on absolute `CLOCK_MONOTONIC` deadlines, skipping (not
/// bursting) periods that were missed; with `stamp`, each write carries its time in its first
/// [`STAMP_BYTES`]. No allocation per frame. Returns the frames written.
fn feed(
    device: &mut File,
    frame: &mut [u8],
    rate_hz: f64,
    frames: u64,
    stamp: bool,
) -> std::io::Result<u64> {
    let period_ns = (1e9 / rate_hz) as u64;
    let mut deadline_ns = monotonic_ns();
    let mut written = 0;
    while frames == 0 || written < frames {
        if stamp && frame.len() >= STAMP_BYTES {
            frame[..STAMP_BYTES].copy_from_slice(&monotonic_ns().to_le_bytes());
        }
        device.write_all(frame)?;
        written += 1;
        deadline_ns += period_ns;
        let now_ns = monotonic_ns();
        if now_ns > deadline_ns {
            deadline_ns += (now_ns - deadline_ns).div_ceil(period_ns) * period_ns;
        }
        sleep_until_ns(deadline_ns);
    }
    Ok(written)
}

fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME. EINTR
    // only makes the next frame early, which the deadline arithmetic absorbs.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    };
}

/// `struct v4l2_pix_format` (linux/videodev2.h).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct PixFormat {
    width: u32,
    height: u32,
    pixelformat: u32,
    field: u32,
    bytesperline: u32,
    sizeimage: u32,
    colorspace: u32,
    priv_: u32,
    flags: u32,
    ycbcr_enc: u32,
    quantization: u32,
    xfer_func: u32,
}

/// The `fmt` union of `struct v4l2_format`: 200 bytes, 8-byte aligned on 64-bit targets
/// because its `v4l2_window` member holds pointers.
#[repr(C)]
union FormatUnion {
    pix: PixFormat,
    raw: [u64; 25],
}

/// `struct v4l2_format`.
#[repr(C)]
struct V4l2Format {
    type_: u32,
    fmt: FormatUnion,
}

const V4L2_BUF_TYPE_VIDEO_OUTPUT: u32 = 2;
const V4L2_FIELD_NONE: u32 = 1;

/// `_IOWR('V', nr, T)` of linux/ioctl.h (x86 and arm64 layout: dir 2 bits, size 14, type 8, nr 8).
const fn iowr(nr: u32, size: usize) -> u64 {
    (3 << 30) | ((size as u64) << 16) | ((b'V' as u64) << 8) | nr as u64
}
const VIDIOC_S_FMT: u64 = iowr(5, std::mem::size_of::<V4l2Format>());

/// `VIDIOC_S_FMT` on the output queue; fails unless the driver grants exactly this format.
fn set_output_format(
    device: &File,
    width: u32,
    height: u32,
    format: PixelFormat,
    frame_len: usize,
) -> std::io::Result<()> {
    let asked = PixFormat {
        width,
        height,
        pixelformat: u32::from_le_bytes(format.fourcc()),
        field: V4L2_FIELD_NONE,
        bytesperline: format.min_stride(width) as u32,
        sizeimage: frame_len as u32,
        ..PixFormat::default()
    };
    let mut f = V4l2Format {
        type_: V4L2_BUF_TYPE_VIDEO_OUTPUT,
        fmt: FormatUnion { raw: [0; 25] },
    };
    f.fmt.pix = asked;
    // SAFETY: `f` is a properly laid out v4l2_format that lives across the call; the request
    // number encodes its size, so the kernel reads and writes exactly that many bytes.
    let r = unsafe { libc::ioctl(device.as_raw_fd(), VIDIOC_S_FMT as _, &mut f) };
    if r < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: the driver filled the `pix` member, the one for video buffer types.
    let got = unsafe { f.fmt.pix };
    if (got.width, got.height, got.pixelformat) != (asked.width, asked.height, asked.pixelformat)
        || (got.sizeimage as usize) < frame_len
    {
        let fourcc = got.pixelformat.to_le_bytes();
        return Err(std::io::Error::other(format!(
            "the driver granted {}x{} {} ({} bytes per frame) instead",
            got.width,
            got.height,
            String::from_utf8_lossy(&fourcc),
            got.sizeimage
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::world::scene::Paint;

    #[test]
    fn v4l2_format_has_the_kernel_layout() {
        assert_eq!(std::mem::size_of::<PixFormat>(), 48);
        assert_eq!(std::mem::size_of::<V4l2Format>(), 208);
        assert_eq!(std::mem::offset_of!(V4l2Format, fmt), 8);
        // linux/videodev2.h: VIDIOC_S_FMT = _IOWR('V', 5, struct v4l2_format) = 0xc0d05605.
        assert_eq!(VIDIOC_S_FMT, 0xc0d0_5605);
    }

    /// Mean column of the pixels of `paint` in the rows between `rows` of a rendered frame.
    fn mean_column(rgb: &[u8], width: usize, rows: std::ops::Range<usize>, paint: Paint) -> f64 {
        let colour = DEFAULT_PALETTE[paint as usize];
        let (mut sum, mut n) = (0usize, 0usize);
        for y in rows {
            for x in 0..width {
                let i = (y * width + x) * 3;
                if rgb[i..i + 3] == colour {
                    sum += x;
                    n += 1;
                }
            }
        }
        assert!(n > 0, "no {paint:?} pixels in these rows");
        sum as f64 / n as f64
    }

    #[test]
    fn curves_bend_the_markings_the_way_they_turn() {
        let config = Config::default();
        let (w, h) = (config.camera.width as usize, config.camera.height as usize);
        let frame = |road| render_frame(&config, road, PixelFormat::Rgb24);
        let (straight, left, right) =
            (frame(Road::Straight), frame(Road::Left), frame(Road::Right));
        // Further ahead (higher in the frame) the markings of a left bend lie left of the
        // straight road's, those of a right bend right of them.
        let near = h * 9 / 10..h;
        let far = h * 6 / 10..h * 7 / 10;
        for paint in [Paint::White, Paint::Yellow] {
            let s_far = mean_column(&straight, w, far.clone(), paint);
            let l_far = mean_column(&left, w, far.clone(), paint);
            let r_far = mean_column(&right, w, far.clone(), paint);
            assert!(l_far < s_far - 10.0, "{paint:?}: {l_far} !< {s_far}");
            assert!(r_far > s_far + 10.0, "{paint:?}: {r_far} !> {s_far}");
        }
        // The robot's own lane: yellow on its left, white on its right.
        assert!(
            mean_column(&straight, w, near.clone(), Paint::Yellow)
                < mean_column(&straight, w, near, Paint::White)
        );
    }

    #[test]
    fn frames_are_encoded_in_the_asked_format() {
        let config = Config::default();
        let (w, h) = (config.camera.width, config.camera.height);
        for format in PixelFormat::ALL {
            let f = render_frame(&config, Road::Left, format);
            assert_eq!(f.len(), scene::frame_len(format, w, h), "{format:?}");
        }
    }

    #[test]
    fn a_file_that_is_not_a_v4l2_device_is_refused_with_the_reason() {
        let file = tempfile::tempfile().unwrap();
        let err = set_output_format(&file, 64, 48, PixelFormat::Yuyv, 64 * 48 * 2).unwrap_err();
        // The kernel says ENOTTY; qemu-user (CI's aarch64 pass) does not forward ioctls it does
        // not know and says ENOSYS. Either way the format is refused with the OS's reason.
        assert!(
            matches!(err.raw_os_error(), Some(libc::ENOTTY) | Some(libc::ENOSYS)),
            "{err}"
        );
    }

    #[test]
    fn the_feeder_writes_the_asked_number_of_frames() {
        let path = tempfile::NamedTempFile::new().unwrap();
        let mut file = path.reopen().unwrap();
        let n = feed(&mut file, &mut [1, 2, 3], 1000.0, 4, false).unwrap();
        drop(file);
        let written = std::fs::read(path.path()).unwrap();
        assert_eq!(n, 4);
        assert_eq!(written, [1, 2, 3].repeat(4));
    }

    #[test]
    fn stamped_frames_carry_their_write_time_and_keep_the_rest() {
        let path = tempfile::NamedTempFile::new().unwrap();
        let mut file = path.reopen().unwrap();
        let before = monotonic_ns();
        let mut frame = [9u8; 12];
        feed(&mut file, &mut frame, 1000.0, 2, true).unwrap();
        let after = monotonic_ns();
        drop(file);
        let written = std::fs::read(path.path()).unwrap();
        let (first, second) = written.split_at(12);
        let (t1, t2) = (write_stamp(first).unwrap(), write_stamp(second).unwrap());
        assert!(
            before <= t1 && t1 < t2 && t2 <= after,
            "{before} {t1} {t2} {after}"
        );
        assert!(t2 - t1 >= 900_000, "one period (1 ms) apart: {}", t2 - t1);
        assert_eq!(first[8..], [9; 4]);
        assert_eq!(write_stamp(&[1, 2]), None);
    }
}
