//! Raw V4L2 bindings: the items of `linux/videodev2.h`, as `v4l2-sys-mit` 0.3.0 generates them
//! with bindgen at build time, but generated once per target and committed (`regenerate.sh`), so
//! a build needs no libclang. Only the two targets ducklane runs on are provided: the
//! development host (x86_64) and the Jetson Nano (aarch64).
#![allow(clippy::all)]
#![allow(deref_nullptr)]
#![allow(non_camel_case_types)]
#![allow(non_snake_case)]
#![allow(non_upper_case_globals)]
#![allow(rustdoc::all)]

#[cfg(all(target_os = "linux", target_arch = "x86_64"))]
include!("bindings/x86_64.rs");
#[cfg(all(target_os = "linux", target_arch = "aarch64"))]
include!("bindings/aarch64.rs");
#[cfg(not(all(target_os = "linux", any(target_arch = "x86_64", target_arch = "aarch64"))))]
compile_error!(
    "hal/v4l2-sys has V4L2 bindings for x86_64 and aarch64 Linux only: run hal/v4l2-sys/regenerate.sh for this target"
);
