//! Criterion benches of rainbake's image kernels on the data `scripts/bench/bench_vs_libs.py`
//! times NumPy, SciPy, OpenCV and scikit-image on (docs/performance.md): the temporal
//! median of a 20-frame 640×480 clip, erosion and dilation, the vertical Gaussian blur,
//! the 2-D FFT, the rotation, and the whole FFT direction estimate of one frame; and, next to
//! each image operation of `rainbake::imageops` that imageproc also offers, imageproc's
//! call on the same array (ids `imageproc_*`; ARCHITECTURE.md "Image operations" quotes
//! them), with whether its result is bit-identical to rainbake's printed once.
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
    versus_imageproc(&mut g, &frames[0], &image);
    g.finish();
}

/// rainbake's image operations against imageproc's on the same arrays. Each side's time
/// includes turning its input into the types it takes and its output into what rainbake's
/// callers consume (ndarray), since a switch would pay those too.
fn versus_imageproc(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    plate: &Array3<f32>,
    image: &Array2<f32>,
) {
    use image::{ImageBuffer, Luma, Rgb};
    use imageproc::geometric_transformations::{Interpolation, Projection, warp_into};
    use imageproc::morphology::{Mask, grayscale_erode};
    use imageproc::region_labelling::{Connectivity, connected_components};
    use rainbake::imageops::{gaussian, label};
    use rainbake::runtime::passes::blur::Blur;

    let (h, w) = image.dim();
    // The plate blur (runtime::passes::blur): RGB, f32 sums, replicated borders.
    let blur = Blur::new(1.5);
    let ours_blur = |p: &Array3<f32>| {
        let mut p = p.clone();
        blur.apply(&mut p);
        p
    };
    let theirs_blur = |p: &Array3<f32>| {
        let raw = p
            .as_standard_layout()
            .into_owned()
            .into_raw_vec_and_offset()
            .0;
        let img = ImageBuffer::<Rgb<f32>, Vec<f32>>::from_raw(w as u32, h as u32, raw).unwrap();
        let out = imageproc::filter::separable_filter(&img, &blur.weights, &blur.weights);
        Array3::from_shape_vec((h, w, 3), out.into_raw()).unwrap()
    };
    eprintln!(
        "plate blur: imageproc::filter::separable_filter bit-identical: {}",
        ours_blur(plate) == theirs_blur(plate)
    );
    g.bench_function("plateblur_sigma1.5", |b| {
        b.iter(|| ours_blur(black_box(plate)))
    });
    g.bench_function("imageproc_plateblur_sigma1.5", |b| {
        b.iter(|| theirs_blur(black_box(plate)))
    });

    // The extractor's blur along the rain has a reflect-101 border and f64 sums; imageproc
    // replicates and sums in the kernel's type, so this is for speed only.
    let k32: Vec<f32> = gaussian::kernel(1.5, gaussian::radius(1.5))
        .iter()
        .map(|&v| v as f32)
        .collect();
    let gray = |a: &Array2<f32>| {
        let raw = a
            .as_standard_layout()
            .into_owned()
            .into_raw_vec_and_offset()
            .0;
        ImageBuffer::<Luma<f32>, Vec<f32>>::from_raw(w as u32, h as u32, raw).unwrap()
    };
    g.bench_function("imageproc_vblur_sigma1.5", |b| {
        b.iter(|| {
            let out = imageproc::filter::vertical_filter(&gray(black_box(image)), &k32);
            Array2::from_shape_vec((h, w), out.into_raw()).unwrap()
        })
    });

    // Rotation: imageproc maps coordinates in f32, rainbake in f64.
    let rot = rainbake::imageops::rotation::Rotation::new(h, w, 12.0);
    let (oh, ow) = rot.rotated_dim;
    let (s, c) = 12f32.to_radians().sin_cos();
    let (cx, cy) = ((w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0);
    let (ocx, ocy) = ((ow as f32 - 1.0) / 2.0, (oh as f32 - 1.0) / 2.0);
    let forward = Projection::from_matrix([
        c,
        s,
        ocx - c * cx - s * cy,
        -s,
        c,
        ocy + s * cx - c * cy,
        0.0,
        0.0,
        1.0,
    ])
    .unwrap();
    let theirs_rotate = |a: &Array2<f32>| {
        let mut out = ImageBuffer::<Luma<f32>, Vec<f32>>::new(ow as u32, oh as u32);
        warp_into(
            &gray(a),
            forward,
            Interpolation::Bilinear,
            imageproc::geometric_transformations::Border::Constant(Luma([0.0])),
            &mut out,
        );
        Array2::from_shape_vec((oh, ow), out.into_raw()).unwrap()
    };
    let ours_rotated = rotation::rotate(image, 12.0);
    let theirs_rotated = theirs_rotate(image);
    let worst = ours_rotated
        .iter()
        .zip(theirs_rotated.iter())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    eprintln!(
        "rotation: imageproc::geometric_transformations::warp_into bit-identical: {}, max |Δ| {worst:e}",
        ours_rotated == theirs_rotated
    );
    g.bench_function("imageproc_rotate_12deg", |b| {
        b.iter(|| theirs_rotate(black_box(image)))
    });

    // Morphology: imageproc's grey-level erosion takes 8-bit images only (α is f32), so it
    // runs here on the image quantised to u8, for speed only.
    let bytes = ImageBuffer::<Luma<u8>, Vec<u8>>::from_raw(
        w as u32,
        h as u32,
        image
            .iter()
            .map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect(),
    )
    .unwrap();
    let column = Mask::from_image(&ImageBuffer::from_pixel(1, 5, Luma([255u8])), 0, 2);
    g.bench_function("imageproc_erode_1x5_u8", |b| {
        b.iter(|| grayscale_erode(black_box(&bytes), &column))
    });

    // Labelling: a mask of about half the pixels (the image above its median), in complex
    // shapes. imageproc numbers components in raster order of their first pixel, as
    // rainbake does, so the label images are compared as they are.
    let mut sorted: Vec<f32> = image.iter().copied().collect();
    sorted.sort_unstable_by(f32::total_cmp);
    let median = sorted[sorted.len() / 2];
    let mask = image.mapv(|v| v > median);
    let theirs_label = |m: &Array2<bool>| {
        let img = ImageBuffer::<Luma<u8>, Vec<u8>>::from_raw(
            w as u32,
            h as u32,
            m.iter().map(|&b| b as u8).collect(),
        )
        .unwrap();
        let out = connected_components(&img, Connectivity::Eight, Luma([0u8]));
        let labels = Array2::from_shape_vec((h, w), out.into_raw()).unwrap();
        let n = labels.iter().copied().max().unwrap_or(0);
        (labels, n)
    };
    let (ours_l, ours_n) = label::label_components(&mask);
    eprintln!(
        "labelling: {ours_n} components; imageproc::region_labelling::connected_components identical: {}",
        (ours_l, ours_n) == theirs_label(&mask)
    );
    g.bench_function(format!("label_{w}x{h}"), |b| {
        b.iter(|| label::label_components(black_box(&mask)))
    });
    g.bench_function(format!("imageproc_label_{w}x{h}"), |b| {
        b.iter(|| theirs_label(black_box(&mask)))
    });
}

criterion_group!(benches, kernels);
criterion_main!(benches);
