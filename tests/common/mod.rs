//! Helpers shared by the integration tests.
#![allow(dead_code)]

use rainbake::bake::transfer::bake_light;
use rainbake::light::OpticsSettings;
use rainbake::pack::manifest::{
    self, AtlasInfo, LightInfo, Manifest, RainInfo, Source, StrokeEntry,
};
use rainbake::pack::{Atlas, Pack};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The Python interpreter for reference scripts: `$RAINBAKE_PYTHON`, else
/// `<repo>/.venv/bin/python`. Panics (fails the test) when neither exists: a reference
/// test that cannot run its reference must not pass silently.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("RAINBAKE_PYTHON") {
        let p = PathBuf::from(p);
        assert!(p.exists(), "RAINBAKE_PYTHON={} does not exist", p.display());
        return p;
    }
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    assert!(
        p.exists(),
        "no Python for reference tests: set RAINBAKE_PYTHON or run scripts/ci/setup-venv.sh (looked for {})",
        p.display()
    );
    p
}

/// Runs `script` (relative to the repository root: `scripts/ref/<script>`, say) with `args` and
/// returns its stdout. Panics with the script's stderr when it fails.
pub fn run_python(script: &str, args: &[&str]) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(script);
    let out = Command::new(python())
        .arg(&path)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", path.display()));
    assert!(
        out.status.success(),
        "{} failed ({}):\n{}",
        path.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("script output is UTF-8")
}

/// SplitMix64: a small deterministic generator for test inputs (no dependency, same
/// sequence on every machine).
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u = self.uniform().max(1e-300);
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }

    /// Uniform on the unit sphere.
    pub fn direction(&mut self) -> [f64; 3] {
        let z = 2.0 * self.uniform() - 1.0;
        let phi = 2.0 * std::f64::consts::PI * self.uniform();
        let s = (1.0 - z * z).max(0.0).sqrt();
        [s * phi.cos(), s * phi.sin(), z]
    }
}

/// Runs the `rainbake` binary with `args`: (exit code, stdout, stderr).
pub fn rainbake(args: &[&std::ffi::OsStr]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rainbake"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A pack of `strokes` synthetic streak mattes (a Gaussian profile across whose width
/// varies with k mod 4, a taper along whose length varies with k mod 5) lit through
/// `optics` by the environment `env_sh`, shared by the runtime, effects and hard-case
/// tests. Long strokes: each is about as long in the footage as in its cell.
pub fn synthetic_pack(strokes: usize, env_sh: Vec<[f32; 3]>, optics: OpticsSettings) -> Pack {
    let mattes: Vec<ndarray::Array2<f32>> = (0..strokes)
        .map(|k| {
            let sigma = 1.0 + 0.3 * (k % 4) as f32;
            let len = 40.0 + 5.0 * (k % 5) as f32;
            ndarray::Array2::from_shape_fn((64, 16), |(y, x)| {
                let across = (-(x as f32 - 7.5).powi(2) / (2.0 * sigma * sigma)).exp();
                let t = (y as f32 + 0.5 - 32.0).abs() / (0.5 * len);
                let along = (1.0 - t * t).max(0.0);
                0.8 * across * along
            })
        })
        .collect();
    // The parabola 1 − t² is at half its peak at t = 1/√2; the Gaussian's half-maximum
    // width is 2·sqrt(2 ln 2)·σ.
    let source = (0..strokes)
        .map(|k| {
            let sigma = 1.0 + 0.3 * (k % 4) as f32;
            let len = 40.0 + 5.0 * (k % 5) as f32;
            [len / 2f32.sqrt(), 2.3548 * sigma]
        })
        .collect();
    pack_of_mattes(mattes, source, env_sh, optics)
}

/// A pack of `strokes` short strokes, as `extract` cuts them from real footage: in the
/// source 6 to 15 px long (half maximum; k mod 10 sets it) and about 1.9 px wide, then
/// stretched along (the margin of 2 px kept above and below) to fill the 64-row cell,
/// their width kept in pixels (`bake::strokes` cut). The ends ramp over 2 source px, so
/// in the cell they are soft and long.
/// A small pack for tests that need any pack at all: `strokes` synthetic mattes, a grey
/// environment (e_00 = 1.5), water's optics with a 16² table (fast to bake and load).
pub fn grey_test_pack(strokes: usize) -> Pack {
    let mut env = vec![[0.0f32; 3]; 16];
    env[0] = [1.5, 1.5, 1.5];
    let optics = OpticsSettings {
        table_resolution: 16,
        ..Default::default()
    };
    synthetic_pack(strokes, env, optics)
}

pub fn short_stroke_pack(strokes: usize, env_sh: Vec<[f32; 3]>, optics: OpticsSettings) -> Pack {
    let src_len = |k: usize| 6.0 + (k % 10) as f32;
    let mattes: Vec<ndarray::Array2<f32>> = (0..strokes)
        .map(|k| {
            let ls = src_len(k);
            // The component spans the stroke and its ramps; 2 px margins above and below.
            let crop = ls + 2.0 + 4.0;
            let sy = 64.0 / crop;
            let sigma = 0.8f32;
            ndarray::Array2::from_shape_fn((64, 16), |(v, x)| {
                let y = (v as f32 + 0.5) / sy - 0.5 * crop;
                let along = ((0.5 * ls + 1.0 - y.abs()) / 2.0).clamp(0.0, 1.0);
                let across = (-(x as f32 - 7.5).powi(2) / (2.0 * sigma * sigma)).exp();
                0.6 * along * across
            })
        })
        .collect();
    let source = (0..strokes).map(|k| [src_len(k), 2.3548 * 0.8]).collect();
    pack_of_mattes(mattes, source, env_sh, optics)
}

/// A pack holding `mattes` (64 × 16 each) in an 8-column atlas, stroke i in cell i, with
/// `source[i]` = [length, width] in source pixels and the cell extent as rainbake measures
/// it.
pub fn pack_of_mattes(
    mattes: Vec<ndarray::Array2<f32>>,
    source: Vec<[f32; 2]>,
    env_sh: Vec<[f32; 3]>,
    optics: OpticsSettings,
) -> Pack {
    let light = bake_light(&optics, env_sh);
    let strokes = mattes.len();
    let atlas = Atlas::from_mattes(&mattes, 16, 64, 8);
    let entries = (0..strokes)
        .map(|i| {
            let e = atlas.cell_extent(i);
            StrokeEntry {
                cell: atlas.cell_rect(i),
                source_frame: 0,
                source_position: [10.0, 20.0],
                source_length_px: source[i][0],
                source_width_px: source[i][1],
                cell_length_px: e.length_px,
                cell_width_px: e.width_px,
                peak_alpha: e.peak,
                score: 1.0,
            }
        })
        .collect();
    let manifest = Manifest {
        format: manifest::PACK_FORMAT.into(),
        format_version: manifest::PACK_FORMAT_VERSION,
        rainbake_version: "test".into(),
        source: Source {
            digest: "ab".repeat(32),
            frames: vec!["f.png".into()],
            width: 160,
            height: 120,
            video: None,
        },
        settings: serde_json::json!({}),
        rain: RainInfo {
            direction_deg: 0.0,
            direction_confidence: 1.0,
            color: [0.8, 0.8, 0.8],
        },
        atlas: AtlasInfo {
            file: "atlas.png".into(),
            cell_width: 16,
            cell_height: 64,
            columns: atlas.columns,
            rows: atlas.rows,
        },
        light: LightInfo {
            file: "light.bin".into(),
            bytes: 0,
            bands: 4,
            table_resolution: optics.table_resolution,
            orders: optics.orders,
            ior: optics.ior,
        },
        strokes: entries,
    };
    Pack {
        manifest,
        atlas,
        light,
    }
}

/// The repository root, where `data/` and `scripts/` live.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Frame `i` (counted from 0) of the shipped `data/sample-clip`.
pub fn sample_frame_path(i: usize) -> PathBuf {
    repo().join(format!("data/sample-clip/frame_{:04}.png", i + 1))
}

/// PSNR in dB of `a` against `b` for a peak of 1, the squared differences summed in f64.
/// Identical images give 300 dB rather than infinity.
pub fn psnr(a: &ndarray::Array3<f32>, b: &ndarray::Array3<f32>) -> f64 {
    assert_eq!(a.dim(), b.dim());
    let mse: f64 = a
        .iter()
        .zip(b.iter())
        .map(|(x, y)| ((*x as f64) - (*y as f64)).powi(2))
        .sum::<f64>()
        / a.len() as f64;
    10.0 * (1.0 / mse.max(1e-30)).log10()
}

/// The RMSE of two sequences of α mattes over every pixel of every frame, summed in f64.
pub fn alpha_rmse(a: &[ndarray::Array2<f32>], b: &[ndarray::Array2<f32>]) -> f64 {
    let (mut s, mut n) = (0.0f64, 0usize);
    for (x, y) in a.iter().zip(b) {
        for (p, q) in x.iter().zip(y.iter()) {
            s += ((p - q) as f64).powi(2);
            n += 1;
        }
    }
    (s / n as f64).sqrt()
}

/// The distance in degrees between two rain directions, which are lines (θ ≡ θ + 180°).
pub fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(180.0);
    d.min(180.0 - d)
}

/// The largest |a − b| over the pixels where `keep(y, x)`, and how many pixels that was.
pub fn max_abs_diff_where(
    a: &ndarray::Array2<f32>,
    b: &ndarray::Array2<f32>,
    keep: impl Fn(usize, usize) -> bool,
) -> (f32, usize) {
    assert_eq!(a.dim(), b.dim());
    let mut worst = 0.0f32;
    let mut n = 0;
    for ((y, x), &v) in a.indexed_iter() {
        if keep(y, x) {
            worst = worst.max((v - b[[y, x]]).abs());
            n += 1;
        }
    }
    (worst, n)
}

/// A PNG whose header claims `w × h` pixels, with no pixel data (a decompression bomb's
/// first bytes).
pub fn png_header(w: u32, h: u32) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    out.extend_from_slice(&13u32.to_be_bytes());
    out.extend_from_slice(&ihdr);
    out.extend_from_slice(&crc32fast::hash(&ihdr).to_be_bytes());
    // An (empty) IDAT and IEND, as a bomb would have its compressed data there.
    for chunk in [&b"IDAT"[..], &b"IEND"[..]] {
        out.extend_from_slice(&0u32.to_be_bytes());
        out.extend_from_slice(chunk);
        out.extend_from_slice(&crc32fast::hash(chunk).to_be_bytes());
    }
    out
}

/// What `rainbake extract --report --background --alpha` wrote beside the pack.
pub struct ExtractOutputs {
    pub report: serde_json::Value,
    pub background: ndarray::Array3<f32>,
    /// The `--alpha` mattes in file-name order.
    pub alpha: Vec<ndarray::Array2<f32>>,
}

/// Runs `rainbake extract clip -o pack` with `--report`, `--background` and `--alpha`
/// written into `dir` (then `extra`), fails the test unless it exits 0, and reads the
/// three side outputs back.
pub fn extract_with_outputs(
    clip: &Path,
    pack: &Path,
    dir: &Path,
    extra: &[&std::ffi::OsStr],
) -> ExtractOutputs {
    use rainbake::imageio::{self, DecodeLimits, Encoding};
    let report = dir.join("report.json");
    let bg = dir.join("background.exr");
    let alpha = dir.join("alpha");
    let mut args: Vec<&std::ffi::OsStr> = vec![
        "extract".as_ref(),
        clip.as_os_str(),
        "-o".as_ref(),
        pack.as_os_str(),
        "--report".as_ref(),
        report.as_os_str(),
        "--background".as_ref(),
        bg.as_os_str(),
        "--alpha".as_ref(),
        alpha.as_os_str(),
    ];
    args.extend_from_slice(extra);
    let (code, _, err) = rainbake(&args);
    assert_eq!(code, 0, "extract: {err}");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    let background = imageio::read_rgb(&bg, Encoding::Linear, DecodeLimits::default()).unwrap();
    let mut names: Vec<PathBuf> = std::fs::read_dir(&alpha)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    let alpha = names
        .iter()
        .map(|p| imageio::read_gray(p, DecodeLimits::default()).unwrap())
        .collect();
    ExtractOutputs {
        report,
        background,
        alpha,
    }
}

/// Whether GPU comparisons run: all but `RAINBAKE_NO_GPU=1`.
pub fn gpu_wanted() -> bool {
    std::env::var_os("RAINBAKE_NO_GPU").is_none_or(|v| v != "1")
}

/// A GPU renderer, or a failed test unless RAINBAKE_NO_GPU=1 says there is none.
pub fn gpu_renderer(
    pack: &Pack,
    s: &rainbake::runtime::scene::Scene,
) -> Option<rainbake::runtime::Renderer> {
    use rainbake::runtime::{Device, Renderer};
    if !gpu_wanted() {
        eprintln!("RAINBAKE_NO_GPU=1: GPU comparison skipped");
        return None;
    }
    match Renderer::new(pack, s, Device::Gpu) {
        Ok(r) => Some(r),
        Err(e) => panic!("no GPU for the GPU test (set RAINBAKE_NO_GPU=1 to skip it): {e}"),
    }
}

// .npy in and out for the reference scripts (format 1.0: magic, header length, a
// Python-dict header padded to 64 bytes, raw little-endian float32 in C order).

/// Writes `data` (C order, `shape.iter().product()` values) as a float32 .npy.
pub fn write_npy(path: &Path, shape: &[usize], data: impl Iterator<Item = f32>) {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let tuple = if dims.len() == 1 {
        format!("{},", dims[0])
    } else {
        dims.join(", ")
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({tuple}), }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    let mut n = 0usize;
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
        n += 1;
    }
    assert_eq!(n, shape.iter().product::<usize>());
    std::fs::write(path, bytes).unwrap();
}

/// Reads a little-endian float32, C-order .npy of any rank.
pub fn read_npy(path: &Path) -> ndarray::ArrayD<f32> {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(
        &bytes[..6],
        b"\x93NUMPY",
        "{} is not an .npy file",
        path.display()
    );
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        _ => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
    };
    let header = std::str::from_utf8(&bytes[start..start + header_len]).unwrap();
    assert!(
        header.contains("'descr': '<f4'"),
        "unexpected dtype: {header}"
    );
    assert!(
        header.contains("'fortran_order': False"),
        "unexpected order: {header}"
    );
    let shape = &header[header.find('(').unwrap() + 1..header.find(')').unwrap()];
    let dims: Vec<usize> = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect();
    let data: Vec<f32> = bytes[start + header_len..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    ndarray::ArrayD::from_shape_vec(ndarray::IxDyn(&dims), data).unwrap()
}

/// Writes a 2-D array as a float32 .npy.
pub fn write_npy2(path: &Path, a: &ndarray::Array2<f32>) {
    let (h, w) = a.dim();
    write_npy(path, &[h, w], a.iter().copied());
}

/// Reads a float32 .npy that must be 2-D.
pub fn read_npy2(path: &Path) -> ndarray::Array2<f32> {
    let a = read_npy(path);
    let shape = a.shape().to_vec();
    a.into_dimensionality()
        .unwrap_or_else(|_| panic!("expected a 2-D array, got shape {shape:?}"))
}
