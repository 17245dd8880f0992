//! A world driven by a stream of recorded or external cycles, in lockstep: one item of the
//! stream per control cycle, virtual time taken from the items.
//!
//! Two worlds are built on it: [`pipe`], the pipe bridge (frames from an external simulator on
//! stdin, commands to stdout; `run --world pipe`), and [`replay`] (cycles from a log, commands
//! compared with the recorded ones; `ducklane replay`). Both hand the *real* executor a [`Camera`], a [`Clock`] and a [`Drive`] over one shared
//! [`Lockstep`] state, so the loop that drives the robot is the loop that is replayed.
//!
//! Semantics, per item:
//! * the clock reads the item's time; `sleep_until_ns` moves to the next item once the current
//!   one has been answered (a command was sent), so each cycle sees exactly one item;
//! * the camera returns the item's frame once (if it has one), then `None`;
//! * the drive answers the item through the [`CommandSink`]; a second command in the same cycle
//!   (the executor's final stop) is answered only if the item has not been answered yet;
//! * the end of the stream is [`FaultKind::EndOfStream`] (a normal end for the executor); bad
//!   input is [`FaultKind::BadData`], with the full message kept for the caller to print.

pub mod pipe;
pub mod replay;

use std::sync::{Arc, Mutex, MutexGuard};

use crate::hal::{
    Camera, CaptureStats, Clock, Drive, EmergencyStop, FaultKind, Frame, HalError, WheelDuty,
};

/// One cycle's worth of input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Item {
    /// The loop-clock time of this cycle \[ns\].
    pub now_ns: u64,
    /// Whether [`ItemSource::frame`] has a frame for this item.
    pub has_frame: bool,
    /// The sequence number the answer refers to (the frame's, or the recorded cycle's).
    pub sequence: u64,
    /// What the recorded run commanded in this cycle (replay only).
    pub recorded_command: Option<WheelDuty>,
}

/// Where the items come from. `advance` may block (reading a pipe) and may allocate only while
/// sizing its buffer at the first frame.
pub trait ItemSource: Send {
    /// Move to the next item; `Ok(None)` at the end of the stream; `Err(message)` on bad input.
    fn advance(&mut self) -> Result<Option<Item>, String>;
    /// The current item's frame (valid after `advance` returned an item with `has_frame`).
    fn frame(&self) -> Option<Frame<'_>>;
}

/// Where the commands go.
pub trait CommandSink: Send {
    /// Answer `item` with `duty`. `Err(message)` ends the run as a fault.
    fn command(&mut self, item: &Item, duty: WheelDuty) -> Result<(), String>;
    /// The input was bad: send whatever "stop" means to the other side, once.
    fn abort(&mut self);
}

struct State<S, K> {
    source: S,
    sink: K,
    now_ns: u64,
    item: Item,
    started: bool,
    answered: bool,
    frame_taken: bool,
    ended: bool,
    error: Option<String>,
    stats: CaptureStats,
}

impl<S: ItemSource, K: CommandSink> State<S, K> {
    fn advance(&mut self) {
        if self.ended {
            return;
        }
        match self.source.advance() {
            Ok(Some(item)) => {
                self.now_ns = self.now_ns.max(item.now_ns);
                self.item = item;
                self.started = true;
                self.answered = false;
                self.frame_taken = !item.has_frame;
            }
            Ok(None) => self.ended = true,
            Err(message) => {
                self.ended = true;
                self.error = Some(message);
                self.sink.abort();
            }
        }
    }

    fn ensure_started(&mut self) {
        if !self.started && !self.ended {
            self.advance();
        }
    }
}

/// The shared state of a lockstep world; [`Lockstep::parts`] hands out the camera, clock and
/// drive that the executor takes separately.
pub struct Lockstep<S, K> {
    state: Arc<Mutex<State<S, K>>>,
}

impl<S, K> Clone for Lockstep<S, K> {
    fn clone(&self) -> Self {
        Lockstep {
            state: Arc::clone(&self.state),
        }
    }
}

impl<S: ItemSource + 'static, K: CommandSink + 'static> Lockstep<S, K> {
    pub fn new(source: S, sink: K) -> Self {
        Lockstep {
            state: Arc::new(Mutex::new(State {
                source,
                sink,
                now_ns: 0,
                item: Item {
                    now_ns: 0,
                    has_frame: false,
                    sequence: 0,
                    recorded_command: None,
                },
                started: false,
                answered: false,
                frame_taken: true,
                ended: false,
                error: None,
                stats: CaptureStats::default(),
            })),
        }
    }

    fn lock(&self) -> MutexGuard<'_, State<S, K>> {
        // Uncontended (one loop thread); a poisoned lock means a panic elsewhere: keep going so
        // the stop still gets out.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The bad-input message, if the stream ended on one.
    pub fn error(&self) -> Option<String> {
        self.lock().error.clone()
    }

    /// Run `f` on the command sink (e.g. to read a replay's comparison after the run).
    pub fn with_sink<R>(&self, f: impl FnOnce(&K) -> R) -> R {
        f(&self.lock().sink)
    }

    /// Run `f` on the item source (e.g. to read how far a log was read).
    pub fn with_source<R>(&self, f: impl FnOnce(&S) -> R) -> R {
        f(&self.lock().source)
    }
}

/// The camera view of a [`Lockstep`] world.
pub struct LockstepCamera<S, K> {
    world: Lockstep<S, K>,
    /// Where the current frame is copied so it can be lent out while the lock is released.
    frame_bytes: Vec<u8>,
}

impl<S: ItemSource + 'static, K: CommandSink + 'static> Lockstep<S, K> {
    /// The camera (frames), the clock (virtual time) and the drive (commands) of this world.
    /// `max_frame_bytes` sizes the camera's frame buffer once, here.
    pub fn parts(
        &self,
        max_frame_bytes: usize,
    ) -> (LockstepCamera<S, K>, Lockstep<S, K>, Lockstep<S, K>) {
        (
            LockstepCamera {
                world: self.clone(),
                frame_bytes: Vec::with_capacity(max_frame_bytes),
            },
            self.clone(),
            self.clone(),
        )
    }
}

impl<S: ItemSource + 'static, K: CommandSink + 'static> Camera for LockstepCamera<S, K> {
    fn latest(&mut self) -> Result<Option<Frame<'_>>, HalError> {
        let mut st = self.world.lock();
        st.ensure_started();
        if st.error.is_some() {
            return Err(HalError::new(
                FaultKind::BadData,
                "input stream",
                "bad input",
            ));
        }
        if st.ended {
            return Err(HalError::new(
                FaultKind::EndOfStream,
                "input stream",
                "end of stream",
            ));
        }
        if st.frame_taken {
            return Ok(None);
        }
        st.frame_taken = true;
        let Some(frame) = st.source.frame() else {
            return Ok(None);
        };
        let data = frame.data();
        if data.len() > self.frame_bytes.capacity() {
            return Err(HalError::new(
                FaultKind::BadData,
                "input stream",
                "frame larger than the buffer sized at start-up",
            ));
        }
        self.frame_bytes.clear();
        self.frame_bytes.extend_from_slice(data);
        let (w, h, stride, format, seq, t) = (
            frame.width(),
            frame.height(),
            frame.stride(),
            frame.format(),
            frame.sequence,
            frame.timestamp_ns,
        );
        st.stats.delivered += 1;
        drop(st);
        Frame::new(&self.frame_bytes, w, h, stride, format, seq, t)
            .map(Some)
            .map_err(|_| HalError::new(FaultKind::BadData, "input stream", "not a frame"))
    }

    fn stats(&self) -> CaptureStats {
        self.world.lock().stats
    }
}

impl<S: ItemSource + 'static, K: CommandSink + 'static> Clock for Lockstep<S, K> {
    fn now_ns(&self) -> u64 {
        let mut st = self.lock();
        st.ensure_started();
        st.now_ns
    }

    fn sleep_until_ns(&self, deadline_ns: u64) {
        let mut st = self.lock();
        st.ensure_started();
        // Time is the stream's, not the schedule's: the deadline is not waited for. (Replay
        // reproduces the recorded cycle times exactly; a pipe's simulator sets the pace.)
        let _ = deadline_ns;
        if st.answered {
            st.advance();
        }
    }
}

impl<S: ItemSource + 'static, K: CommandSink + 'static> Drive for Lockstep<S, K> {
    fn set(&mut self, duty: WheelDuty) -> Result<(), HalError> {
        let mut st = self.lock();
        if st.answered || !st.started || st.ended {
            return Ok(());
        }
        st.answered = true;
        let item = st.item;
        st.sink.command(&item, duty).map_err(|message| {
            st.error = Some(message);
            HalError::new(FaultKind::Io, "output stream", "cannot send the command")
        })
    }

    fn stop(&mut self) -> Result<(), HalError> {
        let unanswered = {
            let st = self.lock();
            st.started && !st.answered && !st.ended
        };
        if unanswered {
            self.set(WheelDuty::STOP)?;
        }
        Ok(())
    }

    fn emergency_stop(&self) -> Arc<dyn EmergencyStop> {
        Arc::new(NoEmergencyStop)
    }
}

/// A lockstep world has no motors to stop from another thread: its only output is the command
/// stream, written by the loop; a stalled loop simply stops answering.
struct NoEmergencyStop;

impl EmergencyStop for NoEmergencyStop {
    fn stop_now(&self) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hal::PixelFormat;
    use crate::lockstep::pipe::protocol::{COMMAND_LEN, FrameHeader, decode_command};
    use crate::lockstep::pipe::stdio::{PipeSink, PipeSource};

    fn stream(times: &[u64]) -> Vec<u8> {
        let mut v = Vec::new();
        for (i, &t) in times.iter().enumerate() {
            let h = FrameHeader {
                sequence: i as u32 + 10,
                t_ns: t,
                width: 4,
                height: 2,
                format: PixelFormat::Grey,
                payload_len: 8,
            };
            v.extend(h.encode());
            v.extend([i as u8; 8]);
        }
        v
    }

    type PipeWorld = Lockstep<PipeSource<std::io::Cursor<Vec<u8>>>, PipeSink<Vec<u8>>>;

    fn world(bytes: Vec<u8>) -> PipeWorld {
        Lockstep::new(
            PipeSource::new(std::io::Cursor::new(bytes)),
            PipeSink::new(Vec::new()),
        )
    }

    fn commands(w: &PipeWorld) -> Vec<(u32, u64, WheelDuty)> {
        w.with_sink(|s| {
            s.output()
                .chunks_exact(COMMAND_LEN)
                .map(|c| decode_command(c.try_into().unwrap()).unwrap())
                .collect()
        })
    }

    /// What the executor does each cycle: sleep, capture, actuate.
    fn cycle(
        cam: &mut impl Camera,
        clock: &impl Clock,
        drive: &mut impl Drive,
        duty: WheelDuty,
    ) -> Result<Option<(u64, u8)>, HalError> {
        clock.sleep_until_ns(0);
        let got = cam.latest()?.map(|f| (f.timestamp_ns, f.row(0)[0]));
        drive.set(duty)?;
        Ok(got)
    }

    #[test]
    fn one_item_per_cycle_time_from_the_stream_one_command_per_frame() {
        let w = world(stream(&[1_000, 34_000, 67_000]));
        let (mut cam, clock, mut drive) = w.parts(64);
        assert_eq!(
            clock.now_ns(),
            1_000,
            "time is the first frame's before the first cycle"
        );
        for (i, t) in [1_000u64, 34_000, 67_000].into_iter().enumerate() {
            let got = cycle(
                &mut cam,
                &clock,
                &mut drive,
                WheelDuty::new(0.1 * i as f32, 0.5),
            )
            .unwrap();
            assert_eq!(got, Some((t, i as u8)));
            assert_eq!(clock.now_ns(), t);
            assert!(cam.latest().unwrap().is_none(), "a frame is delivered once");
            drive.set(WheelDuty::new(0.9, 0.9)).unwrap(); // a second command in the cycle: ignored
        }
        let end = cycle(&mut cam, &clock, &mut drive, WheelDuty::STOP).unwrap_err();
        assert_eq!(end.kind, FaultKind::EndOfStream);
        drive.stop().unwrap();
        let cmds = commands(&w);
        assert_eq!(
            cmds.len(),
            3,
            "exactly one command per frame, none after EOF"
        );
        assert_eq!(cmds[1], (11, 34_000, WheelDuty::new(0.1, 0.5)));
        assert!(w.error().is_none());
    }

    #[test]
    fn bad_input_is_a_bad_data_fault_with_a_message_and_a_stop_command() {
        let mut bytes = stream(&[1_000, 2_000]);
        let n = bytes.len();
        bytes[n - 36..n - 32].copy_from_slice(b"JUNK");
        let w = world(bytes);
        let (mut cam, clock, mut drive) = w.parts(64);
        cycle(&mut cam, &clock, &mut drive, WheelDuty::new(0.4, 0.4)).unwrap();
        let err = cycle(&mut cam, &clock, &mut drive, WheelDuty::new(0.4, 0.4)).unwrap_err();
        assert_eq!(err.kind, FaultKind::BadData);
        assert_eq!(
            w.error().as_deref(),
            Some("stdin: frame 1 at byte 36: bad magic \"JUNK\", expected \"DLF1\"")
        );
        drive.stop().unwrap();
        let cmds = commands(&w);
        assert_eq!(cmds.len(), 2);
        assert_eq!(
            cmds[1],
            (10, 1_000, WheelDuty::STOP),
            "the stop command after bad input"
        );
    }
}
