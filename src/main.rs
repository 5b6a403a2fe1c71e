//! The `rainbake` command line: parse, call the library, report. No algorithms here.

use clap::{Parser, Subcommand};
use rainbake::pack::Pack;
use std::path::PathBuf;
use std::process::ExitCode;

mod cli_progress;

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
        that cannot be written, a full disk, another rainbake writing the same pack)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Extract rain from a static-camera clip into an asset pack (<CLIP> is a folder of frames).
    Extract(ExtractArgs),
    /// Print what a pack holds: strokes, sizes, memory, direction, colour, SH bands, table.
    Inspect(InspectArgs),
    /// Raindrop optics: power per scattering order, caustics, zonal SH coefficients.
    Optics(OpticsArgs),
    /// Render lit rain from a pack over plate frames, as a scene file describes (PNG or EXR
    /// per frame, on the GPU through wgpu or with the CPU twin).
    Render(RenderArgs),
}

#[derive(clap::Args)]
struct ExtractArgs {
    /// Folder of frames (PNG 8/16-bit, JPEG, TIFF, OpenEXR), in natural order (frame2 before
    /// frame10); other files are skipped with a note. At least 4 frames; the paper used 20.
    clip: PathBuf,
    /// The pack directory to write (default: <CLIP>.rainpack beside the clip). An existing
    /// pack there is replaced in one atomic step once the new one is complete and loads
    /// back. Anything else at that path (a file, a folder rainbake did not write) is
    /// refused unless --force; a path inside the clip, or holding it, is always refused.
    #[arg(short, long, value_name = "PACK")]
    output: Option<PathBuf>,
    /// Replace whatever is at the -o path, even a file or a folder that is not a pack
    /// (never a device or FIFO, never the clip itself).
    #[arg(long)]
    force: bool,
    /// Refuse to start when the extract would need more memory than this (e.g. 4G, 512M;
    /// default: half of this machine's memory). The message says what it would need.
    #[arg(long, value_name = "SIZE", value_parser = parse_budget)]
    memory_budget: Option<rainbake::budget::Bytes>,
    /// Write a JSON report: direction per frame and for the clip, rain colour, the energy
    /// after every solver step, iterations, stroke count, seconds per stage.
    #[arg(long, value_name = "FILE.json")]
    report: Option<PathBuf>,
    /// Also write the extracted clean plate S (.exr: linear float; otherwise 16-bit sRGB PNG).
    #[arg(long, value_name = "FILE")]
    background: Option<PathBuf>,
    /// Also write the rain matte α of every frame as 16-bit greyscale PNGs into DIR.
    #[arg(long, value_name = "DIR")]
    alpha: Option<PathBuf>,
    /// Light the rain with this equirectangular panorama (.hdr, .exr, PNG/JPEG) instead of
    /// the environment built from the clean plate.
    #[arg(long, value_name = "PANORAMA")]
    env: Option<PathBuf>,
    /// Use only frames A to B (inclusive; the numbers in the file names when every name has
    /// one, else 1-based positions).
    #[arg(long, value_name = "A-B")]
    frames: Option<rainbake::clip::FrameRange>,
    /// Solve on linear light (decode sRGB; default) or on the stored values as the paper did.
    #[arg(long, value_enum, default_value = "linear")]
    encoding: EncodingArg,
    /// Most EM iterations (each: α-step, direction, S-step, C-step).
    #[arg(long, value_name = "N")]
    iterations: Option<u32>,
    /// Stop when the energy's relative decrease in an iteration falls below this.
    #[arg(long, value_name = "TOL")]
    tolerance: Option<f64>,
    /// Weight λ of the background's smoothness (paper: 1/20).
    #[arg(long)]
    lambda: Option<f64>,
    /// Weight μ of α's smoothness along the rain (paper: 1/4).
    #[arg(long)]
    mu: Option<f64>,
    /// κ of the sparsity prior ν·Σα that keeps real footage's noise and moving scenery out of
    /// α: rain must beat κ robust standard deviations of the pixel's own temporal variation
    /// (0 = the paper's energy exactly).
    /// [default: 4]
    #[arg(long, value_name = "KAPPA")]
    sparsity: Option<f64>,
    /// How the sparsity prior reads each pixel's noise. `scene-motion`: from its spread below
    /// the temporal median, which takes in what real footage does besides rain (leaves in
    /// wind, compression, the sub-pixel residue of alignment), so α does not take it for
    /// rain. `static`: from its darkest samples, which even dense rain cannot reach. `auto`
    /// takes scene-motion unless the rain is so dense that it reaches below the median at
    /// most pixels (the report's `noise_ratio` ≥ 2), then static.
    #[arg(long, value_enum, default_value = "auto", value_name = "MODEL")]
    noise: NoiseArg,
    /// Solve the frames as they are, even when the camera drifts (by default a drift of half
    /// a pixel or more is measured by phase correlation and the frames are aligned
    /// onto the middle one; the report gives the shift of every frame).
    #[arg(long)]
    no_align: bool,
    /// Number of strokes to keep in the atlas.
    #[arg(long, value_name = "N")]
    strokes: Option<usize>,
    /// Horizontal field of view of the camera, in degrees, for the plate environment.
    #[arg(long, value_name = "DEG", default_value_t = 36.0)]
    hfov: f64,
    /// Refractive index of the drops: one value, or three (R,G,B) for dispersion.
    #[arg(long, value_name = "P[,P,P]")]
    ior: Option<String>,
    /// Scattering orders kept in the transfer function.
    #[arg(long, value_name = "N")]
    orders: Option<u32>,
    /// SH bands (4 = 16 coefficients, the paper's choice).
    #[arg(long, value_name = "L")]
    bands: Option<u32>,
    /// Cube-map face resolution of the transfer table (128 → 98,304 directions).
    #[arg(long, value_name = "R")]
    table_resolution: Option<u32>,
    /// Zonal window against SH ringing (off by default, as in the paper).
    #[arg(long, value_enum, default_value = "none")]
    window: WindowArg,
    /// No progress bars.
    #[arg(short, long)]
    quiet: bool,
}

#[derive(clap::ValueEnum, Clone, Copy)]
enum EncodingArg {
    Linear,
    Encoded,
}

#[derive(clap::ValueEnum, Clone, Copy)]
enum NoiseArg {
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

#[derive(clap::ValueEnum, Clone, Copy)]
enum WindowArg {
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
struct InspectArgs {
    /// A pack directory written by `rainbake extract`.
    pack: PathBuf,
    /// Print the summary as JSON (for pipelines).
    #[arg(long)]
    json: bool,
    /// Draw every stroke enlarged in a labelled grid and write it as PNG.
    #[arg(long, value_name = "FILE.png")]
    contact_sheet: Option<PathBuf>,
}

#[derive(clap::Args)]
struct OpticsArgs {
    /// Relative refractive index of the drop (water in air: 1.333).
    #[arg(long, value_name = "P", default_value_t = 1.333)]
    ior: f64,
    /// Scattering orders to keep (1 = external reflection; the paper keeps 9).
    #[arg(long, value_name = "N", default_value_t = 9)]
    orders: u32,
    /// SH bands for the zonal coefficients (4 bands = 16 coefficients).
    #[arg(long, value_name = "L", default_value_t = 4)]
    bands: u32,
    /// Zonal window against SH ringing (off by default, as in the paper).
    #[arg(long, value_enum, default_value = "none")]
    window: WindowArg,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Draw D(θ), the drop's outgoing distribution, on a log scale (the paper's Figure 3),
    /// as a PNG.
    #[arg(long, value_name = "FILE.png")]
    plot: Option<PathBuf>,
}

#[derive(clap::Args)]
struct RenderArgs {
    /// A pack directory written by `rainbake extract`.
    pack: PathBuf,
    /// The scene: camera, rain, lighting, plate and depth (TOML; see data/scene.toml).
    #[arg(long, value_name = "FILE.toml")]
    scene: PathBuf,
    /// Folder for the rendered frames (frame_00000.png, ...), created if missing.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Render only frames A to B (inclusive, 0-based into the plate; default: all). A
    /// still image or a colour plate serves any range.
    /// Each frame is a pure function of the seed and its index, so ranges can be split
    /// across machines.
    #[arg(long, value_name = "A-B")]
    frames: Option<rainbake::clip::FrameRange>,
    /// Render on the GPU (wgpu; any Vulkan/Metal/DX12 adapter, or Mesa's lavapipe) or
    /// with the CPU twin.
    #[arg(long, value_name = "DEVICE", default_value = "gpu", value_parser = ["gpu", "cpu"])]
    device: String,
    /// png: 8-bit sRGB. exr: linear float R, G, B plus the rain's own α as `rain.A`.
    #[arg(long, value_name = "FORMAT", default_value = "png", value_parser = ["png", "exr"])]
    format: String,
    /// Render over this plate instead of the scene's: a folder of frames, or one image (a
    /// still plate, e.g. `extract --background`, under every frame of `--frames`; without
    /// `--frames`, the scene's `plate.count` frames, default 1).
    #[arg(long, value_name = "DIR|IMAGE")]
    plate: Option<PathBuf>,
    /// Also write the rain's own α of every frame as a 16-bit greyscale PNG
    /// (`alpha_00000.png`, value = α·65535) into DIR: the rain mask, for compositing or as
    /// labels for training.
    #[arg(long, value_name = "DIR")]
    alpha: Option<PathBuf>,
    /// Also write every rendered frame's particles, stroke quads and (with
    /// `[effects.splatter]`) splatter quads as JSON (debugging, and the input of
    /// scripts/ref_composite.py).
    #[arg(long, value_name = "FILE.json")]
    dump_particles: Option<PathBuf>,
    /// Print the passes that would run (in order, with the resources each allocates) and
    /// render nothing. Only the effects the scene's `[effects.*]` tables name have a pass.
    #[arg(long)]
    plan: bool,
    /// Refuse to start when the render would need more memory than this (e.g. 4G, 512M;
    /// default: half of this machine's memory). The message says what it would need.
    #[arg(long, value_name = "SIZE", value_parser = parse_budget)]
    memory_budget: Option<rainbake::budget::Bytes>,
    /// No progress bar.
    #[arg(short, long)]
    quiet: bool,
}

/// A failure the CLI reports: bad input (exit 2) or anything else (exit 1).
enum Failure {
    Input(String),
    Internal(String),
}

fn parse_budget(s: &str) -> Result<rainbake::budget::Bytes, String> {
    rainbake::budget::parse_size(s)
}

/// Set once standard output's reader has gone (`rainbake optics | head -1`).
static STDOUT_CLOSED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Writes to standard output the way Unix tools do: when the reader has closed the pipe,
/// the rest of the output is dropped and the work goes on to its end (files are still
/// written, the exit status is the work's); any other failure (a full disk) is an error.
fn out(text: std::fmt::Arguments) -> Result<(), Failure> {
    use std::io::Write;
    use std::sync::atomic::Ordering;
    if STDOUT_CLOSED.load(Ordering::Relaxed) {
        return Ok(());
    }
    let mut o = std::io::stdout().lock();
    match o.write_fmt(text).and_then(|()| o.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            STDOUT_CLOSED.store(true, Ordering::Relaxed);
            Ok(())
        }
        Err(e) => Err(Failure::Internal(format!("standard output: {e}"))),
    }
}

/// `println!` through [`out`].
macro_rules! say {
    ($($t:tt)*) => { out(format_args!("{}\n", format_args!($($t)*))) };
}

/// `eprintln!` that cannot panic: with standard error closed there is nobody to tell.
fn tell(text: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr().lock(), "{text}");
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Extract(a) => extract(a),
        Command::Inspect(a) => inspect(a),
        Command::Optics(a) => optics(a),
        Command::Render(a) => render(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(m)) => {
            tell(&format!("error: {m}"));
            ExitCode::from(2)
        }
        Err(Failure::Internal(m)) => {
            tell(&format!("error: {m}"));
            ExitCode::from(1)
        }
    }
}

fn parse_ior(s: &str) -> Result<[f64; 3], Failure> {
    let vals: Result<Vec<f64>, _> = s.split(',').map(|t| t.trim().parse::<f64>()).collect();
    let bad = || {
        Failure::Input(format!(
            "--ior {s}: expected one number or three (R,G,B), each above 1, e.g. 1.333 or 1.331,1.333,1.337"
        ))
    };
    let vals = vals.map_err(|_| bad())?;
    let ior = match vals.as_slice() {
        [p] => [*p; 3],
        [r, g, b] => [*r, *g, *b],
        _ => return Err(bad()),
    };
    if ior.iter().any(|p| !p.is_finite() || *p <= 1.0 || *p > 4.0) {
        return Err(bad());
    }
    Ok(ior)
}

fn check_range(name: &str, v: f64, lo: f64, hi: f64) -> Result<(), Failure> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(Failure::Input(format!(
            "{name} {v}: must be between {lo} and {hi}"
        )))
    }
}

fn extract(a: ExtractArgs) -> Result<(), Failure> {
    use rainbake::bake::{self, EnvSource, ExtractSettings};
    let mut settings = ExtractSettings::default();
    if let Some(n) = a.iterations {
        settings.solve.max_iterations = n;
    }
    if let Some(t) = a.tolerance {
        check_range("--tolerance", t, 0.0, 1.0)?;
        settings.solve.tolerance = t;
    }
    if let Some(l) = a.lambda {
        check_range("--lambda", l, 0.0, 1e6)?;
        settings.solve.lambda = l;
    }
    if let Some(m) = a.mu {
        check_range("--mu", m, 0.0, 1e6)?;
        settings.solve.mu = m;
    }
    if let Some(k) = a.sparsity {
        check_range("--sparsity", k, 0.0, 100.0)?;
        settings.solve.sparsity = k;
    }
    settings.align = !a.no_align;
    settings.solve.noise = a.noise.into();
    if let Some(n) = a.strokes {
        check_range("--strokes", n as f64, 0.0, 65_536.0)?;
        settings.strokes.count = n;
    }
    check_range("--hfov", a.hfov, 1.0, 179.0)?;
    settings.hfov_deg = a.hfov;
    if let Some(s) = &a.ior {
        settings.optics.ior = parse_ior(s)?;
    }
    if let Some(n) = a.orders {
        check_range(
            "--orders",
            n as f64,
            1.0,
            rainbake::light::MAX_ORDERS as f64,
        )?;
        settings.optics.orders = n;
    }
    if let Some(l) = a.bands {
        check_range("--bands", l as f64, 1.0, 16.0)?;
        settings.optics.bands = l;
    }
    if let Some(r) = a.table_resolution {
        check_range("--table-resolution", r as f64, 1.0, 1024.0)?;
        settings.optics.table_resolution = r;
    }
    settings.optics.window = a.window.into();

    rainbake::bake::check_settings(&settings).map_err(Failure::Input)?;

    let pack_path = a
        .output
        .clone()
        .unwrap_or_else(|| default_pack_path(&a.clip));
    // Every output is checked before any work, so a refusal costs nothing; the pack's
    // target is locked for the whole run, so a second extract to it stops here.
    use rainbake::files::{OutputKind, check_output, check_overlap};
    let pack_target =
        check_output(&pack_path, rainbake::pack::PACK_OUTPUT, a.force).map_err(input_failure)?;
    if let Some(p) = &a.report {
        check_output(p, OutputKind::File, false).map_err(input_failure)?;
    }
    if let Some(p) = &a.background {
        check_extension(p, &["png", "exr"], "--background")?;
        check_output(p, OutputKind::File, false).map_err(input_failure)?;
    }
    if let Some(p) = &a.alpha {
        check_output(p, OutputKind::Folder, false).map_err(input_failure)?;
    }
    let mut outputs = vec![("pack", pack_path.as_path())];
    outputs.extend(a.report.as_deref().map(|p| ("report", p)));
    outputs.extend(a.background.as_deref().map(|p| ("background", p)));
    outputs.extend(a.alpha.as_deref().map(|p| ("α folder", p)));
    let mut inputs = vec![("clip", a.clip.as_path())];
    inputs.extend(a.env.as_deref().map(|p| ("panorama", p)));
    check_overlap(&outputs, &inputs).map_err(input_failure)?;
    tidy(a.report.iter().chain(&a.background), a.alpha.as_deref());
    let _lock = rainbake::atomic::TargetLock::acquire(&pack_target)
        .map_err(|e| Failure::Internal(format!("{}: {e}", pack_path.display())))?;

    let bars = cli_progress::Bars::new(a.quiet);
    let options = rainbake::clip::LoadOptions {
        range: a.frames,
        encoding: match a.encoding {
            EncodingArg::Linear => rainbake::imageio::Encoding::Linear,
            EncodingArg::Encoded => rainbake::imageio::Encoding::Encoded,
        },
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let scan =
        rainbake::clip::scan(&a.clip, &options).map_err(|e| Failure::Input(e.to_string()))?;
    let budget = a
        .memory_budget
        .unwrap_or_else(rainbake::budget::default_budget);
    bake::memory_estimate(scan.paths.len(), scan.width, scan.height, &settings)
        .check(budget, "this extract")
        .map_err(Failure::Input)?;
    let clip = rainbake::clip::load_scan(scan, &options, &bars)
        .map_err(|e| Failure::Input(e.to_string()))?;
    let t_load = t0.elapsed().as_secs_f64();
    let env = match &a.env {
        Some(p) => EnvSource::Panorama(p.clone()),
        None => EnvSource::Plate,
    };
    let mut out =
        bake::extract(&clip, &settings, &env, &bars).map_err(|e| Failure::Input(e.to_string()))?;
    bars.finish();

    let t1 = std::time::Instant::now();
    // Checked before the work began; `save` checks again, in case something else took the
    // path since.
    if a.force {
        out.pack.save_over(&pack_target)
    } else {
        out.pack.save(&pack_target)
    }
    .map_err(pack_failure)?;
    if let Some(path) = &a.background {
        rainbake::imageio::write_rgb_auto(path, &out.background_linear)
            .map_err(|e| Failure::Internal(e.to_string()))?;
    }
    if let Some(dir) = &a.alpha {
        std::fs::create_dir_all(dir)
            .map_err(|e| Failure::Internal(format!("{}: cannot create: {e}", dir.display())))?;
        for (k, (alpha, src)) in out.solution.alpha.iter().zip(&clip.paths).enumerate() {
            let stem = src
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| format!("{k:05}"));
            rainbake::imageio::write_png_gray16(&dir.join(format!("alpha_{stem}.png")), alpha)
                .map_err(|e| Failure::Internal(e.to_string()))?;
        }
    }
    let t_write = t1.elapsed().as_secs_f64();
    if let Some(path) = &a.report {
        let mut v =
            serde_json::to_value(&out.report).map_err(|e| Failure::Internal(e.to_string()))?;
        v["timings_s"]["load"] = t_load.into();
        v["timings_s"]["write"] = t_write.into();
        v["pack"] = pack_path.display().to_string().into();
        let bytes = serde_json::to_vec_pretty(&v).map_err(|e| Failure::Internal(e.to_string()))?;
        rainbake::atomic::write_file(path, &bytes)
            .map_err(|e| Failure::Internal(format!("{}: cannot write: {e}", path.display())))?;
    }
    let r = &out.report;
    say!(
        "{}: {} frames {}×{}, direction {:+.2}° (confidence {:.2}), rain colour ({:.3}, {:.3}, {:.3}), {} strokes, {} iterations, {:.2} s",
        pack_path.display(),
        r.frames,
        r.width,
        r.height,
        r.direction_deg,
        r.direction_confidence,
        r.rain_color[0],
        r.rain_color[1],
        r.rain_color[2],
        r.strokes,
        r.iterations,
        t0.elapsed().as_secs_f64()
    )?;
    for n in &r.notes {
        say!("note: {n}")?;
    }
    Ok(())
}

/// Removes what killed runs left beside these file outputs and inside this output folder
/// (their temporary files; see `atomic::clean_leftovers_in`).
fn tidy<'a>(files: impl IntoIterator<Item = &'a PathBuf>, folder: Option<&std::path::Path>) {
    for f in files {
        let parent = f
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(std::path::Path::new("."));
        rainbake::atomic::clean_leftovers_in(parent);
    }
    if let Some(d) = folder {
        rainbake::atomic::clean_leftovers_in(d);
    }
}

/// A path the run may not read or write: the user's to fix (exit 2).
fn input_failure(e: impl std::fmt::Display) -> Failure {
    Failure::Input(e.to_string())
}

/// Refuses an output name whose extension promises a format rainbake would not write.
fn check_extension(path: &std::path::Path, allowed: &[&str], option: &str) -> Result<(), Failure> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext {
        Some(e) if allowed.contains(&e.as_str()) => Ok(()),
        _ => Err(Failure::Input(format!(
            "{}: {option} writes {}; give the file that extension",
            path.display(),
            allowed
                .iter()
                .map(|e| format!(".{e}"))
                .collect::<Vec<_>>()
                .join(" or ")
        ))),
    }
}

/// `shots/rain_a/` → `shots/rain_a.rainpack`.
fn default_pack_path(clip: &std::path::Path) -> PathBuf {
    let name = clip
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .filter(|n| !n.is_empty() && n != "." && n != "..")
        .unwrap_or_else(|| "rain".into());
    clip.parent()
        .unwrap_or(std::path::Path::new("."))
        .join(format!("{name}.rainpack"))
}

fn optics(a: OpticsArgs) -> Result<(), Failure> {
    check_range("--ior", a.ior, 1.000_001, 4.0)?;
    check_range(
        "--orders",
        a.orders as f64,
        1.0,
        rainbake::light::MAX_ORDERS as f64,
    )?;
    check_range("--bands", a.bands as f64, 1.0, 16.0)?;
    if let Some(path) = &a.plot {
        check_extension(path, &["png"], "--plot")?;
        rainbake::files::check_output(path, rainbake::files::OutputKind::File, false)
            .map_err(input_failure)?;
        rainbake::light::optics::check_plot_cost(a.ior, a.orders).map_err(Failure::Input)?;
    }
    let report = rainbake::light::optics::report(a.ior, a.orders, a.bands, a.window.into());
    if a.json {
        say!(
            "{}",
            serde_json::to_string_pretty(&report).map_err(|e| Failure::Internal(e.to_string()))?
        )?;
    } else {
        out(format_args!("{report}"))?;
    }
    if let Some(path) = &a.plot {
        rainbake::light::optics::plot_distribution(path, a.ior, a.orders)
            .map_err(|e| Failure::Internal(rainbake::files::strip_path(path, &e.to_string())))?;
        if !a.json {
            say!("plot: {}", path.display())?;
        }
    }
    Ok(())
}

fn render(a: RenderArgs) -> Result<(), Failure> {
    use rainbake::progress::Progress;
    use rainbake::runtime::{Device, Format, Renderer, RuntimeError, scene::Scene, write_frame};
    let rt = |e: RuntimeError| {
        if e.is_input() {
            Failure::Input(e.to_string())
        } else {
            Failure::Internal(e.to_string())
        }
    };
    let pack = Pack::load(&a.pack).map_err(pack_failure)?;
    let mut scene = Scene::load(&a.scene).map_err(|e| Failure::Input(e.to_string()))?;
    if let Some(p) = &a.plate {
        if !p.exists() {
            return Err(Failure::Input(format!(
                "{}: --plate: no such file or folder",
                p.display()
            )));
        }
        scene.plate.frames = Some(p.clone());
        scene.plate.color = None;
    }
    check_render_paths(&a, &scene)?;
    let device = if a.device == "cpu" {
        Device::Cpu
    } else {
        Device::Gpu
    };
    let (format, ext) = if a.format == "exr" {
        (Format::Exr, "exr")
    } else {
        (Format::Png, "png")
    };
    if a.plan {
        let plan = rainbake::runtime::plan(&pack, &scene).map_err(rt)?;
        out(format_args!("{plan}"))?;
        return Ok(());
    }
    let t0 = std::time::Instant::now();
    let budget = a
        .memory_budget
        .unwrap_or_else(rainbake::budget::default_budget);
    let mut renderer = Renderer::with_budget(&pack, &scene, device, budget).map_err(rt)?;
    {
        let plan = renderer.plan();
        let names: Vec<&str> = plan.passes.iter().map(|p| p.id.name()).collect();
        say!(
            "rain: {} drops ({}); passes: {}",
            plan.drops,
            plan.drops_from,
            names.join(" → ")
        )?;
        if plan.depth_use.starts_with("given but unused") {
            tell(&format!("note: depth {}", plan.depth_use));
        }
        let gain = scene.lighting.opacity_gain;
        if gain != 1.0 {
            say!("opacity_gain {gain}: every stroke's α × {gain} (the physical default is 1)")?;
        }
    }
    let (first, last) = match a.frames {
        Some(r) => (r.first, r.last),
        None => (0, renderer.frame_count().saturating_sub(1)),
    };
    // One run renders at most as many frames as a plate may hold: a still serves any
    // range, and `--frames 0-18446744073709551615` would otherwise run for ever.
    let max = rainbake::runtime::scene::MAX_PLATE_FRAMES;
    if last - first >= max {
        return Err(Failure::Input(format!(
            "--frames {first}-{last}: {} frames; one render makes at most {max} (split the range)",
            (last - first) as u128 + 1
        )));
    }
    // A still image or a colour serves any frame; a folder only its own.
    if let Some(n) = renderer.frame_limit()
        && last >= n
    {
        return Err(Failure::Input(format!(
            "--frames {first}-{last}: the plate has {n} frames (0 to {})",
            n.saturating_sub(1)
        )));
    }
    for dir in std::iter::once(&a.out).chain(&a.alpha) {
        std::fs::create_dir_all(dir)
            .map_err(|e| Failure::Internal(format!("{}: cannot create: {e}", dir.display())))?;
    }
    let bars = cli_progress::Bars::new(a.quiet);
    bars.stage("render", last - first + 1);
    let mut dumps = Vec::new();
    for index in first..=last {
        let frame = renderer.render_frame(index).map_err(rt)?;
        let path = a.out.join(format!("frame_{index:05}.{ext}"));
        write_frame(&frame, &path, format).map_err(rt)?;
        if let Some(dir) = &a.alpha {
            let p = dir.join(format!("alpha_{index:05}.png"));
            rainbake::imageio::write_png_gray16(&p, &frame.alpha)
                .map_err(|e| Failure::Internal(e.to_string()))?;
        }
        if a.dump_particles.is_some() {
            dumps.push(renderer.dump(index));
        }
        bars.advance(1);
    }
    bars.finish();
    if let Some(path) = &a.dump_particles {
        let v = serde_json::json!({ "device": renderer.device_name(), "frames": dumps });
        let bytes = serde_json::to_vec(&v).map_err(|e| Failure::Internal(e.to_string()))?;
        rainbake::atomic::write_file(path, &bytes)
            .map_err(|e| Failure::Internal(format!("{}: cannot write: {e}", path.display())))?;
    }
    say!(
        "{}: {} frames ({first}-{last}) on {} in {:.2} s",
        a.out.display(),
        last - first + 1,
        renderer.device_name(),
        t0.elapsed().as_secs_f64()
    )?;
    Ok(())
}

/// The render's outputs (the frames folder, the particle dump) may not replace anything
/// rainbake did not write, nor lie inside or around any of its inputs.
fn check_render_paths(
    a: &RenderArgs,
    scene: &rainbake::runtime::scene::Scene,
) -> Result<(), Failure> {
    use rainbake::files::{OutputKind, check_output, check_overlap};
    check_output(&a.out, OutputKind::Folder, false).map_err(input_failure)?;
    let mut outputs = vec![("frames folder", a.out.as_path())];
    if let Some(p) = &a.alpha {
        check_output(p, OutputKind::Folder, false).map_err(input_failure)?;
        outputs.push(("α folder", p.as_path()));
    }
    if let Some(p) = &a.dump_particles {
        check_output(p, OutputKind::File, false).map_err(input_failure)?;
        outputs.push(("particle dump", p.as_path()));
    }
    let env = (scene.lighting.env != "pack").then(|| PathBuf::from(&scene.lighting.env));
    let mut inputs: Vec<(&str, &std::path::Path)> =
        vec![("pack", a.pack.as_path()), ("scene", a.scene.as_path())];
    inputs.extend(scene.plate.frames.as_deref().map(|p| ("plate", p)));
    if let Some(d) = &scene.depth {
        inputs.extend(d.image.as_deref().map(|p| ("depth", p)));
        inputs.extend(d.folder.as_deref().map(|p| ("depth folder", p)));
    }
    inputs.extend(env.as_deref().map(|p| ("panorama", p)));
    if let Some(s) = &scene.effects.splatter {
        inputs.extend(s.mattes.as_deref().map(|p| ("splatter mattes", p)));
    }
    if let Some(d) = &scene.effects.darken {
        inputs.extend(d.reference.as_deref().map(|p| ("darken reference", p)));
    }
    check_overlap(&outputs, &inputs).map_err(input_failure)?;
    tidy(&a.dump_particles, Some(&a.out));
    if let Some(d) = &a.alpha {
        rainbake::atomic::clean_leftovers_in(d);
    }
    Ok(())
}

fn pack_failure(e: rainbake::pack::PackError) -> Failure {
    match e {
        rainbake::pack::PackError::Write { .. }
        | rainbake::pack::PackError::Encode(_)
        | rainbake::pack::PackError::Unreadable(_) => Failure::Internal(e.to_string()),
        other => Failure::Input(other.to_string()),
    }
}

fn inspect(a: InspectArgs) -> Result<(), Failure> {
    let pack = Pack::load(&a.pack).map_err(pack_failure)?;
    if let Some(path) = &a.contact_sheet {
        check_extension(path, &["png"], "--contact-sheet")?;
        rainbake::files::check_output(path, rainbake::files::OutputKind::File, false)
            .map_err(input_failure)?;
        rainbake::files::check_overlap(&[("contact sheet", path)], &[("pack", &a.pack)])
            .map_err(input_failure)?;
    }
    let summary = rainbake::pack::inspect::summary(&pack);
    if a.json {
        say!(
            "{}",
            serde_json::to_string_pretty(&summary).map_err(|e| Failure::Internal(e.to_string()))?
        )?;
    } else {
        out(format_args!("{summary}"))?;
    }
    if let Some(path) = a.contact_sheet {
        let img = rainbake::pack::contact::contact_sheet(&pack, 4, 16)
            .map_err(|e| Failure::Input(format!("{}: {e}", a.pack.display())))?;
        let mut bytes = Vec::new();
        img.write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| Failure::Internal(e.to_string()))?;
        rainbake::atomic::write_file(&path, &bytes)
            .map_err(|e| Failure::Internal(format!("{}: cannot write: {e}", path.display())))?;
        if !a.json {
            say!("contact sheet: {}", path.display())?;
        }
    }
    Ok(())
}
