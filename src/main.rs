//! The `rainbake` command line: parse the arguments into a job of `rainbake::commands`, run
//! it, print what it returns, and map its failure to an exit code (2: bad input; 1: any
//! other). No algorithm and no bound lives here.

mod cli;

use clap::Parser;
use cli::args::{
    Cli, Command, EncodingArg, ExtractArgs, InspectArgs, MergeArgs, OpticsArgs, RenderArgs,
};
use cli::output::{json, out, tell};
use cli::progress::Bars;
use rainbake::commands::{self, Failure};
use std::process::ExitCode;

fn main() -> ExitCode {
    keep_heap();
    cli::interrupt::install();
    let result = match Cli::parse().command {
        Command::Extract(a) => extract(a),
        Command::Inspect(a) => inspect(a),
        Command::Optics(a) => optics(a),
        Command::Render(a) => render(a),
        Command::Merge(a) => merge(a),
    };
    if rainbake::atomic::abandoned() {
        // A signal is ending the run (cli::interrupt); what the command returned after it is
        // only the removal of its unfinished work showing. The handler's exit is the one.
        loop {
            std::thread::park();
        }
    }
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
    // Every default is the library's (the grammar takes them from it).
    let solve = &mut s.solve;
    solve.max_iterations = a.iterations;
    solve.tolerance = a.tolerance;
    solve.lambda = a.lambda;
    solve.mu = a.mu;
    if let Some(kappa) = a.sparsity {
        solve.sparsity = kappa;
        solve.sparsity_adapts = false;
    }
    solve.noise = a.noise.into();
    solve.alpha_solver = a.alpha_solver;
    solve.color_fit = a.color_fit;
    solve.motion = !a.no_motion;
    s.align = !a.no_align;
    s.strokes.count = a.strokes;
    s.hfov_deg = a.hfov;
    s.optics.ior = a.ior.0;
    s.optics.orders = a.orders;
    s.optics.bands = a.bands;
    s.optics.table_resolution = a.table_resolution;
    s.optics.window = a.zonal_window.into();
    job.output = a.output;
    job.force = a.force;
    job.memory_budget = a.memory_budget;
    // `--report -`: the report is the standard output, and the summary goes to standard
    // error, so that a pipe (`| jq .direction_deg`) reads JSON only.
    let report_to_stdout = a.report.as_deref() == Some(std::path::Path::new("-"));
    job.report = a.report.filter(|_| !report_to_stdout);
    job.background = a.background;
    job.alpha = a.alpha;
    job.derained = a.derained;
    job.motion_mask = a.motion_mask;
    job.env = a.env;
    if let Some(span) = &a.frames {
        let resolved = rainbake::clip::resolve_span(&job.clip, span)
            .map_err(|e| Failure::Input(e.to_string()))?;
        if let Some(n) = &resolved.note {
            tell(&format!("note: {n}"));
        }
        job.load.range = Some(resolved.range);
    }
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
    let summary = format!(
        "{}: {} {}×{}, rain {:+.2}° from vertical (confidence {:.2} of 1; under 0.2 it is not trusted), rain colour ({:.3}, {:.3}, {:.3}), {} strokes, {} iterations, {:.2} s",
        done.pack_path.display(),
        rainbake::clip::frames_count(r.frames as u64),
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
    );
    if report_to_stdout {
        let bytes = commands::extract::report_json(r)?;
        out(format_args!("{}", String::from_utf8_lossy(&bytes)))?;
        if !a.quiet {
            tell(&summary);
        }
        for n in &r.notes {
            tell(&format!("note: {n}"));
        }
        return Ok(());
    }
    if !a.quiet {
        say!("{summary}")?;
    }
    for n in &r.notes {
        if a.quiet {
            tell(&format!("note: {n}"));
        } else {
            say!("note: {n}")?;
        }
    }
    Ok(())
}

fn merge(a: MergeArgs) -> Result<(), Failure> {
    let job = commands::merge::MergeJob {
        packs: a.packs,
        output: a.output,
        settings: rainbake::pack::merge::MergeSettings {
            strokes: a.strokes,
            min_spacing_px: a.min_spacing,
        },
        force: a.force,
        memory_budget: a.memory_budget,
    };
    let done = commands::merge::run(&job)?;
    for n in &done.notes {
        tell(&format!("note: {n}"));
    }
    let kept: Vec<String> = job
        .packs
        .iter()
        .zip(&done.kept)
        .map(|(p, k)| format!("{k} from {}", p.display()))
        .collect();
    say!(
        "{}: {} strokes ({}; {} duplicates dropped) in {:.2} s",
        done.output.display(),
        done.strokes,
        kept.join(", "),
        done.duplicates,
        done.seconds
    )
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
    if a.device == "gpu" {
        // SAFETY: the arguments are parsed and nothing has started another thread yet.
        unsafe { rainbake::runtime::gpu::provide_runtime_dir() };
    }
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
    job.force = a.force;
    job.preview = a.preview;
    job.memory_budget = a.memory_budget;
    if a.plan {
        return out(format_args!("{}", commands::render::plan(&job)?));
    }
    let prepared = commands::render::prepare(&job)?;
    for line in prepared.log.iter().filter(|_| !a.quiet) {
        say!("{line}")?;
    }
    for note in &prepared.notes {
        tell(&format!("note: {note}"));
    }
    let bars = Bars::new(a.quiet);
    let done = prepared.render(&bars);
    bars.finish();
    let done = done?;
    if a.quiet {
        return Ok(());
    }
    say!(
        "{}: {} ({}-{}) on {} in {:.2} s",
        job.out.display(),
        rainbake::clip::frames_count(done.frames),
        done.first,
        done.last,
        done.device,
        done.seconds
    )?;
    Ok(())
}

/// The solve allocates and frees frame-sized buffers at every step; glibc's defaults give
/// those of more than a few MB back to the kernel on free (mmap, trimming, and the worker
/// threads' own arenas, whose heaps of at most 64 MiB hold few such buffers), and every
/// reuse then faults its pages in again (a tenth of an extract's time was page faults).
/// One arena, buffers up to 64 MiB from its heap, and the heap's top kept (returned to the
/// kernel only beyond 2 GiB free): a freed buffer is reused as it is. A lower trim threshold
/// (256 MiB) was crossed at 1920×1080 whenever the S-step freed its CG vectors together, and
/// every S-step faulted them in again. Peak memory is what the heap held at its largest
/// either way (docs/performance.md has the page faults and times this changes).
fn keep_heap() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters; called before any thread starts.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 1);
        libc::mallopt(libc::M_MMAP_THRESHOLD, 64 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}
