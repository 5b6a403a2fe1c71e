//! The command line's grammar (clap): every option, its default and its help text. The
//! values are parsed here and checked by the library (`rainbake::commands`), which holds
//! every bound once.

use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "rainbake",
    version,
    about = "Turn footage of real rain into rain assets, and render physically lit rain over plates.",
    long_about = "rainbake implements \"Real-time rendering of realistic rain\" (Wang et al. 2006).\n\n\
        A typical session:\n  \
        rainbake extract clip/ -o rain.rainpack --report report.json   # bake an asset pack\n  \
        rainbake inspect rain.rainpack --contact-sheet strokes.png      # look at what was baked\n  \
        rainbake optics --orders 9 --bands 4                            # the raindrop's light transfer\n  \
        rainbake render rain.rainpack --scene scene.toml --out frames/  # rain over your plate\n\n\
        Exit codes: 0 success; 2 bad or unreadable input, or an output path that holds something \
        rainbake will not replace (the message names the file); 1 anything else (an output \
        that cannot be written, a full disk, another rainbake writing the same pack); 130, 143 \
        or 129 when stopped by SIGINT (Ctrl-C), SIGTERM or SIGHUP, after removing what it had not \
        finished (a finished output, and whatever was at an output before, stay as they were)."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Extract rain from a static-camera clip into an asset pack
    Extract(ExtractArgs),
    /// Print what a pack holds: strokes, sizes, memory, direction, colour, SH bands, table.
    Inspect(InspectArgs),
    /// Raindrop optics: power per scattering order, caustics, zonal SH coefficients.
    Optics(OpticsArgs),
    /// Render lit rain from a pack over plate frames, as a scene file describes
    ///
    /// Render lit rain from a pack over plate frames, as a scene file describes (PNG or EXR
    /// per frame, on the GPU through wgpu or with the CPU twin).
    Render(RenderArgs),
    /// Pool packs into one (the windows of a long clip, each extracted on its own)
    ///
    /// Pool packs into one (the windows of a long clip, each extracted on its own):
    /// strokes re-scored on one scale, duplicates removed, the best spread across the packs
    /// and across the frame, the atlas rebuilt. The packs must share their light.
    Merge(MergeArgs),
}

#[derive(clap::Args)]
pub struct MergeArgs {
    /// The packs to pool, in window order
    ///
    /// The packs to pool (at least one), in window order: a duplicate stroke is kept from
    /// the first pack that holds it.
    #[arg(required = true, value_name = "PACK")]
    pub packs: Vec<PathBuf>,
    /// The merged pack to write
    ///
    /// The merged pack to write. As extract's -o: an existing pack there is replaced in one
    /// atomic step once the new one loads back; anything else is refused unless --force.
    #[arg(short, long, value_name = "PACK")]
    pub output: PathBuf,
    /// Strokes in the merged pack (default: as many as the largest input holds).
    #[arg(long, value_name = "N")]
    pub strokes: Option<usize>,
    /// Least distance between strokes' centres, pixels
    ///
    /// Least distance between strokes' centres, pixels, so that one
    /// bright spot of a static shot does not fill the atlas from every window (0: none).
    #[arg(long, value_name = "PX", default_value_t = rainbake::pack::merge::MergeSettings::default().min_spacing_px)]
    pub min_spacing: f32,
    /// Replace anything at -o (never an input)
    ///
    /// Replace whatever is at the -o path, even a file or a folder that is not a pack
    /// (never a device or FIFO, never an input).
    #[arg(long)]
    pub force: bool,
    /// Most memory it may use (4G, 512M; default: half)
    ///
    /// Refuse to start when holding the packs would need more memory than this (e.g. 4G,
    /// 512M; default: half of this machine's memory). The message says what it would need.
    #[arg(long, value_name = "SIZE", value_parser = parse_budget)]
    pub memory_budget: Option<rainbake::budget::Bytes>,
}

#[derive(clap::Args)]
#[command(
    after_help = "More in --help: the solver's weights and priors (--encoding, --tolerance, --lambda, \
        --mu, --sparsity, --noise, --color-fit, --alpha-solver), --tile-overlap, and the light's \
        settings (--orders, --bands, --table-resolution, --zonal-window).",
    after_long_help = "Exit codes: 0 success; 2 bad input, a job above the memory budget, or an \
        output that holds something rainbake will not replace; 1 anything else; 128 + the \
        signal's number when stopped. More in docs/commands.md."
)]
pub struct ExtractArgs {
    /// The footage: a folder of frames or a video file (at least 4 frames)
    ///
    /// The footage: a folder of frames (PNG 8/16-bit, JPEG, TIFF, OpenEXR) in natural order
    /// (frame2 before frame10; other files are skipped with a note), or a video file (.mov,
    /// .mp4, .mkv, .avi, .mxf, …; any codec the installed ffmpeg decodes, read through the
    /// ffmpeg program, 10/12-bit kept, BT.709 or sRGB undone to linear). At least 4 frames;
    /// the paper used 20.
    pub clip: PathBuf,
    /// The pack to write [default: <CLIP>.rainpack]
    ///
    /// The pack directory to write (default: <CLIP>.rainpack beside the clip). An existing
    /// pack there is replaced in one atomic step once the new one is complete and loads
    /// back. Anything else at that path (a file, a folder rainbake did not write) is
    /// refused unless --force; a path inside the clip, or holding it, is always refused.
    #[arg(short, long, value_name = "PACK")]
    pub output: Option<PathBuf>,
    /// Replace anything at -o (never an input)
    ///
    /// Replace whatever is at the -o path, even a file or a folder that is not a pack
    /// (never a device or FIFO, never the clip itself).
    #[arg(long)]
    pub force: bool,
    /// Most memory it may use (4G, 512M; default: half)
    ///
    /// Refuse to start when the extract would need more memory than this (e.g. 4G, 512M;
    /// default: half of this machine's memory). The message says what it would need.
    #[arg(long, value_name = "SIZE", value_parser = parse_budget)]
    pub memory_budget: Option<rainbake::budget::Bytes>,
    /// Write a JSON report (`-`: standard output)
    ///
    /// Write a JSON report: direction per frame and for the clip, rain colour, the energy
    /// after every solver step, iterations, stroke count, seconds per stage. `-` writes it to
    /// standard output (the summary line then goes to standard error); a pipe or a
    /// terminal (/dev/stdout, a FIFO, /dev/null) is written into as it is (default: not
    /// written).
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    /// Also write the clean plate (EXR or 16-bit PNG)
    ///
    /// Also write the extracted clean plate S (.exr: linear float; otherwise 16-bit sRGB PNG;
    /// default: not written).
    #[arg(long, value_name = "FILE")]
    pub background: Option<PathBuf>,
    /// Also write every frame's rain matte α into DIR
    ///
    /// Also write the rain matte α of every frame as 16-bit greyscale PNGs into DIR (default:
    /// not written).
    #[arg(long, value_name = "DIR")]
    pub alpha: Option<PathBuf>,
    /// Also write the frames without their rain into DIR
    ///
    /// Also write every frame with its rain removed, (I − αC)/(1 − α), as 16-bit sRGB PNGs
    /// into DIR: the clean plate of a scene that moves. Where α > 0.9 too little of the
    /// scene shows through, and the pixel takes the clean plate (docs/math.md §18; default:
    /// not written).
    #[arg(long, value_name = "DIR")]
    pub derained: Option<PathBuf>,
    /// Also write masks of moving objects into DIR
    ///
    /// Also write where moving objects are in every frame (255 moving, 0 static) as 8-bit
    /// greyscale PNGs into DIR; the report's `motion` gives their share (docs/math.md §19;
    /// default: not written).
    #[arg(long, value_name = "DIR")]
    pub motion_mask: Option<PathBuf>,
    /// Light the rain with this panorama
    ///
    /// Light the rain with this equirectangular panorama (.hdr, .exr, PNG/JPEG) instead of
    /// the environment built from the clean plate (the default).
    #[arg(long, value_name = "PANORAMA")]
    pub env: Option<PathBuf>,
    /// Use only frames A to B (numbers or timecodes)
    ///
    /// Use only frames A to B (inclusive; default: every frame): in a folder, the numbers in
    /// the file names when every name has one, else 1-based positions; in a video, its
    /// frame numbers from 0, or a timecode range HH:MM:SS:FF-HH:MM:SS:FF (`;` before FF for
    /// drop-frame) counted from the file's start timecode (from 00:00:00:00 at its first
    /// frame when it records none).
    #[arg(long, value_name = "A-B")]
    pub frames: Option<rainbake::clip::FrameSpan>,
    /// Solve on linear light (decode sRGB; default) or on the stored values as the paper did.
    #[arg(hide_short_help = true, long, value_enum, default_value = "linear")]
    pub encoding: EncodingArg,
    /// Most EM iterations
    ///
    /// Most EM iterations (each: α-step, direction, S-step, C-step).
    #[arg(long, value_name = "N", default_value_t = solve_defaults().max_iterations)]
    pub iterations: u32,
    /// Stop when the energy's relative decrease in an iteration falls below this.
    #[arg(hide_short_help = true, long, value_name = "TOL", default_value_t = solve_defaults().tolerance)]
    pub tolerance: f64,
    /// Weight λ of the background's smoothness (paper: 1/20).
    #[arg(hide_short_help = true, long, default_value_t = solve_defaults().lambda)]
    pub lambda: f64,
    /// Weight μ of α's smoothness along the rain (paper: 1/4).
    #[arg(hide_short_help = true, long, default_value_t = solve_defaults().mu)]
    pub mu: f64,
    /// κ of the sparsity prior that keeps noise out of α [default: per clip]
    ///
    /// κ of the sparsity prior ν·Σα that keeps real footage's noise and moving scenery out of
    /// α: rain must beat κ robust standard deviations of the pixel's own temporal variation
    /// (0 = the paper's energy exactly). By default chosen per clip — 4 where the rain is near
    /// the noise's level, less for denser rain read by the static model, down to 0.5 (the
    /// report's `sparsity` gives the κ used; docs/math.md §9, docs/accuracy.md §8).
    #[arg(hide_short_help = true, long, value_name = "KAPPA")]
    pub sparsity: Option<f64>,
    /// How the sparsity prior reads each pixel's noise
    ///
    /// How the sparsity prior reads each pixel's noise. `scene-motion`: from its spread below
    /// the temporal median, which takes in what real footage does besides rain (leaves in
    /// wind, compression, the sub-pixel residue of alignment), so α does not take it for
    /// rain. `static`: from its darkest samples, which even dense rain cannot reach. `auto`
    /// takes scene-motion on clips of 16 frames or more unless the rain is so dense that it
    /// reaches below the median at most pixels (the report's `noise_ratio` ≥ 2), else static
    /// (with fewer frames the few samples below the median read rain as noise).
    #[arg(
        hide_short_help = true,
        long,
        value_enum,
        default_value = "auto",
        value_name = "MODEL"
    )]
    pub noise: NoiseArg,
    /// How the rain colour C is found
    ///
    /// How the rain colour C is found. `lines` (default): under rain I = S + α(C − S), so C
    /// lies on the line from the background through every rain sample; C is where those
    /// lines meet, and it is held through the solve, since the paper's C-steps trade C's
    /// brightness against α's (they end a few percent bright, α dim). Where the lines do not
    /// meet in one colour (moving objects or highlights among the samples, or a scene of
    /// one hue), the solve falls back to `energy` and says so. `energy`: the paper's C⁰
    /// (a high percentile of the brightened samples) and C-steps (docs/math.md §1).
    #[arg(hide_short_help = true, long, value_name = "lines|energy", default_value_t = solve_defaults().color_fit)]
    pub color_fit: rainbake::bake::solve::ColorFit,
    /// How the α-step's quadratic is solved
    ///
    /// How the α-step's box-constrained quadratic is solved. `psor` (default): projected
    /// successive over-relaxation, exact coordinate steps on the box, 5 sweeps per step.
    /// `lbfgs`: argmin's L-BFGS (10 iterations per step) with the box as a penalty, an
    /// independent solver to check PSOR against; on the sample clips it takes 8–18× the
    /// solve time and leaves α 1.2–1.5× as far from the truth (docs/accuracy.md §7).
    #[arg(hide_short_help = true, long, value_name = "psor|lbfgs", default_value_t = rainbake::bake::solve::SolveSettings::default().alpha_solver)]
    pub alpha_solver: rainbake::bake::solve::AlphaMethod,
    /// Do not align the frames of a drifting camera
    ///
    /// Solve the frames as they are, even when the camera drifts (by default a drift of half
    /// a pixel or more is measured by phase correlation and the frames are aligned
    /// onto the middle one; the report gives the shift of every frame).
    #[arg(long)]
    pub no_align: bool,
    /// Treat every pixel as static scene
    ///
    /// Solve every pixel as static scene, as the paper does (by default moving objects —
    /// cars, people, flashing lights: wide blobs that persist over frames, unlike rain's thin
    /// one-frame streaks — are found, kept out of the clean plate and the strokes, and the
    /// rain over them is solved against their own surface; docs/math.md §19).
    #[arg(long)]
    pub no_motion: bool,
    /// Solve in tiles to bound memory
    ///
    /// Solve the frame in tiles of N × N pixels (with a margin solved and dropped around
    /// each), so that peak memory is set by one tile rather than the frame; the clip-wide
    /// quantities (rain colour, direction, the prior's noise floors) come from a solve of a
    /// proxy (a mosaic of patches spread over the frame, two tiles large), and the frames and
    /// α go through scratch files (--temp-dir; docs/math.md §17).
    /// `auto` (default) tiles only a clip whose whole solve would need more than 2 GiB,
    /// sizing tiles to about 0.75 GiB each; `off` never tiles.
    #[arg(long, value_name = "auto|off|N", default_value = "auto")]
    pub tile: rainbake::bake::tiles::plan::TileSize,
    /// Margin solved around every tile and dropped, in pixels
    ///
    /// Margin, in pixels, solved around every tile and dropped (plus 16 px reserved for the
    /// camera-drift alignment).
    #[arg(hide_short_help = true, long, value_name = "PX", default_value_t = rainbake::bake::tiles::plan::DEFAULT_OVERLAP)]
    pub tile_overlap: usize,
    /// Folder for tiled scratch files [default: $TMPDIR]
    ///
    /// Folder for a tiled extraction's scratch files (every frame's tiles and α, removed
    /// when done, or when the run is stopped; its free space is checked first; made if
    /// missing, and then removed at the end) (default: the system's temporary folder,
    /// $TMPDIR, else /tmp).
    #[arg(long, value_name = "DIR")]
    pub temp_dir: Option<PathBuf>,
    /// Strokes to keep in the atlas.
    #[arg(long, value_name = "N", default_value_t = rainbake::bake::strokes::StrokeSettings::default().count)]
    pub strokes: usize,
    /// Horizontal field of view, in degrees
    ///
    /// Horizontal field of view of the camera, in degrees, for the plate environment.
    #[arg(long, value_name = "DEG", default_value_t = rainbake::bake::ExtractSettings::default().hfov_deg)]
    pub hfov: f64,
    /// Refractive index, or R,G,B
    ///
    /// Refractive index of the drops: one value, or three (R,G,B) for dispersion.
    #[arg(long, value_name = "P[,P,P]", default_value_t = Ior(optics_defaults().ior))]
    pub ior: Ior,
    /// Scattering orders kept in the transfer function.
    #[arg(hide_short_help = true, long, value_name = "N", default_value_t = optics_defaults().orders)]
    pub orders: u32,
    /// SH bands (4 = 16 coefficients, the paper's choice).
    #[arg(hide_short_help = true, long, value_name = "L", default_value_t = optics_defaults().bands)]
    pub bands: u32,
    /// Cube-map face resolution of the transfer table (128 → 98,304 directions).
    #[arg(hide_short_help = true, long, value_name = "R", default_value_t = optics_defaults().table_resolution)]
    pub table_resolution: u32,
    /// Zonal window against SH ringing (off by default, as in the paper).
    #[arg(hide_short_help = true, long, value_enum, default_value = "none")]
    pub zonal_window: WindowArg,
    /// Solve a long shot as windows of N frames
    ///
    /// Solve a long shot as windows of N consecutive frames, each its own static-background
    /// problem (own alignment, clean plate, colour and direction), so a scene that changes
    /// slowly or a camera that pans stays within the model; the windows' strokes are pooled
    /// into one pack (best by score, spread across the windows and the frame), the light
    /// comes from the middle window's clean plate, and the report has a section per window.
    /// Memory is then set by one window. A last window shorter than 4 frames joins the one
    /// before it (default: none, the clip is one problem).
    #[arg(long, value_name = "N", value_parser = parse_window)]
    pub window: Option<usize>,
    /// No progress bars, log or summary
    ///
    /// Quiet: no progress bars, no log and no summary on standard output (notes and errors
    /// still go to standard error).
    #[arg(short, long)]
    pub quiet: bool,
}

#[derive(clap::ValueEnum, Clone, Copy)]
pub enum EncodingArg {
    Linear,
    Encoded,
}

#[derive(clap::ValueEnum, Clone, Copy)]
pub enum NoiseArg {
    Auto,
    Static,
    SceneMotion,
}

impl From<NoiseArg> for rainbake::bake::solve::NoiseModel {
    fn from(n: NoiseArg) -> Self {
        use rainbake::bake::solve::NoiseModel;
        match n {
            NoiseArg::Auto => NoiseModel::Auto,
            NoiseArg::Static => NoiseModel::Static,
            NoiseArg::SceneMotion => NoiseModel::SceneMotion,
        }
    }
}

/// `--window N`: a number of frames (the SH zonal window is `--zonal-window`).
fn parse_window(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if n >= rainbake::clip::MIN_FRAMES => Ok(n),
        Ok(n) => Err(format!(
            "a window of {n} frame(s) cannot be solved: at least {} are needed",
            rainbake::clip::MIN_FRAMES
        )),
        Err(_) if ["none", "hann", "lanczos"].contains(&s.trim()) => Err(format!(
            "--window takes a number of frames; the SH zonal window is --zonal-window {s}"
        )),
        Err(_) => Err(format!("'{s}' is not a number of frames")),
    }
}

#[derive(clap::ValueEnum, Clone, Copy)]
pub enum WindowArg {
    None,
    Hann,
    Lanczos,
}

impl From<WindowArg> for rainbake::light::ZonalWindow {
    fn from(w: WindowArg) -> Self {
        match w {
            WindowArg::None => rainbake::light::ZonalWindow::None,
            WindowArg::Hann => rainbake::light::ZonalWindow::Hann,
            WindowArg::Lanczos => rainbake::light::ZonalWindow::Lanczos,
        }
    }
}

#[derive(clap::Args)]
pub struct InspectArgs {
    /// A pack directory written by `rainbake extract`.
    pub pack: PathBuf,
    /// Print the summary as JSON (for pipelines).
    #[arg(long)]
    pub json: bool,
    /// Draw every stroke enlarged in a labelled grid and write it as PNG (default: none).
    #[arg(long, value_name = "FILE.png")]
    pub contact_sheet: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct OpticsArgs {
    /// Relative refractive index of the drop (water in air: 1.333).
    #[arg(long, value_name = "P", default_value_t = 1.333)]
    pub ior: f64,
    /// Scattering orders to keep (1 = external reflection; the paper keeps 9).
    #[arg(long, value_name = "N", default_value_t = 9)]
    pub orders: u32,
    /// SH bands for the zonal coefficients (4 bands = 16 coefficients).
    #[arg(long, value_name = "L", default_value_t = 4)]
    pub bands: u32,
    /// Zonal window against SH ringing (off by default, as in the paper).
    #[arg(long, value_enum, default_value = "none")]
    pub window: WindowArg,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Draw D(θ), the paper's Figure 3, as a PNG
    ///
    /// Draw D(θ), the drop's outgoing distribution, on a log scale (the paper's Figure 3),
    /// as a PNG (default: none).
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct RenderArgs {
    /// A pack directory written by `rainbake extract`.
    pub pack: PathBuf,
    /// The scene file (TOML; see data/scene.toml)
    ///
    /// The scene: camera, rain, lighting, plate and depth (TOML; see data/scene.toml).
    #[arg(long, value_name = "FILE.toml")]
    pub scene: PathBuf,
    /// Folder for the frames (made if missing)
    ///
    /// Folder for the rendered frames (frame_00000.png, ...), created if missing.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Frames A to B only (0-based, or timecodes)
    ///
    /// Render only frames A to B (inclusive, 0-based into the plate; default: all). A
    /// still image or a colour plate serves any range; a video plate also takes a
    /// timecode range HH:MM:SS:FF-HH:MM:SS:FF in its own timecode (as extract's --frames).
    /// Each frame is a pure function of the seed and its index, so ranges can be split
    /// across machines.
    #[arg(long, value_name = "A-B")]
    pub frames: Option<rainbake::clip::FrameSpan>,
    /// GPU (wgpu) or the CPU twin
    ///
    /// Render on the GPU (wgpu; any Vulkan/Metal/DX12 adapter, or Mesa's lavapipe) or
    /// with the CPU twin.
    #[arg(long, value_name = "DEVICE", default_value = "gpu", value_parser = ["gpu", "cpu"])]
    pub device: String,
    /// png (8-bit sRGB) or exr (linear, with α)
    ///
    /// png: 8-bit sRGB. exr: linear float R, G, B plus the rain's own α as `rain.A`.
    #[arg(long, value_name = "FORMAT", default_value = "png", value_parser = ["png", "exr"])]
    pub format: String,
    /// Render over this plate instead of the scene's
    ///
    /// Render over this plate instead of the scene's (the default): a folder of frames, a
    /// video, or one image (a still plate, e.g. `extract --background`, under every frame
    /// of `--frames`; without `--frames`, the scene's `plate.count` frames, default 1).
    #[arg(long, value_name = "DIR|IMAGE")]
    pub plate: Option<PathBuf>,
    /// Also write the rain's own α of every frame into DIR
    ///
    /// Also write the rain's own α of every frame as a 16-bit greyscale PNG
    /// (`alpha_00000.png`, value = α·65535) into DIR: the rain mask, for compositing or as
    /// labels for training; default: not written).
    #[arg(long, value_name = "DIR")]
    pub alpha: Option<PathBuf>,
    /// Also write every frame's particles and quads as JSON
    ///
    /// Also write every rendered frame's particles, stroke quads and (with
    /// `[effects.splatter]`) splatter quads as JSON (debugging, and the input of
    /// scripts/ref/ref_composite.py; default: not written).
    #[arg(long, value_name = "FILE")]
    pub dump_particles: Option<PathBuf>,
    /// Also encode an H.264 preview (needs ffmpeg)
    ///
    /// Also encode the rendered frames as an H.264 preview (.mp4, .mov or .mkv): 8-bit
    /// sRGB as the PNG frames, 4:2:0 at CRF 18, at the scene's frame rate, through the
    /// ffmpeg program (install the `ffmpeg` package). Written in place only once complete
    /// (default: no preview).
    #[arg(long, value_name = "FILE.mp4")]
    pub preview: Option<PathBuf>,
    /// Print the passes that would run, and render nothing
    ///
    /// Print the passes that would run (in order, with the resources each allocates) and
    /// render nothing. Only the effects the scene's `[effects.*]` tables name have a pass.
    #[arg(long)]
    pub plan: bool,
    /// Most memory it may use (4G, 512M; default: half)
    ///
    /// Refuse to start when the render would need more memory than this (e.g. 4G, 512M;
    /// default: half of this machine's memory). The message says what it would need.
    #[arg(long, value_name = "SIZE", value_parser = parse_budget)]
    pub memory_budget: Option<rainbake::budget::Bytes>,
    /// Write over frames rainbake did not write
    ///
    /// Write over frame files already in the --out (or --alpha) folder that an earlier
    /// render did not write (a folder without rainbake's `.rainbake-frames` marker).
    #[arg(long)]
    pub force: bool,
    /// No progress bar, log or summary
    ///
    /// Quiet: no progress bar, no log and no summary on standard output (notes and errors
    /// still go to standard error).
    #[arg(short, long)]
    pub quiet: bool,
}

fn solve_defaults() -> rainbake::bake::solve::SolveSettings {
    rainbake::bake::solve::SolveSettings::default()
}

fn optics_defaults() -> rainbake::light::OpticsSettings {
    rainbake::light::OpticsSettings::default()
}

/// The drops' refractive index per channel (R, G, B), shown as one number when the three
/// agree (the help's default).
#[derive(Clone, Copy, Debug)]
pub struct Ior(pub [f64; 3]);

impl std::fmt::Display for Ior {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [r, g, b] = self.0;
        if r == g && g == b {
            write!(f, "{r}")
        } else {
            write!(f, "{r},{g},{b}")
        }
    }
}

impl std::str::FromStr for Ior {
    type Err = String;
    fn from_str(s: &str) -> Result<Ior, String> {
        parse_ior(s).map(Ior)
    }
}

fn parse_budget(s: &str) -> Result<rainbake::budget::Bytes, String> {
    rainbake::budget::parse_size(s)
}

/// `1.333` or `1.331,1.333,1.337`: one index for every channel, or one per channel (R, G,
/// B). Its bounds are the library's (`OpticsSettings::check`).
fn parse_ior(s: &str) -> Result<[f64; 3], String> {
    let bad = || {
        "expected one number or three (R,G,B), each above 1, e.g. 1.333 or 1.331,1.333,1.337"
            .to_string()
    };
    let vals: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    match vals.as_slice() {
        [p] => Ok([*p; 3]),
        [r, g, b] => Ok([*r, *g, *b]),
        _ => Err(bad()),
    }
}
