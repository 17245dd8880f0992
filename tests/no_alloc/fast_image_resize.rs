//! Why `fast_image_resize` is not in the loop (see `src/vision/roi.rs`): measured here with a
//! counting allocator, the second `resize` call on a warmed-up `Resizer` still allocates, for
//! nearest-neighbour and for convolution filters alike, at the ROI's size. If a future version
//! stops allocating this test fails, and the decision deserves another look.

use fast_image_resize::images::Image;
use fast_image_resize::{FilterType, PixelType, ResizeAlg, ResizeOptions, Resizer};

use crate::common::counting_alloc::count_everywhere;

#[test]
fn fast_image_resize_allocates_per_call() {
    let _one_at_a_time = crate::one_at_a_time();
    // The default ROI: the bottom half of a 640x480 RGB frame, to 320x120.
    let src = Image::from_vec_u8(640, 240, vec![77u8; 640 * 240 * 3], PixelType::U8x3).unwrap();
    let mut dst = Image::new(320, 120, PixelType::U8x3);
    let mut counts = Vec::new();
    for alg in [
        ResizeAlg::Nearest,
        ResizeAlg::Convolution(FilterType::Bilinear),
        ResizeAlg::Convolution(FilterType::Box),
    ] {
        let options = ResizeOptions::new().resize_alg(alg);
        let mut resizer = Resizer::new();
        resizer.resize(&src, &mut dst, &options).unwrap();
        let (r, n) = count_everywhere(|| resizer.resize(&src, &mut dst, &options));
        r.unwrap();
        counts.push((alg, n.allocs));
    }
    println!("allocations on the second call: {counts:?}");
    for (alg, n) in counts {
        assert!(
            n > 0,
            "{alg:?} no longer allocates per call: reconsider src/vision/roi.rs"
        );
    }
}
