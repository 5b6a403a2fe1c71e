//! Criterion benches of rainbake's image kernels on the data `scripts/bench_vs_libs.py`
//! times NumPy, SciPy, OpenCV and scikit-image on (docs/performance.md): the temporal
//! median of a 20-frame 640×480 clip, erosion and dilation, the vertical Gaussian blur,
//! the 2-D FFT, the rotation, and the whole FFT direction estimate of one frame.
//!
//! Data: `$RAINBAKE_BENCH_DATA/frames.npy` (K, H, W, 3) and `image.npy` (H, W), float32,
//! written by the script so both sides time the same numbers. Without the variable the
//! bench builds the same kind of data itself: `data/sample-clip` decoded to linear light and
//! doubled to 640×480 by pixel repetition, the image its first frame's green channel.

use criterion::{Criterion, criterion_group, criterion_main};
use ndarray::{Array2, Array3, ArrayD, Axis, IxDyn};
use rainbake::bake::direction::DirectionFinder;
use rainbake::bake::median::temporal_median;
use rainbake::bake::strokes;
use rainbake::imageops::{morphology, rotation};
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};
use std::hint::black_box;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

fn read_npy(path: &Path) -> ArrayD<f32> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..6], b"\x93NUMPY", "{}: not .npy", path.display());
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        _ => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
    };
    let header = std::str::from_utf8(&bytes[start..start + len]).unwrap();
    assert!(
        header.contains("'<f4'") && header.contains("False"),
        "{}: want little-endian float32 in C order, got {header}",
        path.display()
    );
    let shape = &header[header.find('(').unwrap() + 1..header.find(')').unwrap()];
    let dims: Vec<usize> = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect();
    let data: Vec<f32> = bytes[start + len..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    ArrayD::from_shape_vec(IxDyn(&dims), data).unwrap()
}

fn data() -> (Vec<Array3<f32>>, Array2<f32>) {
    if let Some(dir) = std::env::var_os("RAINBAKE_BENCH_DATA") {
        let dir = Path::new(&dir);
        let stack = read_npy(&dir.join("frames.npy"));
        let frames = stack
            .axis_iter(Axis(0))
            .map(|f| f.to_owned().into_dimensionality().unwrap())
            .collect();
        let image = read_npy(&dir.join("image.npy"))
            .into_dimensionality()
            .unwrap();
        return (frames, image);
    }
    let clip = rainbake::clip::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("data/sample-clip"),
        &Default::default(),
        &rainbake::progress::NoProgress,
    )
    .expect("data/sample-clip");
    let frames: Vec<Array3<f32>> = clip
        .frames
        .iter()
        .map(|f| {
            let (h, w, _) = f.dim();
            Array3::from_shape_fn((2 * h, 2 * w, 3), |(y, x, c)| f[[y / 2, x / 2, c]])
        })
        .collect();
    let image = frames[0].index_axis(Axis(2), 1).to_owned();
    (frames, image)
}

/// The 2-D FFT as rainbake computes it (bake::align's private `Fft2`, and the spectrum in
/// bake::direction): planned rustfft passes over rows, a transpose, passes over columns,
/// and the transpose back. Replicated here because that type is not public.
struct Fft2 {
    w: usize,
    h: usize,
    row: Arc<dyn Fft<f32>>,
    col: Arc<dyn Fft<f32>>,
}

impl Fft2 {
    fn new(w: usize, h: usize) -> Fft2 {
        let mut p = FftPlanner::<f32>::new();
        Fft2 {
            w,
            h,
            row: p.plan_fft_forward(w),
            col: p.plan_fft_forward(h),
        }
    }

    fn forward(&self, data: &mut [Complex32], t: &mut [Complex32]) {
        let (w, h) = (self.w, self.h);
        self.row.process(data);
        for y in 0..h {
            for x in 0..w {
                t[x * h + y] = data[y * w + x];
            }
        }
        self.col.process(t);
        for x in 0..w {
            for y in 0..h {
                data[y * w + x] = t[x * h + y];
            }
        }
    }
}

fn kernels(c: &mut Criterion) {
    let (frames, image) = data();
    let (h, w) = image.dim();
    let k = frames.len();
    let mut g = c.benchmark_group("kernels");
    g.sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));

    g.bench_function(format!("median_{k}x{w}x{h}"), |b| {
        b.iter(|| temporal_median(black_box(&frames)))
    });
    // The extractor's opening rectangle (1 × 5, StrokeSettings::default) and a 7 × 7 square.
    for (rx, ry) in [(0usize, 2usize), (3, 3)] {
        let (kw, kh) = (2 * rx + 1, 2 * ry + 1);
        g.bench_function(format!("erode_{kw}x{kh}"), |b| {
            b.iter(|| morphology::erode(black_box(&image), rx, ry))
        });
        g.bench_function(format!("dilate_{kw}x{kh}"), |b| {
            b.iter(|| morphology::dilate(black_box(&image), rx, ry))
        });
    }
    g.bench_function("vblur_sigma1.5", |b| {
        b.iter(|| strokes::vertical_blur(black_box(&image), 1.5))
    });
    let fft = Fft2::new(w, h);
    let input: Vec<Complex32> = image.iter().map(|&v| Complex32::new(v, 0.0)).collect();
    let mut work = input.clone();
    let mut t = vec![Complex32::new(0.0, 0.0); w * h];
    g.bench_function(format!("fft2_{w}x{h}"), |b| {
        b.iter(|| {
            work.copy_from_slice(&input);
            fft.forward(black_box(&mut work), &mut t);
        })
    });
    g.bench_function("rotate_12deg", |b| {
        b.iter(|| rotation::rotate(black_box(&image), 12.0))
    });
    let mut finder = DirectionFinder::new(w, h);
    g.bench_function(format!("direction_{w}x{h}"), |b| {
        b.iter(|| finder.estimate(black_box(&image)))
    });
    g.finish();
}

criterion_group!(benches, kernels);
criterion_main!(benches);
