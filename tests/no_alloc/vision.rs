//! The vision pipeline allocates nothing per frame: a counting global allocator, 20 warm-up
//! frames, then 1000 frames in every pixel format (and the paper's grey mask mode), on rendered
//! roads (straight and curved, several poses, so every stage has work), must allocate zero
//! times.

use ducklane::config::{Config, MaskMode};
use ducklane::hal::{Frame, PixelFormat};
use ducklane::sim::world::scene::{
    DEFAULT_PALETTE, FloorTexture, Pose2, Renderer, Scene, encode, frame_len,
};
use ducklane::vision::Pipeline;

use crate::common::counting_alloc::count_here;

fn scenes() -> Vec<Scene> {
    let behind = 2.0 - std::f64::consts::FRAC_PI_2;
    vec![
        Scene::straight_lane(-1.0, 3.0),
        Scene::curved_lane(0.6, true, behind, std::f64::consts::FRAC_PI_2),
        Scene::default(),
    ]
}

#[test]
fn the_pipeline_allocates_nothing_per_frame_in_any_format() {
    let _one_at_a_time = crate::one_at_a_time();
    let config = Config::default();
    let cam = config.camera.model();
    let (w, h) = (cam.width, cam.height);
    let renderer = Renderer::new(&cam);
    let mut rgb_frames = Vec::new();
    for scene in scenes() {
        let texture = FloorTexture::rasterize(&scene, 0.005, 0.2);
        for (y, yaw) in [(0.0, 0.0), (0.03, 0.15), (-0.02, -0.2)] {
            let mut rgb = vec![0; (w * h * 3) as usize];
            let pose = Pose2 {
                x_m: 0.0,
                y_m: y,
                yaw_rad: yaw,
            };
            renderer.render_rgb(&texture, pose, &DEFAULT_PALETTE, &mut rgb);
            rgb_frames.push(rgb);
        }
    }
    let mut grey_mode = config.clone();
    grey_mode.vision.mask = MaskMode::Grey;
    let runs = PixelFormat::ALL.into_iter().map(|f| (f, &config)).chain([
        (PixelFormat::Grey, &grey_mode),
        (PixelFormat::Rgb24, &grey_mode),
    ]);
    for (format, cfg) in runs {
        let raws: Vec<Vec<u8>> = rgb_frames
            .iter()
            .map(|rgb| {
                let mut raw = vec![0; frame_len(format, w, h)];
                encode(rgb, w, h, format, &mut raw);
                raw
            })
            .collect();
        let mut pipeline = Pipeline::for_frame(cfg, w, h, format).unwrap();
        let mut found = 0u32;
        let run = |n: u64, pipeline: &mut Pipeline, found: &mut u32| {
            for i in 0..n {
                let raw = &raws[(i % raws.len() as u64) as usize];
                let frame =
                    Frame::new(raw, w, h, format.min_stride(w), format, i, i * 33_000_000).unwrap();
                let e = pipeline
                    .process(&frame, i * 33_000_000 + 5_000_000)
                    .unwrap();
                *found += e.found.any() as u32;
            }
        };
        run(20, &mut pipeline, &mut found);
        let ((), counts) = count_here(|| run(1000, &mut pipeline, &mut found));
        let n = counts.allocs;
        assert_eq!(
            n, 0,
            "{format} ({:?} masks): {n} allocations in 1000 frames",
            cfg.vision.mask
        );
        assert!(
            found > 500,
            "{format}: the frames had lines to find ({found} of 1020)"
        );
    }
}
