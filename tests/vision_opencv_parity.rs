//! Parity of the vision kernels with OpenCV, on fixtures made by
//! `tools/make-opencv-fixtures.py` (opencv-python; see `tests/fixtures/opencv/versions.txt`).
//! Blur and Canny must be bit-exact; HoughLinesP must give the same segments: with the ported
//! `cv::RNG` they come out in the same order with the same endpoints, which is what is asserted
//! (a stronger claim than "within a pixel").

use std::path::PathBuf;

use ducklane::config::Config;
use ducklane::vision::blur::Blur5;
use ducklane::vision::canny::Canny;
use ducklane::vision::colour::ColourMasks;
use ducklane::vision::hough::{Hough, HoughParams, Segments};
use ducklane::vision::spans::{Span, spans_of};
use ducklane::vision::{GreyView, GreyViewMut, Segment};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/opencv")
        .join(name)
}

struct Pgm {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

fn read_pgm(name: &str) -> Pgm {
    let bytes = std::fs::read(fixture(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    // "P5\n<w> <h>\n255\n" then the pixels, as the fixture script writes it.
    let mut fields = Vec::new();
    let mut start = 0;
    let mut pos = 0;
    while fields.len() < 4 {
        if bytes[pos].is_ascii_whitespace() {
            if pos > start {
                fields.push(std::str::from_utf8(&bytes[start..pos]).unwrap().to_string());
            }
            start = pos + 1;
        }
        pos += 1;
    }
    assert_eq!(fields[0], "P5", "{name}");
    let (width, height) = (fields[1].parse().unwrap(), fields[2].parse().unwrap());
    let data = bytes[pos..].to_vec();
    assert_eq!(data.len(), width * height, "{name}");
    Pgm {
        width,
        height,
        data,
    }
}

fn view(p: &Pgm) -> GreyView<'_> {
    GreyView {
        data: &p.data,
        width: p.width,
        height: p.height,
        stride: p.width,
    }
}

fn assert_same_image(name: &str, got: &[u8], want: &Pgm) {
    let diffs: Vec<(usize, usize, u8, u8)> = got
        .iter()
        .zip(&want.data)
        .enumerate()
        .filter(|(_, (a, b))| a != b)
        .map(|(i, (a, b))| (i % want.width, i / want.width, *a, *b))
        .collect();
    assert!(
        diffs.is_empty(),
        "{name}: {} pixels differ from OpenCV, first (x, y, ours, opencv): {:?}",
        diffs.len(),
        &diffs[..diffs.len().min(8)]
    );
}

const SCENES: [&str; 3] = ["scene-0", "scene-1", "scene-2"];

#[test]
fn gaussian_blur_is_bit_exact() {
    for scene in SCENES {
        let src = read_pgm(&format!("{scene}.pgm"));
        let want = read_pgm(&format!("{scene}.blur.pgm"));
        let mut out = vec![0; src.width * src.height];
        Blur5::new(src.width * src.height).run(
            view(&src),
            &spans_of(view(&src)),
            &mut GreyViewMut {
                data: &mut out,
                width: src.width,
                height: src.height,
                stride: src.width,
            },
            &mut vec![Span::EMPTY; src.height],
        );
        assert_same_image(&format!("{scene} blur"), &out, &want);
    }
}

#[test]
fn canny_is_bit_exact() {
    for scene in SCENES {
        let blurred = read_pgm(&format!("{scene}.blur.pgm"));
        let mut canny = Canny::new(blurred.width, blurred.height);
        for (low, high) in [(80, 200), (50, 100), (20, 40)] {
            let want = read_pgm(&format!("{scene}.canny-{low}-{high}.pgm"));
            let mut out = vec![0; blurred.width * blurred.height];
            canny.run(
                view(&blurred),
                &spans_of(view(&blurred)),
                low,
                high,
                &mut GreyViewMut {
                    data: &mut out,
                    width: blurred.width,
                    height: blurred.height,
                    stride: blurred.width,
                },
            );
            assert_same_image(&format!("{scene} canny {low} {high}"), &out, &want);
        }
    }
}

#[test]
fn hough_lines_p_finds_the_same_segments() {
    let mut total = 0;
    for scene in SCENES {
        let edges = read_pgm(&format!("{scene}.canny-80-200.pgm"));
        for (threshold, min_len, gap) in [(10, 8, 4), (2, 3, 1), (30, 20, 10)] {
            let name = format!("{scene}.hough-{threshold}-{min_len}-{gap}.txt");
            let text = std::fs::read_to_string(fixture(&name)).unwrap();
            let want: Vec<Segment> = text
                .lines()
                .map(|l| {
                    let v: Vec<i32> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
                    Segment {
                        x1: v[0],
                        y1: v[1],
                        x2: v[2],
                        y2: v[3],
                    }
                })
                .collect();
            let mut hough = Hough::new(
                HoughParams {
                    rho_px: 1.0,
                    theta_rad: std::f64::consts::PI / 180.0,
                    threshold,
                    min_line_length: min_len,
                    max_line_gap: gap,
                    max_lines: ducklane::config::MAX_SEGMENTS,
                },
                edges.width,
                edges.height,
            );
            let mut got = Segments::new();
            hough.run(view(&edges), &mut got);
            assert_eq!(got.as_slice(), want.as_slice(), "{name}");
            total += want.len();
        }
    }
    assert!(total > 100, "the fixtures exercise many segments ({total})");
}

#[test]
fn hsv_conversion_is_exact() {
    let bytes = std::fs::read(fixture("hsv.bin")).unwrap();
    let (rgb, hsv) = bytes.split_at(bytes.len() / 2);
    let masks = ColourMasks::new(&Config::default().vision);
    for (p, want) in rgb.chunks_exact(3).zip(hsv.chunks_exact(3)) {
        assert_eq!(
            masks.hsv(p[0], p[1], p[2]),
            [want[0], want[1], want[2]],
            "rgb {p:?}"
        );
    }
}
