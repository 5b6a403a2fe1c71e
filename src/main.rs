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
        Exit codes: 0 success, 1 internal or I/O failure, 2 bad input (the message names the file)."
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
    /// Render lit rain from a pack over plate frames, as a scene file describes.
    Render(RenderArgs),
}

#[derive(clap::Args)]
struct ExtractArgs {
    /// Folder of frames (PNG 8/16-bit, JPEG, TIFF, OpenEXR), in natural order (frame2 before frame10).
    clip: PathBuf,
    /// The pack directory to write (default: <CLIP name>.rainpack beside the clip).
    #[arg(short, long, value_name = "PACK")]
    output: Option<PathBuf>,
    /// Write a JSON report of the run (direction, colour, energy per step, timings).
    #[arg(long, value_name = "FILE.json")]
    report: Option<PathBuf>,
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
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct RenderArgs {
    pack: PathBuf,
    #[arg(long, value_name = "FILE.toml")]
    scene: PathBuf,
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    #[arg(long, value_name = "A-B")]
    frames: Option<String>,
    #[arg(long, value_name = "gpu|cpu", default_value = "gpu")]
    device: String,
}

/// A failure the CLI reports: bad input (exit 2) or anything else (exit 1).
enum Failure {
    Input(String),
    Internal(String),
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
            eprintln!("error: {m}");
            ExitCode::from(2)
        }
        Err(Failure::Internal(m)) => {
            eprintln!("error: {m}");
            ExitCode::from(1)
        }
    }
}

fn not_built(verb: &str, issue: u32) -> Result<(), Failure> {
    Err(Failure::Internal(format!(
        "`rainbake {verb}` is not built yet (it arrives with issue {issue}); nothing was done"
    )))
}

fn extract(_a: ExtractArgs) -> Result<(), Failure> {
    not_built("extract", 4)
}

fn optics(_a: OpticsArgs) -> Result<(), Failure> {
    not_built("optics", 3)
}

fn render(_a: RenderArgs) -> Result<(), Failure> {
    not_built("render", 5)
}

fn pack_failure(e: rainbake::pack::PackError) -> Failure {
    match e {
        rainbake::pack::PackError::Write { .. } | rainbake::pack::PackError::Encode(_) => {
            Failure::Internal(e.to_string())
        }
        other => Failure::Input(other.to_string()),
    }
}

fn inspect(a: InspectArgs) -> Result<(), Failure> {
    let pack = Pack::load(&a.pack).map_err(pack_failure)?;
    let summary = rainbake::pack::inspect::summary(&pack);
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&summary).map_err(|e| Failure::Internal(e.to_string()))?
        );
    } else {
        print!("{summary}");
    }
    if let Some(path) = a.contact_sheet {
        let img = rainbake::pack::contact::contact_sheet(&pack, 4, 16);
        let mut bytes = Vec::new();
        img.write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| Failure::Internal(e.to_string()))?;
        rainbake::atomic::write_file(&path, &bytes)
            .map_err(|e| Failure::Internal(format!("{}: cannot write: {e}", path.display())))?;
        if !a.json {
            println!("contact sheet: {}", path.display());
        }
    }
    Ok(())
}
