//! Which tiles a frame is cut into, and how large they may be (docs/math.md §17).

use serde::Serialize;

/// A rectangle of the frame, in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Rect {
    pub x: usize,
    pub y: usize,
    pub width: usize,
    pub height: usize,
}

impl Rect {
    pub fn area(&self) -> usize {
        self.width * self.height
    }
}

/// One tile: the core it contributes to the result, and the region (core and margin,
/// clipped to the frame) it is solved on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Tile {
    pub core: Rect,
    pub region: Rect,
}

/// How `extract` cuts the frame: `--tile auto|off|N`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TileSize {
    /// Tiles only when the whole clip would need more than [`WHOLE_CLIP_LIMIT`], each sized
    /// so its solve fits [`TILE_STATE_BYTES`].
    #[default]
    Auto,
    /// Never: the whole frame is one problem.
    Off,
    /// Cores of N × N pixels.
    Size(usize),
}

impl std::str::FromStr for TileSize {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "auto" => Ok(TileSize::Auto),
            "off" => Ok(TileSize::Off),
            t => match t.parse::<usize>() {
                Ok(n) if (MIN_CORE..=MAX_CORE).contains(&n) => Ok(TileSize::Size(n)),
                Ok(n) => Err(format!(
                    "tile size {n} is out of range: a tile's core is {MIN_CORE} to {MAX_CORE} pixels"
                )),
                Err(_) => Err(format!(
                    "'{s}' is not a tile size: expected auto, off or a number of pixels, e.g. 512"
                )),
            },
        }
    }
}

/// The smallest core: below it the margins cost more than the core is worth.
pub const MIN_CORE: usize = 32;
/// The largest core accepted.
pub const MAX_CORE: usize = 16384;
/// Margin solved around each core and dropped (`--tile-overlap`, default): the α-step couples
/// a pixel to its neighbours one pixel away along D, the S-step's smoothness term spreads
/// through the rain-covered pixels it fills in; 32 px is far beyond both on rain footage.
pub const DEFAULT_OVERLAP: usize = 32;
/// The widest overlap accepted: beyond it a tile's margins dwarf its core.
pub const MAX_OVERLAP: usize = 1024;
/// Extra margin read around each tile for the camera-drift alignment, which samples a frame
/// up to the drift away: drift beyond it eats into the overlap (and a note says so).
pub const ALIGN_RESERVE: usize = 16;
/// `--tile auto` solves the whole clip at once when its estimate is at most this.
pub const WHOLE_CLIP_LIMIT: f64 = 2.0 * GIB;
/// `--tile auto` sizes tiles (and the proxy) so one tile's solve needs about this much.
pub const TILE_STATE_BYTES: f64 = 0.75 * GIB;
const GIB: f64 = (1u64 << 30) as f64;

/// The tiles of a `width` × `height` frame with cores of `core` px and `margin` px around
/// them, in raster order; the last row and column of cores are narrower where the frame
/// does not divide.
pub fn grid(width: usize, height: usize, core: usize, margin: usize) -> Vec<Tile> {
    let core = core.max(1);
    let mut tiles = Vec::new();
    for y in (0..height).step_by(core) {
        for x in (0..width).step_by(core) {
            let c = Rect {
                x,
                y,
                width: core.min(width - x),
                height: core.min(height - y),
            };
            let (x0, y0) = (x.saturating_sub(margin), y.saturating_sub(margin));
            let (x1, y1) = (
                (x + c.width + margin).min(width),
                (y + c.height + margin).min(height),
            );
            tiles.push(Tile {
                core: c,
                region: Rect {
                    x: x0,
                    y: y0,
                    width: x1 - x0,
                    height: y1 - y0,
                },
            });
        }
    }
    tiles
}

/// The core side `--tile auto` picks for `frames` frames: the largest whose region (core
/// and two margins) keeps one tile's solve within [`TILE_STATE_BYTES`], at the solve's
/// bytes per pixel-frame and per pixel.
pub fn auto_core(frames: usize, margin: usize, per_pixel_frame: f64, per_pixel: f64) -> usize {
    let per_px = per_pixel_frame * frames.max(1) as f64 + per_pixel;
    let side = (TILE_STATE_BYTES / per_px).sqrt() as usize;
    side.saturating_sub(2 * margin).clamp(MIN_CORE, MAX_CORE)
}

/// The central square of the frame as large as one tile's region (clipped to the frame):
/// where the camera's drift is measured.
pub fn central(width: usize, height: usize, side: usize) -> Rect {
    let (w, h) = (side.min(width), side.min(height));
    Rect {
        x: (width - w) / 2,
        y: (height - h) / 2,
        width: w,
        height: h,
    }
}

/// The proxy the clip-wide quantities are solved on: a mosaic as large as [`central`]'s
/// square, of g × g patches spread evenly over the frame (g = ⌈√(frame / square)⌉, at most
/// [`MAX_PROXY_GRID`]), so that the rain colour, the direction and the noise floors are
/// sampled from the whole frame rather than its centre. Each entry is a patch of the frame
/// and where it goes in the mosaic; the mosaic's size is [`mosaic_size`].
pub fn proxy_patches(width: usize, height: usize, side: usize) -> Vec<(Rect, [usize; 2])> {
    let square = central(width, height, side);
    let ratio = (width * height) as f64 / square.area().max(1) as f64;
    let g = (ratio.sqrt().ceil() as usize).clamp(1, MAX_PROXY_GRID);
    let (pw, ph) = (square.width / g, square.height / g);
    if g == 1 || pw < MIN_CORE || ph < MIN_CORE {
        return vec![(square, [0, 0])];
    }
    let mut out = Vec::with_capacity(g * g);
    for i in 0..g {
        for j in 0..g {
            // Patch centres at ((j + ½)·W/g, (i + ½)·H/g), kept inside the frame.
            let cx = (2 * j + 1) * width / (2 * g);
            let cy = (2 * i + 1) * height / (2 * g);
            let x = cx.saturating_sub(pw / 2).min(width - pw);
            let y = cy.saturating_sub(ph / 2).min(height - ph);
            out.push((
                Rect {
                    x,
                    y,
                    width: pw,
                    height: ph,
                },
                [j * pw, i * ph],
            ));
        }
    }
    out
}

/// The mosaic's (width, height) for `patches`.
pub fn mosaic_size(patches: &[(Rect, [usize; 2])]) -> (usize, usize) {
    patches.iter().fold((0, 0), |(w, h), (r, [x, y])| {
        (w.max(x + r.width), h.max(y + r.height))
    })
}

/// The proxy's side for tiles of region side `region`: √2 × larger, so it holds two tiles'
/// pixels. The proxy's C drifts from the whole frame's as its border grows against its
/// area (α and C trade along a shallow valley, and the border's pixels see less of their
/// neighbourhood): on the light sample clip a proxy of 48% of the frame put C 0.6% high and
/// α RMSE 9% up, one of 75% 0.2% and 2% down. Its solve is the extraction's peak memory.
pub fn proxy_side(region: usize) -> usize {
    (region as f64 * std::f64::consts::SQRT_2).round() as usize
}

/// The most patches a side of the proxy mosaic takes.
pub const MAX_PROXY_GRID: usize = 4;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cores_cover_the_frame_once_and_regions_hold_their_cores() {
        let (w, h) = (1000, 700);
        let tiles = grid(w, h, 256, 40);
        let mut count = vec![0u8; w * h];
        for t in &tiles {
            let (c, r) = (t.core, t.region);
            assert!(r.x <= c.x && r.y <= c.y);
            assert!(r.x + r.width >= c.x + c.width && r.y + r.height >= c.y + c.height);
            assert!(r.x + r.width <= w && r.y + r.height <= h);
            for y in c.y..c.y + c.height {
                for x in c.x..c.x + c.width {
                    count[y * w + x] += 1;
                }
            }
        }
        assert!(count.iter().all(|&n| n == 1));
        // ceil(1000/256) × ceil(700/256) = 4 × 3.
        assert_eq!(tiles.len(), 12);
        // An interior tile has its full margin: 256 + 2·40.
        assert_eq!(tiles[5].region.width, 336);
    }

    #[test]
    fn the_proxy_mosaic_samples_the_whole_frame_without_overlap() {
        // 3840×2160 with a 614 px square: ratio 22 → 4 × 4 patches of 153 × 153.
        let p = proxy_patches(3840, 2160, 614);
        assert_eq!(p.len(), 16);
        assert_eq!(mosaic_size(&p), (612, 612));
        for (r, _) in &p {
            assert!(r.x + r.width <= 3840 && r.y + r.height <= 2160);
        }
        // The patches reach every quarter of the frame.
        assert!(p.iter().any(|(r, _)| r.x < 960 && r.y < 540));
        assert!(p.iter().any(|(r, _)| r.x > 2880 && r.y > 1620));
        // A frame no larger than the square is its own proxy.
        assert_eq!(
            proxy_patches(300, 200, 614),
            vec![(central(300, 200, 614), [0, 0])]
        );
    }

    #[test]
    fn tile_sizes_parse_and_absurd_ones_are_refused() {
        assert_eq!("auto".parse::<TileSize>(), Ok(TileSize::Auto));
        assert_eq!("off".parse::<TileSize>(), Ok(TileSize::Off));
        assert_eq!("512".parse::<TileSize>(), Ok(TileSize::Size(512)));
        assert!("8".parse::<TileSize>().is_err());
        assert!("99999999999".parse::<TileSize>().is_err());
        assert!("big".parse::<TileSize>().is_err());
    }

    #[test]
    fn auto_tiles_shrink_as_the_clip_grows_longer() {
        let a = auto_core(20, 48, 32.0, 200.0);
        let b = auto_core(200, 48, 32.0, 200.0);
        assert!(a > b && b >= MIN_CORE);
        // 60 frames: region² · (32·60 + 200) ≤ 0.75 GiB → region ≤ 614.
        let c = auto_core(60, 48, 32.0, 200.0);
        assert!((c + 96) as f64 <= (0.75 * GIB / (32.0 * 60.0 + 200.0)).sqrt());
    }
}
