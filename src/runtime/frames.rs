//! Frames in and out: the plate and depth sources a scene names (a folder, a still, a
//! colour), read frame by frame; depth images as metres; and the rendered frame written
//! as PNG or EXR.

use crate::clip::{FrameSource, LoadOptions};
use crate::imageio::{DecodeLimits, Encoding};
use crate::runtime::error::{RuntimeError, input, list_folder};
use crate::runtime::scene::{Depth, Plate};
use ndarray::{Array2, Array3};
use std::path::{Path, PathBuf};

/// Output file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// 8-bit sRGB PNG (the rain α is not stored).
    Png,
    /// 32-bit float linear OpenEXR: channels R, G, B and the rain's own α as `rain.A`.
    Exr,
}

/// A rendered frame: linear RGB `(h, w, 3)` and the rain's own α `(h, w)`,
/// `1 − Π(1 − α_i)` over the strokes that survived the depth test.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub rgb: Array3<f32>,
    pub alpha: Array2<f32>,
}

pub(crate) enum PlateFrames {
    /// Footage: a folder of frames or a video, read through the same sources as a clip
    /// (`crate::clip::open`).
    Footage(Box<dyn FrameSource>),
    /// One image for every frame; `count` is only the default range's length.
    Still {
        file: PathBuf,
        count: u64,
    },
    Color {
        rgb: [f32; 3],
        count: u64,
    },
}

pub(crate) enum DepthFrames {
    None,
    One(Array2<f32>),
    Folder { files: Vec<PathBuf>, scale: f64 },
}

impl PlateFrames {
    /// The scene's plate: one image (a still, under any frame; `count` is the default
    /// range), a folder of frames, or a colour.
    pub(crate) fn new(plate: Plate, count: Option<u64>) -> Result<PlateFrames, RuntimeError> {
        Ok(match plate {
            Plate::Frames(file) if file.is_file() && !crate::clip::is_video(&file) => {
                PlateFrames::Still {
                    file,
                    count: count.unwrap_or(1).max(1),
                }
            }
            Plate::Frames(path) => PlateFrames::Footage(
                crate::clip::open(&path, &LoadOptions::default()).map_err(|e| input(&path, e))?,
            ),
            Plate::Color { rgb, count } => PlateFrames::Color { rgb, count },
        })
    }

    /// Frames rendered by default: the footage's frame count, or a still image's or solid
    /// colour's `plate.count` (default 1).
    pub(crate) fn count(&self) -> u64 {
        match self {
            PlateFrames::Footage(source) => source.len() as u64,
            PlateFrames::Still { count, .. } | PlateFrames::Color { count, .. } => *count,
        }
    }

    /// The last frame the plate can serve plus one: the footage's frame count, or `None`
    /// for a still image or a colour, which serve any frame.
    pub(crate) fn limit(&self) -> Option<u64> {
        match self {
            PlateFrames::Footage(source) => Some(source.len() as u64),
            _ => None,
        }
    }

    /// The plate of frame `index`, linear RGB, `w` × `h`.
    pub(crate) fn read(&self, index: u64, w: usize, h: usize) -> Result<Array3<f32>, RuntimeError> {
        if let Some(n) = self.limit()
            && index >= n
        {
            return Err(RuntimeError::Frame {
                index,
                message: format!(
                    "the plate has {} (0 to {})",
                    crate::clip::frames_count(n),
                    n.saturating_sub(1)
                ),
            });
        }
        let check = |img: Array3<f32>, path: &Path, what: &str| {
            // The same bounds as extract's frames.
            crate::clip::check_sample_range(path, &img).map_err(|e| input(path, e))?;
            let (ih, iw, _) = img.dim();
            if (iw, ih) != (w, h) {
                return Err(input(
                    path,
                    format!("plate {what} is {iw}×{ih} but the scene's camera is {w}×{h}"),
                ));
            }
            Ok(img)
        };
        match self {
            PlateFrames::Still { file, .. } => check(
                crate::imageio::read_rgb(file, Encoding::Linear, DecodeLimits::default())
                    .map_err(|e| input(file, e))?,
                file,
                "image",
            ),
            PlateFrames::Color { rgb, .. } => {
                Ok(Array3::from_shape_fn((h, w, 3), |(_, _, c)| rgb[c]))
            }
            PlateFrames::Footage(source) => {
                let path = source.frame_path(index as usize);
                let img = source
                    .read(index as usize, Encoding::Linear, DecodeLimits::default())
                    .map_err(|e| input(&path, e))?;
                check(
                    img,
                    &path,
                    &format!("frame (of {})", source.origin().display()),
                )
            }
        }
    }
}

impl DepthFrames {
    /// The scene's depth, when an effect reads it (`needed`); a single image is read now.
    pub(crate) fn new(
        depth: Depth,
        needed: bool,
        w: u32,
        h: u32,
    ) -> Result<DepthFrames, RuntimeError> {
        Ok(match depth {
            Depth::None => DepthFrames::None,
            _ if !needed => {
                // Read by nothing, but a wrong path or size is still a mistake in the scene,
                // said now rather than when an effect is added; the header alone is read.
                // (`Depth::None` is matched above, so the "no depth" error is never made.)
                depth_header(&depth, w, h, || RuntimeError::Input {
                    path: PathBuf::new(),
                    message: "no depth".into(),
                })?;
                DepthFrames::None
            }
            Depth::Image { path, scale } => DepthFrames::One(load_depth(&path, scale, w, h)?),
            Depth::Folder { path, scale } => DepthFrames::Folder {
                files: list_folder(&path)?,
                scale,
            },
        })
    }

    /// The plate depth of frame `index` (metres, `f32::MAX` for no surface), if any.
    pub(crate) fn read(
        &self,
        index: u64,
        w: u32,
        h: u32,
    ) -> Result<Option<Array2<f32>>, RuntimeError> {
        match self {
            DepthFrames::None => Ok(None),
            DepthFrames::One(d) => Ok(Some(d.clone())),
            DepthFrames::Folder { files, scale } => {
                let path = files
                    .get(index as usize)
                    .ok_or_else(|| RuntimeError::Frame {
                        index,
                        message: format!(
                            "the depth folder has {}",
                            crate::clip::frames_count(files.len() as u64)
                        ),
                    })?;
                load_depth(path, *scale, w, h).map(Some)
            }
        }
    }
}

/// The depth image of frame 0 and its scale: the image, or a folder's first file.
fn first_depth_file(
    depth: &Depth,
    none: fn() -> RuntimeError,
) -> Result<(PathBuf, f64), RuntimeError> {
    match depth {
        Depth::Image { path, scale } => Ok((path.clone(), *scale)),
        Depth::Folder { path, scale } => {
            let (files, _) = crate::clip::list_frames(path).map_err(|e| RuntimeError::Input {
                path: path.clone(),
                message: e.to_string(),
            })?;
            let first = files.first().ok_or_else(|| RuntimeError::Input {
                path: path.clone(),
                message: "the depth folder holds no images".into(),
            })?;
            Ok((first.clone(), *scale))
        }
        Depth::None => Err(none()),
    }
}

/// Frame 0's depth (metres), decoded; `none()` is the error when the scene has none.
pub(crate) fn first_depth(
    depth: &Depth,
    w: u32,
    h: u32,
    none: fn() -> RuntimeError,
) -> Result<Array2<f32>, RuntimeError> {
    let (path, scale) = first_depth_file(depth, none)?;
    load_depth(&path, scale, w, h)
}

/// Checks frame 0's depth from its header alone (readable, `w` × `h`), decoding nothing.
pub(crate) fn depth_header(
    depth: &Depth,
    w: u32,
    h: u32,
    none: fn() -> RuntimeError,
) -> Result<(), RuntimeError> {
    let (path, _) = first_depth_file(depth, none)?;
    depth_size(&path, w, h).map(|_| ())
}

/// A depth image's reader after its header is checked: readable, and `width` × `height`.
fn depth_size(
    path: &Path,
    width: u32,
    height: u32,
) -> Result<Option<image::ImageFormat>, RuntimeError> {
    let reader = crate::imageio::open_image(path).map_err(|e| input(path, e))?;
    let format = reader.format();
    let (w, h) = reader
        .into_dimensions()
        .map_err(|e| input(path, format!("not a readable image: {e}")))?;
    if w != width || h != height {
        return Err(input(
            path,
            format!("depth is {w}×{h}, the camera is {width}×{height}"),
        ));
    }
    Ok(format)
}

/// Reads a depth image as camera depth in metres: a 16-bit greyscale PNG (metres = the
/// integer × `scale`) or a float image such as EXR (metres = value × `scale`). Values that
/// are zero, negative or not finite mean "no surface" and become `f32::MAX`.
/// Depths from this far (metres) on are no surface: past any plate's scene.
pub(crate) const NO_SURFACE_BEYOND: f64 = 1e9;

pub fn load_depth(
    path: &Path,
    scale: f64,
    width: u32,
    height: u32,
) -> Result<Array2<f32>, RuntimeError> {
    let format = depth_size(path, width, height)?;
    let raw: Vec<f32> = if format == Some(image::ImageFormat::Png) {
        let img = crate::imageio::open_image(path)
            .map_err(|e| input(path, e))?
            .decode()
            .map_err(|e| input(path, format!("corrupt image: {e}")))?;
        match img {
            image::DynamicImage::ImageLuma16(g) => {
                g.into_raw().into_iter().map(|v| v as f32).collect()
            }
            image::DynamicImage::ImageLumaA16(g) => {
                g.into_raw().chunks(2).map(|v| v[0] as f32).collect()
            }
            _ => {
                return Err(input(
                    path,
                    "a depth PNG must be 16-bit greyscale (value × depth.scale = metres)",
                ));
            }
        }
    } else {
        crate::imageio::read_gray(path, DecodeLimits::default())
            .map_err(|e| input(path, e))?
            .into_raw_vec_and_offset()
            .0
    };
    // A depth is a distance: NaN, an infinity or a negative value is no depth a camera
    // sees, and is refused as extract refuses a sample out of range (0 means no surface,
    // as does a distance too large to be one, such as a renderer's 1e10 for the sky).
    if let Some((i, v)) = raw
        .iter()
        .enumerate()
        .find(|(_, v)| !v.is_finite() || **v < 0.0)
    {
        let (x, y) = (i % width as usize, i / width as usize);
        return Err(input(
            path,
            format!(
                "pixel ({x}, {y}) holds {}, which is no depth: depths are distances in metres, finite and not negative (0 for no surface)",
                crate::budget::Number(*v as f64)
            ),
        ));
    }
    let m = raw
        .into_iter()
        .map(|v| {
            let d = v as f64 * scale;
            if d.is_finite() && d > 0.0 && d < NO_SURFACE_BEYOND {
                d as f32
            } else {
                f32::MAX
            }
        })
        .collect();
    Ok(Array2::from_shape_vec((height as usize, width as usize), m).expect("shape checked"))
}

/// Writes a frame atomically: PNG (8-bit sRGB of the RGB) or EXR (linear f32 R, G, B and
/// the rain's α as channel `rain.A`).
pub fn write_frame(frame: &Frame, path: &Path, format: Format) -> Result<(), RuntimeError> {
    let werr = |m: String| RuntimeError::Write {
        path: path.to_path_buf(),
        message: m,
    };
    // Inputs are bounded so this cannot happen; if it ever does, no NaN reaches a file.
    let bad = frame
        .rgb
        .iter()
        .chain(frame.alpha.iter())
        .filter(|v| !v.is_finite())
        .count();
    if bad > 0 {
        return Err(werr(format!(
            "the rendered frame holds {bad} values that are NaN or infinite (a bug: please report it with the scene and pack)"
        )));
    }
    match format {
        Format::Png => {
            crate::imageio::write_png_srgb(path, &frame.rgb).map_err(|e| werr(e.to_string()))
        }
        Format::Exr => {
            use exr::prelude::*;
            let (h, w, _) = frame.rgb.dim();
            let chan = |name: &str, v: Vec<f32>| AnyChannel::new(name, FlatSamples::F32(v));
            let plane = |j: usize| frame.rgb.iter().skip(j).step_by(3).copied().collect();
            let channels = AnyChannels::sort(SmallVec::from_vec(vec![
                chan("R", plane(0)),
                chan("G", plane(1)),
                chan("B", plane(2)),
                chan("rain.A", frame.alpha.iter().copied().collect()),
            ]));
            let layer = Layer::new(
                (w, h),
                LayerAttributes::default(),
                // Increasing line order, not FAST_LOSSLESS's "unspecified": parallel
                // compression would otherwise write the tiles in whatever order the
                // threads finish, and two renders of one frame would differ in bytes.
                exr::image::Encoding {
                    compression: Compression::RLE,
                    blocks: Blocks::Tiles(Vec2(64, 64)),
                    line_order: LineOrder::Increasing,
                },
                channels,
            );
            let mut bytes = std::io::Cursor::new(Vec::new());
            Image::from_layer(layer)
                .write()
                .to_buffered(&mut bytes)
                .map_err(|e| werr(e.to_string()))?;
            crate::atomic::write_file(path, bytes.get_ref()).map_err(|e| werr(e.to_string()))
        }
    }
}
