//! Format negotiation: what was asked for against what the driver granted.
//!
//! V4L2's `VIDIOC_S_FMT` never fails for an unsupported size or format: the driver adjusts the
//! request to something it can do and returns that. The vision pipeline's buffers are sized from
//! the configuration at start-up, so a granted format that differs in pixel format or size is an
//! error that says what the device offers and which keys to change; a larger stride (row padding)
//! or a larger image size are fine, [`crate::Frame`] handles padding.

use crate::PixelFormat;

/// What the configuration asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Requested {
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
}

/// What `VIDIOC_S_FMT` returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Granted {
    pub width: u32,
    pub height: u32,
    pub fourcc: [u8; 4],
    /// `bytesperline`.
    pub stride: u32,
    /// `sizeimage`.
    pub size: u32,
}

/// The frame geometry the stream will deliver.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Geometry {
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
    pub stride: usize,
    /// Bytes a complete frame needs (the last row without padding).
    pub frame_bytes: usize,
}

/// Why a granted format cannot be used.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FormatMismatch {
    #[error(
        "the camera offers pixel format {granted:?} instead of {requested} ({requested_code:?}); \
         set camera.pixel_format to one the device supports (`v4l2-ctl --list-formats-ext`)"
    )]
    PixelFormat {
        requested: PixelFormat,
        requested_code: String,
        granted: String,
    },
    #[error(
        "the camera offers {granted_w}x{granted_h} instead of {requested_w}x{requested_h}; set \
         camera.width = {granted_w} and camera.height = {granted_h} (or a size the device lists \
         in `v4l2-ctl --list-formats-ext`)"
    )]
    Size {
        requested_w: u32,
        requested_h: u32,
        granted_w: u32,
        granted_h: u32,
    },
    #[error(
        "the driver reports {stride} bytes per line and {size} bytes per image, too small for \
         {width}x{height} {format}"
    )]
    TooSmall {
        width: u32,
        height: u32,
        format: PixelFormat,
        stride: u32,
        size: u32,
    },
}

fn code(c: [u8; 4]) -> String {
    c.iter()
        .map(|&b| if b.is_ascii_graphic() { b as char } else { '?' })
        .collect()
}

/// Accept `granted` for `requested`, or say why not.
pub fn negotiate(requested: Requested, granted: Granted) -> Result<Geometry, FormatMismatch> {
    if granted.fourcc != requested.format.fourcc() {
        return Err(FormatMismatch::PixelFormat {
            requested: requested.format,
            requested_code: code(requested.format.fourcc()),
            granted: code(granted.fourcc),
        });
    }
    if (granted.width, granted.height) != (requested.width, requested.height) {
        return Err(FormatMismatch::Size {
            requested_w: requested.width,
            requested_h: requested.height,
            granted_w: granted.width,
            granted_h: granted.height,
        });
    }
    let min = requested.format.min_stride(requested.width);
    // Some drivers leave bytesperline 0 for packed formats: it then means "no padding".
    let stride = if granted.stride == 0 {
        min
    } else {
        granted.stride as usize
    };
    let frame_bytes = stride * (requested.height as usize - 1) + min;
    if stride < min || (granted.size as usize) < frame_bytes {
        return Err(FormatMismatch::TooSmall {
            width: requested.width,
            height: requested.height,
            format: requested.format,
            stride: granted.stride,
            size: granted.size,
        });
    }
    Ok(Geometry {
        width: requested.width,
        height: requested.height,
        format: requested.format,
        stride,
        frame_bytes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(format: PixelFormat) -> Requested {
        Requested {
            width: 640,
            height: 480,
            format,
        }
    }

    fn granted(fourcc: &[u8; 4], w: u32, h: u32, stride: u32, size: u32) -> Granted {
        Granted {
            width: w,
            height: h,
            fourcc: *fourcc,
            stride,
            size,
        }
    }

    #[test]
    fn exact_grants_are_accepted_for_every_format() {
        for f in PixelFormat::ALL {
            let stride = f.min_stride(640) as u32;
            let g =
                negotiate(req(f), granted(&f.fourcc(), 640, 480, stride, stride * 480)).unwrap();
            assert_eq!(g.stride, stride as usize);
            assert_eq!(g.frame_bytes, stride as usize * 480);
        }
    }

    #[test]
    fn row_padding_is_accepted() {
        // RG10 at 1280 px: 2560 bytes of pixels, a driver aligning rows to 4096 bytes.
        let r = Requested {
            width: 1280,
            height: 720,
            format: PixelFormat::BayerRggb10,
        };
        let g = negotiate(r, granted(b"RG10", 1280, 720, 4096, 4096 * 720)).unwrap();
        assert_eq!(g.stride, 4096);
        assert_eq!(g.frame_bytes, 4096 * 719 + 2560);
        // bytesperline 0 means unpadded.
        let g = negotiate(
            req(PixelFormat::Grey),
            granted(b"GREY", 640, 480, 0, 640 * 480),
        );
        assert_eq!(g.unwrap().stride, 640);
    }

    #[test]
    fn another_pixel_format_is_refused_with_both_codes() {
        let e = negotiate(
            req(PixelFormat::Yuyv),
            granted(b"MJPG", 640, 480, 0, 100_000),
        )
        .unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("\"MJPG\"") && msg.contains("yuyv (YUYV)"),
            "{msg}"
        );
    }

    #[test]
    fn another_size_is_refused_naming_the_keys_to_change() {
        let e = negotiate(
            req(PixelFormat::BayerRggb10),
            granted(b"RG10", 1280, 720, 2560, 2560 * 720),
        )
        .unwrap_err();
        assert_eq!(
            e,
            FormatMismatch::Size {
                requested_w: 640,
                requested_h: 480,
                granted_w: 1280,
                granted_h: 720
            }
        );
        assert!(
            e.to_string()
                .contains("camera.width = 1280 and camera.height = 720")
        );
    }

    #[test]
    fn too_small_buffers_are_refused() {
        let e = negotiate(
            req(PixelFormat::Rgb24),
            granted(b"RGB3", 640, 480, 1920, 1920 * 479),
        );
        assert!(matches!(e, Err(FormatMismatch::TooSmall { .. })));
        let e = negotiate(
            req(PixelFormat::Rgb24),
            granted(b"RGB3", 640, 480, 1000, 1920 * 480),
        );
        assert!(matches!(e, Err(FormatMismatch::TooSmall { .. })));
    }
}
