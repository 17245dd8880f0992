//! The pipe bridge as an external simulator uses it: spawn `ducklane run --world pipe`, write
//! frames of a rendered road on its stdin, read one command per frame from its stdout.

use ducklane::config::Config;
use ducklane::hal::{PixelFormat, WheelDuty};
use ducklane::lockstep::pipe::protocol::{COMMAND_LEN, FrameHeader, decode_command};
use ducklane::sim::world::scene::{
    DEFAULT_PALETTE, FloorTexture, Pose2, Renderer, Scene, encode, frame_len,
};

mod common;

/// A straight lane along +x seen from its centre, `yaw_rad` off the lane direction.
fn road_frame(format: PixelFormat, yaw_rad: f64) -> (u32, u32, Vec<u8>) {
    let scene = Scene::straight_lane(-1.0, 4.0);
    let cam = Config::default().camera.model();
    let texture = FloorTexture::rasterize(&scene, 0.005, 0.2);
    let mut rgb = vec![0; (cam.width * cam.height * 3) as usize];
    Renderer::new(&cam).render_rgb(
        &texture,
        Pose2 {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad,
        },
        &DEFAULT_PALETTE,
        &mut rgb,
    );
    let mut out = vec![0; frame_len(format, cam.width, cam.height)];
    encode(&rgb, cam.width, cam.height, format, &mut out);
    (cam.width, cam.height, out)
}

fn frame_bytes(
    seq: u32,
    t_ns: u64,
    w: u32,
    h: u32,
    format: PixelFormat,
    payload: &[u8],
) -> Vec<u8> {
    let header = FrameHeader {
        sequence: seq,
        t_ns,
        width: w as u16,
        height: h as u16,
        format,
        payload_len: payload.len() as u32,
    };
    let mut v = header.encode().to_vec();
    v.extend_from_slice(payload);
    v
}

/// Run the bridge on `input`; returns (exit code, commands, stderr).
fn bridge(input: Vec<u8>) -> (i32, Vec<(u32, u64, WheelDuty)>, String) {
    bridge_with(&[], input)
}

/// [`bridge`] with `extra` arguments.
fn bridge_with(extra: &[&str], input: Vec<u8>) -> (i32, Vec<(u32, u64, WheelDuty)>, String) {
    let mut cmd = common::ducklane();
    cmd.args(["run", "--world", "pipe"]).args(extra);
    let output = common::finish(cmd, input);
    let out = output.stdout;
    let err = String::from_utf8_lossy(&output.stderr).into_owned();
    assert_eq!(
        out.len() % COMMAND_LEN,
        0,
        "whole commands only: {} bytes",
        out.len()
    );
    let cmds = out
        .chunks_exact(COMMAND_LEN)
        .map(|c| decode_command(c.try_into().unwrap()).expect("command magic"))
        .collect();
    (output.status.code().unwrap_or(-1), cmds, err)
}

const P: u64 = 33_333_333;

#[test]
fn one_command_per_frame_in_lockstep_and_exit_0_at_eof() {
    for format in [
        PixelFormat::Rgb24,
        PixelFormat::Yuyv,
        PixelFormat::BayerRggb10,
    ] {
        let (w, h, straight) = road_frame(format, 0.0);
        let mut input = Vec::new();
        for i in 0..20u32 {
            input.extend(frame_bytes(
                100 + i,
                1_000_000_000 + i as u64 * P,
                w,
                h,
                format,
                &straight,
            ));
        }
        let (code, cmds, err) = bridge(input);
        assert_eq!(code, 0, "{format}: {err}");
        assert_eq!(cmds.len(), 20, "{format}: exactly one command per frame");
        for (i, (seq, t, duty)) in cmds.iter().enumerate() {
            assert_eq!(*seq, 100 + i as u32);
            assert_eq!(
                *t,
                1_000_000_000 + i as u64 * P,
                "virtual time from the frames"
            );
            assert!((-1.0..=1.0).contains(&duty.left) && (-1.0..=1.0).contains(&duty.right));
        }
        let last = cmds.last().unwrap().2;
        assert!(
            last.left > 0.05 && last.right > 0.05,
            "{format}: driving forward on a straight lane: {last:?}"
        );
        assert!(
            (last.left - last.right).abs() < 0.1,
            "{format}: nearly straight: {last:?}"
        );
        assert!(
            err.contains("frames processed") || err.contains("cycles"),
            "report on stderr: {err}"
        );
    }
}

#[test]
fn a_live_view_watches_the_pipe_without_changing_a_command() {
    let (w, h, turned) = road_frame(PixelFormat::Rgb24, -0.2);
    let input: Vec<u8> = (0..20u32)
        .flat_map(|i| {
            frame_bytes(
                i,
                1_000_000_000 + i as u64 * P,
                w,
                h,
                PixelFormat::Rgb24,
                &turned,
            )
        })
        .collect();
    let (code, viewed, err) = bridge_with(&["--view", "127.0.0.1:0"], input.clone());
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("view: http://127.0.0.1:"), "{err}");
    let (_, plain, _) = bridge(input);
    assert_eq!(viewed, plain);
}

#[test]
fn a_recorded_pipe_run_replays_bit_exact_with_the_frames_own_format() {
    // YUYV frames, while the configuration says RGB: the log's header must describe the frames.
    let tmp = tempfile::tempdir().unwrap();
    let [log, json] = ["run.dlog", "run.json"].map(|f| tmp.path().join(f));
    let input: Vec<u8> = (0..30u32)
        .flat_map(|i| {
            let (w, h, frame) = road_frame(PixelFormat::Yuyv, -0.2 + 0.01 * i as f64);
            frame_bytes(i, i as u64 * P, w, h, PixelFormat::Yuyv, &frame)
        })
        .collect();
    let (code, cmds, err) = bridge_with(&["--record", log.to_str().unwrap()], input);
    assert_eq!(code, 0, "{err}");
    assert_eq!(cmds.len(), 30);
    assert!(err.contains("log: 30 records written, 0 dropped"), "{err}");

    let (code, out, err) = common::run(&[
        "replay",
        log.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}\n{err}");
    let c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(c["comparison"]["cycles"].as_u64(), Some(30), "{out}");
    assert_eq!(c["comparison"]["identical"].as_u64(), Some(30), "{out}");
}

#[test]
fn the_robot_turned_right_of_the_lane_is_steered_back_left() {
    // Yaw -0.25 rad: the robot points right of the lane, so it must turn left (right wheel faster).
    let (w, h, frame) = road_frame(PixelFormat::Rgb24, -0.25);
    let mut input = Vec::new();
    for i in 0..15u32 {
        input.extend(frame_bytes(
            i,
            1_000_000_000 + i as u64 * P,
            w,
            h,
            PixelFormat::Rgb24,
            &frame,
        ));
    }
    let (code, cmds, err) = bridge(input);
    assert_eq!(code, 0, "{err}");
    let (_, _, d) = cmds[cmds.len() - 1];
    assert!(d.right > d.left + 0.02, "turning left: {d:?}");
}

#[test]
fn bad_input_sends_a_stop_command_and_exits_with_the_input_code() {
    let (w, h, frame) = road_frame(PixelFormat::Grey, 0.0);
    let mut input = frame_bytes(0, 1_000_000_000, w, h, PixelFormat::Grey, &frame);
    input.extend(frame_bytes(
        1,
        1_000_000_000 + P,
        w,
        h,
        PixelFormat::Grey,
        &frame,
    ));
    let second = frame_bytes(0, 0, w, h, PixelFormat::Grey, &frame).len();
    input[second..second + 4].copy_from_slice(b"NOPE");
    let (code, cmds, err) = bridge(input);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("frame 1 at byte"), "{err}");
    assert!(err.contains("bad magic \"NOPE\""), "{err}");
    assert!(
        err.contains("(exit 3)"),
        "the report names the exit taken: {err}"
    );
    assert_eq!(
        cmds.len(),
        2,
        "the first frame's answer, then the stop: {cmds:?}"
    );
    assert_eq!(cmds[1].2, WheelDuty::STOP);
}

#[test]
fn frame_time_that_jumps_or_goes_backwards_is_an_input_error_answered_with_a_stop() {
    let (w, h, frame) = road_frame(PixelFormat::Grey, 0.0);
    for (times, why) in [
        (
            [1_000_000_000, 1_000_000_000_000_000_000, 1_200_000_000],
            "jumps more than 10 s ahead",
        ),
        (
            [1_000_000_000, 1_000_000_000 + P, 900_000_000],
            "goes backwards",
        ),
        ([u64::MAX, 0, 0], "is beyond 2^62 ns"),
    ] {
        let mut input = Vec::new();
        for (i, t) in times.into_iter().enumerate() {
            input.extend(frame_bytes(i as u32, t, w, h, PixelFormat::Grey, &frame));
        }
        let (code, cmds, err) = bridge(input);
        assert_eq!(code, 3, "{why}: {err}");
        assert!(err.contains(why), "{err}");
        assert_eq!(
            cmds.last().map(|c| c.2),
            Some(WheelDuty::STOP),
            "{why}: {cmds:?}"
        );
    }
}

#[test]
fn a_truncated_payload_and_an_absurd_size_are_input_errors() {
    let (w, h, frame) = road_frame(PixelFormat::Grey, 0.0);
    let mut cut = frame_bytes(0, 1_000_000_000, w, h, PixelFormat::Grey, &frame);
    cut.truncate(cut.len() - 100);
    let (code, cmds, err) = bridge(cut);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("stream ends inside the payload"), "{err}");
    assert_eq!(cmds.len(), 1, "a stop command: {cmds:?}");
    assert_eq!(cmds[0].2, WheelDuty::STOP);

    let mut huge = FrameHeader {
        sequence: 0,
        t_ns: 0,
        width: 8000,
        height: 8000,
        format: PixelFormat::Grey,
        payload_len: 64_000_000,
    }
    .encode()
    .to_vec();
    huge.extend([0u8; 64]);
    let (code, _, err) = bridge(huge);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("larger than 4096x4096"), "{err}");
}

/// The helper every spawning test goes through turns a hung child into a failure that names it
/// (a qemu-user fork child once hung CI for its whole 90 minutes).
#[test]
#[should_panic(expected = "did not finish in 0.2 s and was killed")]
fn a_child_past_its_deadline_is_killed_and_named() {
    let mut sleeper = std::process::Command::new("sleep");
    sleeper.arg("30");
    common::finish_within(sleeper, Vec::new(), std::time::Duration::from_millis(200));
}
