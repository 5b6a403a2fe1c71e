//! The `rainbake` command line: parse the arguments into a job of `rainbake::commands`, run
//! it, print what it returns, and map its failure to an exit code (2: bad input; 1: any
//! other). No algorithm and no bound lives here.

mod cli;

use clap::Parser;
use cli::args::{Cli, Command, EncodingArg, ExtractArgs, InspectArgs, OpticsArgs, RenderArgs};
use cli::output::{json, out, tell};
use cli::progress::Bars;
use rainbake::commands::{self, Failure};
use std::process::ExitCode;

fn main() -> ExitCode {
    let result = match Cli::parse().command {
        Command::Extract(a) => extract(a),
        Command::Inspect(a) => inspect(a),
        Command::Optics(a) => optics(a),
        Command::Render(a) => render(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            tell(&format!("error: {f}"));
            ExitCode::from(f.exit_code())
        }
    }
}

fn extract(a: ExtractArgs) -> Result<(), Failure> {
    use commands::extract::{ExtractJob, run};
    let mut job = ExtractJob::new(a.clip);
    let s = &mut job.settings;
    // Each option replaces its default only when given: the defaults are the library's.
    let solve = &mut s.solve;
    set(&mut solve.max_iterations, a.iterations);
    set(&mut solve.tolerance, a.tolerance);
    set(&mut solve.lambda, a.lambda);
    set(&mut solve.mu, a.mu);
    solve.sparsity = a.sparsity;
    solve.noise = a.noise.into();
    solve.alpha_solver = a.alpha_solver;
    s.align = !a.no_align;
    set(&mut s.strokes.count, a.strokes);
    s.hfov_deg = a.hfov;
    set(&mut s.optics.ior, a.ior);
    set(&mut s.optics.orders, a.orders);
    set(&mut s.optics.bands, a.bands);
    set(&mut s.optics.table_resolution, a.table_resolution);
    s.optics.window = a.zonal_window.into();
    job.output = a.output;
    job.force = a.force;
    job.memory_budget = a.memory_budget;
    job.report = a.report;
    job.background = a.background;
    job.alpha = a.alpha;
    job.env = a.env;
    job.load.range = a.frames;
    job.window = a.window;
    job.tiles.size = a.tile;
    job.tiles.overlap = a.tile_overlap;
    job.tiles.temp_dir = a.temp_dir;
    job.load.encoding = match a.encoding {
        EncodingArg::Linear => rainbake::imageio::Encoding::Linear,
        EncodingArg::Encoded => rainbake::imageio::Encoding::Encoded,
    };

    let bars = Bars::new(a.quiet);
    let done = run(&job, &bars);
    bars.finish();
    let done = done?;
    let r = &done.report;
    say!(
        "{}: {} frames {}×{}, direction {:+.2}° (confidence {:.2}), rain colour ({:.3}, {:.3}, {:.3}), {} strokes, {} iterations, {:.2} s",
        done.pack_path.display(),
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
        done.seconds
    )?;
    for n in &r.notes {
        say!("note: {n}")?;
    }
    Ok(())
}

/// Replaces `slot` with the option's value when the option was given.
fn set<T>(slot: &mut T, given: Option<T>) {
    if let Some(v) = given {
        *slot = v;
    }
}

fn optics(a: OpticsArgs) -> Result<(), Failure> {
    let job = commands::optics::OpticsJob {
        ior: a.ior,
        orders: a.orders,
        bands: a.bands,
        window: a.window.into(),
        plot: a.plot,
    };
    let report = commands::optics::run(&job)?;
    if a.json {
        json(&report)?;
    } else {
        out(format_args!("{report}"))?;
        if let Some(path) = &job.plot {
            say!("plot: {}", path.display())?;
        }
    }
    Ok(())
}

fn inspect(a: InspectArgs) -> Result<(), Failure> {
    let job = commands::inspect::InspectJob {
        pack: a.pack,
        contact_sheet: a.contact_sheet,
    };
    let summary = commands::inspect::run(&job)?;
    if a.json {
        json(&summary)?;
    } else {
        out(format_args!("{summary}"))?;
        if let Some(path) = &job.contact_sheet {
            say!("contact sheet: {}", path.display())?;
        }
    }
    Ok(())
}

fn render(a: RenderArgs) -> Result<(), Failure> {
    use rainbake::runtime::{Device, Format};
    let mut job = commands::render::RenderJob::new(a.pack, a.scene, a.out);
    job.frames = a.frames;
    job.device = if a.device == "cpu" {
        Device::Cpu
    } else {
        Device::Gpu
    };
    job.format = if a.format == "exr" {
        Format::Exr
    } else {
        Format::Png
    };
    job.plate = a.plate;
    job.alpha = a.alpha;
    job.dump_particles = a.dump_particles;
    job.preview = a.preview;
    job.memory_budget = a.memory_budget;
    if a.plan {
        return out(format_args!("{}", commands::render::plan(&job)?));
    }
    let prepared = commands::render::prepare(&job)?;
    for line in &prepared.log {
        say!("{line}")?;
    }
    for note in &prepared.notes {
        tell(&format!("note: {note}"));
    }
    let bars = Bars::new(a.quiet);
    let done = prepared.render(&bars);
    bars.finish();
    let done = done?;
    say!(
        "{}: {} frames ({}-{}) on {} in {:.2} s",
        job.out.display(),
        done.frames,
        done.first,
        done.last,
        done.device,
        done.seconds
    )?;
    Ok(())
}
