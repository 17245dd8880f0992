//! Our own mmap streaming on `v4l`'s raw ioctl layer. `v4l::io::mmap::Stream` cannot drain to
//! the newest buffer (its buffers are private, it queues one buffer if started by hand, and it
//! re-queues a timed-out index, which the driver rejects with EINVAL: v4l issues #58 and #89, and irlume PR #788),
//! so this
//! does REQBUFS/QUERYBUF/mmap/QBUF/STREAMON itself and implements [`BufferQueue`] for the drain.

use std::io;
use std::mem;
use std::os::raw::c_void;

use v4l::v4l_sys::{
    v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE as CAPTURE, v4l2_buffer,
    v4l2_memory_V4L2_MEMORY_MMAP as MMAP, v4l2_requestbuffers,
};
use v4l::v4l2::{self, vidioc};

use super::queue::{BufferQueue, Dequeued, capture_time_ns};
use crate::HalError;

pub(super) const DEVICE: &str = "camera";

/// `ioctl`, retried on EINTR.
pub(super) fn xioctl<T>(fd: i32, request: vidioc::_IOC_TYPE, arg: &mut T) -> io::Result<()> {
    loop {
        // SAFETY: `arg` is the argument struct `request` expects, valid and writable.
        match unsafe { v4l2::ioctl(fd, request, arg as *mut T as *mut c_void) } {
            Err(e) if e.raw_os_error() == Some(libc::EINTR) => continue,
            r => return r,
        }
    }
}

struct Mapping {
    ptr: *mut u8,
    len: usize,
}

/// The mapped buffers of a streaming capture device. Dropping it stops the stream and unmaps.
pub(super) struct MmapStream {
    fd: i32,
    maps: Vec<Mapping>,
}

// SAFETY: the mappings are owned by this struct alone and only read through `&self`; moving the
// stream to another thread moves that ownership with it.
unsafe impl Send for MmapStream {}

impl MmapStream {
    /// Request `count` buffers (the driver may grant more), map and queue them all, stream on.
    pub(super) fn start(fd: i32, count: u32) -> Result<MmapStream, (&'static str, io::Error)> {
        // SAFETY: zeroed is a valid bit pattern for these plain C structs.
        let mut req: v4l2_requestbuffers = unsafe { mem::zeroed() };
        req.count = count;
        req.type_ = CAPTURE;
        req.memory = MMAP;
        xioctl(fd, vidioc::VIDIOC_REQBUFS, &mut req).map_err(|e| ("VIDIOC_REQBUFS (mmap)", e))?;
        if req.count < 2 {
            return Err((
                "VIDIOC_REQBUFS granted fewer than 2 buffers",
                io::Error::from_raw_os_error(libc::ENOMEM),
            ));
        }
        let mut stream = MmapStream {
            fd,
            maps: Vec::with_capacity(req.count as usize),
        };
        for index in 0..req.count {
            let mut b = buffer(index);
            xioctl(fd, vidioc::VIDIOC_QUERYBUF, &mut b).map_err(|e| ("VIDIOC_QUERYBUF", e))?;
            // SAFETY: mapping the buffer the driver just described, at its offset and length.
            let ptr = unsafe {
                v4l2::mmap(
                    std::ptr::null_mut(),
                    b.length as usize,
                    libc::PROT_READ,
                    libc::MAP_SHARED,
                    fd,
                    b.m.offset as libc::off_t,
                )
            }
            .map_err(|e| ("mmap of a capture buffer", e))?;
            stream.maps.push(Mapping {
                ptr: ptr as *mut u8,
                len: b.length as usize,
            });
        }
        for index in 0..req.count {
            stream.queue_index(index).map_err(|e| ("VIDIOC_QBUF", e))?;
        }
        let mut ty = CAPTURE as i32;
        xioctl(fd, vidioc::VIDIOC_STREAMON, &mut ty).map_err(|e| ("VIDIOC_STREAMON", e))?;
        Ok(stream)
    }

    pub(super) fn buffers(&self) -> u32 {
        self.maps.len() as u32
    }

    /// The bytes of buffer `index`, `len` of them (bytesused, already checked by the drain).
    pub(super) fn data(&self, index: u32, len: usize) -> &[u8] {
        let m = &self.maps[index as usize];
        // SAFETY: the mapping is live for as long as `self`; the driver writes a buffer only while
        // it is queued, and this one was dequeued and stays so while the returned borrow lives
        // (it is requeued only by `Drain::next`, which needs `&mut` of the camera).
        unsafe { std::slice::from_raw_parts(m.ptr, len.min(m.len)) }
    }

    fn queue_index(&mut self, index: u32) -> io::Result<()> {
        let mut b = buffer(index);
        xioctl(self.fd, vidioc::VIDIOC_QBUF, &mut b)
    }

    /// The queue, seen at time `now_ns` (the fallback timestamp).
    pub(super) fn queue(&mut self, now_ns: u64) -> Queue<'_> {
        Queue {
            stream: self,
            now_ns,
        }
    }
}

fn buffer(index: u32) -> v4l2_buffer {
    // SAFETY: zeroed is a valid bit pattern for this plain C struct.
    let mut b: v4l2_buffer = unsafe { mem::zeroed() };
    b.index = index;
    b.type_ = CAPTURE;
    b.memory = MMAP;
    b
}

impl Drop for MmapStream {
    fn drop(&mut self) {
        let mut ty = CAPTURE as i32;
        let _ = xioctl(self.fd, vidioc::VIDIOC_STREAMOFF, &mut ty);
        for m in &self.maps {
            // SAFETY: unmapping exactly what `start` mapped; no borrow of it outlives `self`.
            let _ = unsafe { v4l2::munmap(m.ptr as *mut c_void, m.len) };
        }
    }
}

/// [`BufferQueue`] over the stream's fd (opened O_NONBLOCK by `v4l::Device`).
pub(super) struct Queue<'a> {
    stream: &'a mut MmapStream,
    now_ns: u64,
}

impl BufferQueue for Queue<'_> {
    fn dequeue(&mut self) -> Result<Option<Dequeued>, HalError> {
        let mut b = buffer(0);
        match xioctl(self.stream.fd, vidioc::VIDIOC_DQBUF, &mut b) {
            Ok(()) => Ok(Some(Dequeued {
                index: b.index,
                bytesused: b.bytesused,
                flags: b.flags,
                sequence: b.sequence,
                timestamp_ns: capture_time_ns(
                    b.flags,
                    b.timestamp.tv_sec,
                    b.timestamp.tv_usec,
                    self.now_ns,
                ),
            })),
            Err(e) if e.raw_os_error() == Some(libc::EAGAIN) => Ok(None),
            Err(e) => Err(HalError::from_io(DEVICE, "VIDIOC_DQBUF failed", &e)),
        }
    }

    fn queue(&mut self, index: u32) -> Result<(), HalError> {
        self.stream
            .queue_index(index)
            .map_err(|e| HalError::from_io(DEVICE, "VIDIOC_QBUF failed", &e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bindgen_layout_matches_the_kernel_abi() {
        // 64-bit Linux (x86_64 and aarch64 alike): struct v4l2_buffer is 88 bytes, with the
        // timestamp at offset 24 and the sequence at 56. A cross build that picked up the wrong
        // headers would fail here under qemu-user.
        assert_eq!(mem::size_of::<v4l2_buffer>(), 88);
        assert_eq!(mem::offset_of!(v4l2_buffer, timestamp), 24);
        assert_eq!(mem::offset_of!(v4l2_buffer, sequence), 56);
        assert_eq!(mem::size_of::<v4l2_requestbuffers>(), 20);
    }
}
