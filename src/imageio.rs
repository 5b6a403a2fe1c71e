//! Reading and writing images as linear f32 arrays, shared by every module that touches
//! pixels. Arrays are `(height, width, channels)`, channels = 3 (RGB) unless said otherwise.

use ndarray::Array3;
use std::io::Cursor;
use std::path::{Path, PathBuf};

/// Largest width or height accepted when decoding (a decompression bomb is refused from the
/// header, before any pixel buffer is allocated).
pub const DEFAULT_MAX_SIDE: u32 = 8192;
/// Largest decoder allocation accepted, in bytes.
pub const DEFAULT_MAX_ALLOC: u64 = 2 << 30;

/// How stored pixel values become the numbers the solver works on (docs/math.md notation).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Encoding {
    /// Decode sRGB-encoded formats (PNG, JPEG, TIFF) to linear light; EXR/HDR are linear.
    #[default]
    Linear,
    /// Keep the stored values as they are (what the paper probably did).
    Encoded,
}

#[derive(Debug, thiserror::Error)]
pub enum ImageIoError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a supported image format (PNG, JPEG, TIFF, OpenEXR, Radiance HDR)")]
    Unsupported { path: PathBuf },
    #[error("{path}: image is {width}×{height}, above the limit of {limit} px per side")]
    TooLarge {
        path: PathBuf,
        width: u32,
        height: u32,
        limit: u32,
    },
    #[error("{path}: corrupt or truncated image: {message}")]
    Corrupt { path: PathBuf, message: String },
    #[error("{path}: {count} pixel values are NaN or infinite")]
    NonFinite { path: PathBuf, count: usize },
    #[error("{path}: cannot write: {message}")]
    Write { path: PathBuf, message: String },
}

/// Decoding limits.
#[derive(Clone, Copy, Debug)]
pub struct DecodeLimits {
    pub max_side: u32,
    pub max_alloc: u64,
}

impl Default for DecodeLimits {
    fn default() -> Self {
        DecodeLimits {
            max_side: DEFAULT_MAX_SIDE,
            max_alloc: DEFAULT_MAX_ALLOC,
        }
    }
}

/// The IEC 61966-2-1 sRGB decoding curve.
#[inline]
pub fn srgb_to_linear(v: f32) -> f32 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// The IEC 61966-2-1 sRGB encoding curve (input clamped to [0, 1]).
#[inline]
pub fn linear_to_srgb(v: f32) -> f32 {
    let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
    if v <= 0.003_130_8 {
        v * 12.92
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}

/// True for formats whose stored values are linear light (no transfer curve).
pub fn is_linear_format(format: image::ImageFormat) -> bool {
    matches!(
        format,
        image::ImageFormat::OpenExr | image::ImageFormat::Hdr
    )
}

/// Reads the width and height from the header only.
pub fn read_dimensions(path: &Path) -> Result<(u32, u32), ImageIoError> {
    let reader = open_image(path)?;
    reader.into_dimensions().map_err(|e| map_decode(path, e))
}

/// Opens an image for decoding: a regular file only ([`crate::files::open_input`]), its
/// format guessed from its content.
pub fn open_image(
    path: &Path,
) -> Result<image::ImageReader<std::io::BufReader<std::fs::File>>, ImageIoError> {
    let file = crate::files::open_input(path).map_err(|e| ImageIoError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    guessed(path, image::ImageReader::new(std::io::BufReader::new(file)))
}

/// Decodes `reader` (its format known, [`guessed`]) within `limits`.
fn decode_within<R: std::io::BufRead + std::io::Seek>(
    path: &Path,
    mut reader: image::ImageReader<R>,
    limits: DecodeLimits,
) -> Result<(image::DynamicImage, image::ImageFormat), ImageIoError> {
    let format = reader
        .format()
        .expect("known: guessed() refuses a reader without one");
    let mut l = image::Limits::default();
    l.max_image_width = Some(limits.max_side);
    l.max_image_height = Some(limits.max_side);
    l.max_alloc = Some(limits.max_alloc);
    reader.limits(l);
    let img = reader.decode().map_err(|e| map_decode(path, e))?;
    Ok((img, format))
}

/// `reader` with its format known: the extension is a hint for formats without magic
/// bytes, the content decides; neither knowing it is [`ImageIoError::Unsupported`].
fn guessed<R: std::io::BufRead + std::io::Seek>(
    path: &Path,
    mut reader: image::ImageReader<R>,
) -> Result<image::ImageReader<R>, ImageIoError> {
    if let Ok(format) = image::ImageFormat::from_path(path) {
        reader.set_format(format);
    }
    let reader = reader.with_guessed_format().map_err(|e| ImageIoError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    if reader.format().is_none() {
        return Err(ImageIoError::Unsupported {
            path: path.to_path_buf(),
        });
    }
    Ok(reader)
}

fn map_decode(path: &Path, e: image::ImageError) -> ImageIoError {
    match e {
        image::ImageError::Unsupported(_) => ImageIoError::Unsupported {
            path: path.to_path_buf(),
        },
        image::ImageError::IoError(source) => ImageIoError::Corrupt {
            path: path.to_path_buf(),
            message: source.to_string(),
        },
        other => ImageIoError::Corrupt {
            path: path.to_path_buf(),
            message: other.to_string(),
        },
    }
}

/// Decodes an image after checking its header against `limits` (so the error says what was
/// wrong), with the same limits set on the decoder itself.
fn decode_limited(
    path: &Path,
    limits: DecodeLimits,
) -> Result<(image::DynamicImage, image::ImageFormat), ImageIoError> {
    // The file's size first: one larger than the decoder may allocate holds more than any
    // image within the limits (image formats do not expand their data), and reading it
    // would cost that memory before the decoder could refuse it.
    if let Ok(m) = std::fs::metadata(path)
        && m.is_file()
        && m.len() > limits.max_alloc
    {
        return Err(ImageIoError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!(
                    "the file is {}, more than the {} an image may take",
                    crate::budget::Bytes(m.len()),
                    crate::budget::Bytes(limits.max_alloc)
                ),
            ),
        });
    }
    let (w, h) = read_dimensions(path)?;
    if w > limits.max_side || h > limits.max_side {
        return Err(ImageIoError::TooLarge {
            path: path.to_path_buf(),
            width: w,
            height: h,
            limit: limits.max_side,
        });
    }
    let (img, format) = decode_within(path, open_image(path)?, limits)?;
    if matches!(format, image::ImageFormat::Jpeg | image::ImageFormat::Png) {
        check_complete(path, format)?;
    }
    Ok((img, format))
}

/// Decoders of JPEG and PNG succeed on some truncated files (JPEG fills a cut scan with
/// grey; PNG ignores a missing end chunk); a truncated frame must be an error instead.
/// A complete JPEG has an end-of-image marker (FF D9) after its last start-of-scan
/// (FF DA): inside entropy-coded data FF is always followed by 00 (stuffing) or a restart
/// marker D0–D7, so FF D9 there can only be the real end. A complete PNG ends with its
/// IEND chunk, whose CRC is fixed (AE 42 60 82).
///
/// Only the file's last [`TAIL`] bytes are read: a huge (or sparse) file costs no more
/// memory than a small one. For a JPEG longer than that, a start-of-scan before the tail is
/// before any end marker in it, so an end marker anywhere in the tail is after the last one.
fn check_complete(path: &Path, format: image::ImageFormat) -> Result<(), ImageIoError> {
    use std::io::{Read, Seek, SeekFrom};
    const TAIL: u64 = 1 << 20;
    let io = |e| ImageIoError::Io {
        path: path.to_path_buf(),
        source: e,
    };
    let mut f = crate::files::open_input(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let start = len.saturating_sub(TAIL);
    f.seek(SeekFrom::Start(start)).map_err(io)?;
    let mut bytes = Vec::with_capacity((len - start) as usize);
    f.take(TAIL).read_to_end(&mut bytes).map_err(io)?;
    if ends_whole(&bytes, start > 0, format) {
        Ok(())
    } else {
        Err(ImageIoError::Corrupt {
            path: path.to_path_buf(),
            message: "the file ends before its end marker (truncated)".into(),
        })
    }
}

/// Whether `tail`, a file's last bytes (`cut`: the file starts before them), ends the way a
/// complete file of `format` does ([`check_complete`]).
fn ends_whole(tail: &[u8], cut: bool, format: image::ImageFormat) -> bool {
    if format == image::ImageFormat::Jpeg {
        let eoi = |b: &[u8]| b.windows(2).any(|w| w == [0xFF, 0xD9]);
        match tail.windows(2).rposition(|w| w == [0xFF, 0xDA]) {
            Some(i) => eoi(&tail[i..]),
            None => cut && eoi(tail),
        }
    } else if format == image::ImageFormat::Png {
        const IEND: [u8; 8] = [b'I', b'E', b'N', b'D', 0xAE, 0x42, 0x60, 0x82];
        tail.windows(8).rev().take(4096).any(|w| w == IEND)
    } else {
        true
    }
}

/// Decodes an image already read into memory (`path` names it in messages and hints its
/// format), as luma, with the same checks as a file: the header against `limits`, the
/// decoder's own limits, and a PNG or JPEG's end marker.
pub fn decode_gray(
    path: &Path,
    bytes: &[u8],
    limits: DecodeLimits,
) -> Result<ndarray::Array2<f32>, ImageIoError> {
    let reader = || guessed(path, image::ImageReader::new(Cursor::new(bytes)));
    let (w, h) = reader()?
        .into_dimensions()
        .map_err(|e| map_decode(path, e))?;
    if w > limits.max_side || h > limits.max_side {
        return Err(ImageIoError::TooLarge {
            path: path.to_path_buf(),
            width: w,
            height: h,
            limit: limits.max_side,
        });
    }
    let (img, format) = decode_within(path, reader()?, limits)?;
    if !ends_whole(bytes, false, format) {
        return Err(ImageIoError::Corrupt {
            path: path.to_path_buf(),
            message: "the file ends before its end marker (truncated)".into(),
        });
    }
    let g = img.to_luma32f();
    let (w, h) = (g.width() as usize, g.height() as usize);
    Ok(ndarray::Array2::from_shape_vec((h, w), g.into_raw()).expect("shape from decoder"))
}

/// Reads an RGB image as f32 `(h, w, 3)`. sRGB formats are decoded to linear light when
/// `encoding` is [`Encoding::Linear`]; EXR and HDR are taken as linear. Non-finite values
/// are an error (they would poison every sum downstream).
pub fn read_rgb(
    path: &Path,
    encoding: Encoding,
    limits: DecodeLimits,
) -> Result<Array3<f32>, ImageIoError> {
    let (img, format) = decode_limited(path, limits)?;
    let decode = encoding == Encoding::Linear && !is_linear_format(format);
    let (w, h) = (img.width() as usize, img.height() as usize);
    if let Some(data) = integer_samples(&img, decode) {
        return Ok(Array3::from_shape_vec((h, w, 3), data).expect("shape from decoder"));
    }
    let mut data = img.to_rgb32f().into_raw();
    let mut bad = 0usize;
    for v in data.iter_mut() {
        if !v.is_finite() {
            bad += 1;
        } else if decode {
            *v = srgb_to_linear(*v);
        }
    }
    if bad > 0 {
        return Err(ImageIoError::NonFinite {
            path: path.to_path_buf(),
            count: bad,
        });
    }
    Ok(Array3::from_shape_vec((h, w, 3), data).expect("shape from decoder"))
}

/// An 8- or 16-bit image's RGB samples as [`read_rgb`] defines them, through a table of
/// every code value (None for float images). The table holds exactly what `to_rgb32f` and
/// [`srgb_to_linear`] give for each code, so the result is the same bits as converting
/// sample by sample, without a `powf` per sample.
fn integer_samples(img: &image::DynamicImage, decode: bool) -> Option<Vec<f32>> {
    use image::DynamicImage as D;
    match img {
        D::ImageRgb8(_) | D::ImageRgba8(_) | D::ImageLuma8(_) | D::ImageLumaA8(_) => {
            let lut = code_table(decode, false);
            Some(
                img.to_rgb8()
                    .as_raw()
                    .iter()
                    .map(|&v| lut[v as usize])
                    .collect(),
            )
        }
        D::ImageRgb16(_) | D::ImageRgba16(_) | D::ImageLuma16(_) | D::ImageLumaA16(_) => {
            let lut = code_table(decode, true);
            Some(
                img.to_rgb16()
                    .as_raw()
                    .iter()
                    .map(|&v| lut[v as usize])
                    .collect(),
            )
        }
        _ => None,
    }
}

/// The f32 sample of every 8-bit (or 16-bit, `wide`) code, decoded to linear light when
/// `decode`: built once per process from a ramp image through the same conversions.
fn code_table(decode: bool, wide: bool) -> &'static [f32] {
    use std::sync::OnceLock;
    static TABLES: [OnceLock<Vec<f32>>; 4] = [const { OnceLock::new() }; 4];
    TABLES[usize::from(decode) + 2 * usize::from(wide)].get_or_init(|| {
        let ramp = if wide {
            image::DynamicImage::ImageRgb16(image::ImageBuffer::from_fn(65536, 1, |x, _| {
                image::Rgb([x as u16; 3])
            }))
        } else {
            image::DynamicImage::ImageRgb8(image::ImageBuffer::from_fn(256, 1, |x, _| {
                image::Rgb([x as u8; 3])
            }))
        };
        ramp.to_rgb32f()
            .as_raw()
            .iter()
            .step_by(3)
            .map(|&v| if decode { srgb_to_linear(v) } else { v })
            .collect()
    })
}

/// Reads a single-channel image (luma of whatever is stored) as f32 `(h, w)`, values
/// normalised to [0, 1] for integer formats and as stored for float formats. No transfer
/// curve is applied: single-channel inputs are mattes or depths, not colours.
pub fn read_gray(path: &Path, limits: DecodeLimits) -> Result<ndarray::Array2<f32>, ImageIoError> {
    let (img, _) = decode_limited(path, limits)?;
    let g = img.to_luma32f();
    let (w, h) = (g.width() as usize, g.height() as usize);
    Ok(ndarray::Array2::from_shape_vec((h, w), g.into_raw()).expect("shape from decoder"))
}

fn write_err(path: &Path, e: impl std::fmt::Display) -> ImageIoError {
    ImageIoError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn encode_and_write(
    path: &Path,
    img: image::DynamicImage,
    format: image::ImageFormat,
) -> Result<(), ImageIoError> {
    let mut bytes = Vec::new();
    img.write_to(&mut Cursor::new(&mut bytes), format)
        .map_err(|e| write_err(path, e))?;
    crate::atomic::write_file(path, &bytes).map_err(|e| write_err(path, e))
}

/// Writes a linear RGB array as an 8-bit sRGB PNG (atomically).
pub fn write_png_srgb(path: &Path, rgb: &Array3<f32>) -> Result<(), ImageIoError> {
    let (h, w, c) = rgb.dim();
    assert!(c >= 3, "write_png_srgb needs 3 channels");
    let img = image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let px = |k: usize| (linear_to_srgb(rgb[[y as usize, x as usize, k]]) * 255.0 + 0.5) as u8;
        image::Rgb([px(0), px(1), px(2)])
    });
    encode_and_write(
        path,
        image::DynamicImage::ImageRgb8(img),
        image::ImageFormat::Png,
    )
}

/// Writes a single-channel array in [0, 1] as an 8-bit greyscale PNG, no transfer curve.
pub fn write_png_gray8(path: &Path, gray: &ndarray::Array2<f32>) -> Result<(), ImageIoError> {
    let (h, w) = gray.dim();
    let img = image::GrayImage::from_fn(w as u32, h as u32, |x, y| {
        let v = gray[[y as usize, x as usize]];
        let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
        image::Luma([(v * 255.0 + 0.5) as u8])
    });
    encode_and_write(
        path,
        image::DynamicImage::ImageLuma8(img),
        image::ImageFormat::Png,
    )
}

/// Writes a linear RGB array as a 32-bit float OpenEXR (atomically).
pub fn write_exr_rgb(path: &Path, rgb: &Array3<f32>) -> Result<(), ImageIoError> {
    let (h, w, _) = rgb.dim();
    let data: Vec<f32> = rgb.iter().copied().collect();
    let img = image::Rgb32FImage::from_raw(w as u32, h as u32, data)
        .ok_or_else(|| write_err(path, "bad shape"))?;
    encode_and_write(
        path,
        image::DynamicImage::ImageRgb32F(img),
        image::ImageFormat::OpenExr,
    )
}

/// Writes a linear RGB array as a 16-bit sRGB-encoded PNG (atomically): enough precision
/// for a clean plate that later stages measure.
pub fn write_png_srgb16(path: &Path, rgb: &Array3<f32>) -> Result<(), ImageIoError> {
    let (h, w, _) = rgb.dim();
    let img =
        image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_fn(w as u32, h as u32, |x, y| {
            let px = |k: usize| {
                (linear_to_srgb(rgb[[y as usize, x as usize, k]]) * 65535.0 + 0.5) as u16
            };
            image::Rgb([px(0), px(1), px(2)])
        });
    encode_and_write(
        path,
        image::DynamicImage::ImageRgb16(img),
        image::ImageFormat::Png,
    )
}

/// Writes a single-channel array in [0, 1] as a 16-bit greyscale PNG, value = v·65535.
pub fn write_png_gray16(path: &Path, gray: &ndarray::Array2<f32>) -> Result<(), ImageIoError> {
    let (h, w) = gray.dim();
    let img =
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(w as u32, h as u32, |x, y| {
            let v = gray[[y as usize, x as usize]];
            let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
            image::Luma([(v * 65535.0 + 0.5) as u16])
        });
    encode_and_write(
        path,
        image::DynamicImage::ImageLuma16(img),
        image::ImageFormat::Png,
    )
}

/// Writes an RGB image by extension: `.exr` linear float, anything else 16-bit sRGB PNG.
pub fn write_rgb_auto(path: &Path, rgb: &Array3<f32>) -> Result<(), ImageIoError> {
    let exr = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
    if exr {
        write_exr_rgb(path, rgb)
    } else {
        write_png_srgb16(path, rgb)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The code tables give, for every 8- and 16-bit code, the bits of the sample-by-sample
    /// conversion (`to_rgb32f`, then the sRGB curve) they replace.
    #[test]
    fn code_tables_match_per_sample_conversion() {
        for wide in [false, true] {
            let n: u32 = if wide { 65536 } else { 256 };
            for decode in [false, true] {
                let table = code_table(decode, wide);
                assert_eq!(table.len(), n as usize);
                for code in 0..n {
                    let v = if wide {
                        code as f32 / 65535.0
                    } else {
                        code as f32 / 255.0
                    };
                    let want = if decode { srgb_to_linear(v) } else { v };
                    assert_eq!(
                        table[code as usize].to_bits(),
                        want.to_bits(),
                        "code {code}"
                    );
                }
            }
        }
    }
}
