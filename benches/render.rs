//! The runtime's frame time: the paper's Table 3 sweep (10k to 80k visible
//! strokes at 640×480) for rainbake's stroke pass and for a bare instanced-quad pipeline
//! drawing the same quads (constant colour, no texture or table reads) in the same run;
//! table lookup against closed-form PRT (time, and how far apart their colours are); the
//! GPU memory of the PRT data and the atlas (the paper's Table 2).
//!
//! Scene effects: `effects_640x480/*`, the whole frame (plate passes, splatters, strokes,
//! readback, composite) with 40k visible strokes for rain alone, rain plus each scene
//! effect, and a scene with an empty `[effects]` table (which must cost what rain alone
//! costs: no effect, no pass).
//!
//! Issue "Rain that looks like rain": what physical photometry and depth of field cost
//! per frame at 20k, 40k and 80k strokes, against the default look (physical, pinhole):
//! the CPU's draw list (`Renderer::quads`) and the GPU stroke pass drawing it.
//!
//! `cargo bench --bench render --features bench-bare` (the feature builds the bare
//! pipeline; without it cargo skips this bench) first measures the Table-3 sweep and the bare-pipeline
//! ratio, then the looks, in interleaved rounds (robust to this VM's drifting speed) and
//! writes them, with the colour difference and the memory, to `docs/render.md`; then the
//! criterion groups. RAINBAKE_BENCH_QUICK=1: a short sweep, no doc written;
//! RAINBAKE_BENCH_RATIO=1 with it adds the interleaved ratio at 80k,
//! RAINBAKE_BENCH_LOOK=1 the looks at 20k, RAINBAKE_BENCH_RATIO_ONLY=1 stops after them,
//! RAINBAKE_BENCH_ROUNDS sets the rounds (21). Times are the GPU pass, submit to
//! completion, without readback; `frame/...` adds the readback and the host composite.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use ndarray::{Array2, Array3};
use rainbake::bake::transfer::bake_light;
use rainbake::light::OpticsSettings;
use rainbake::pack::manifest::{
    self, AtlasInfo, LightInfo, Manifest, RainInfo, Source, StrokeEntry,
};
use rainbake::pack::{Atlas, Pack};
use rainbake::runtime::scene::Scene;
use rainbake::runtime::sim::Quad;
use rainbake::runtime::{Device, Renderer};
use std::path::Path;
use std::time::Duration;

/// A pack as `extract` makes it: 64 strokes of 16×64, the default 128² table, 4 bands.
fn pack() -> Pack {
    let optics = OpticsSettings::default();
    let mut env = vec![[0.0f32; 3]; 16];
    env[0] = [1.6, 1.7, 1.9];
    env[2] = [0.2, 0.15, 0.1];
    env[3] = [0.3, 0.2, 0.1];
    env[6] = [-0.1, -0.1, -0.05];
    let light = bake_light(&optics, env);
    let mattes: Vec<Array2<f32>> = (0..64)
        .map(|k| {
            let sigma = 1.0 + 0.1 * (k % 8) as f32;
            Array2::from_shape_fn((64, 16), |(y, x)| {
                let across = (-(x as f32 - 7.5).powi(2) / (2.0 * sigma * sigma)).exp();
                let t = (y as f32 + 0.5 - 32.0).abs() / 24.0;
                0.7 * across * (1.0 - t * t).max(0.0)
            })
        })
        .collect();
    let atlas = Atlas::from_mattes(&mattes, 16, 64, 8);
    let strokes = (0..64)
        .map(|i| StrokeEntry {
            cell: atlas.cell_rect(i),
            source_frame: 0,
            source_position: [0.0, 0.0],
            source_length_px: 48.0,
            source_width_px: 2.0 * (1.0 + 0.1 * (i % 8) as f32),
            cell_length_px: 48.0,
            cell_width_px: 2.0 * (1.0 + 0.1 * (i % 8) as f32),
            peak_alpha: 0.7,
            score: 1.0,
        })
        .collect();
    Pack {
        manifest: Manifest {
            format: manifest::PACK_FORMAT.into(),
            format_version: manifest::PACK_FORMAT_VERSION,
            rainbake_version: "bench".into(),
            source: Source {
                digest: String::new(),
                frames: vec![],
                width: 640,
                height: 480,
                video: None,
            },
            settings: serde_json::json!({}),
            rain: RainInfo {
                direction_deg: 0.0,
                direction_confidence: 1.0,
                color: [0.8; 3],
            },
            atlas: AtlasInfo {
                file: "atlas.png".into(),
                cell_width: 16,
                cell_height: 64,
                columns: 8,
                rows: 8,
            },
            light: LightInfo {
                file: "light.bin".into(),
                bytes: 0,
                bands: 4,
                table_resolution: 128,
                orders: 9,
                ior: optics.ior,
            },
            strokes,
        },
        atlas,
        light,
    }
}

fn scene(prt: &str, count: u64) -> Scene {
    scene_fx(prt, count, "")
}

/// [`scene`] with extra TOML (effects, depth).
fn scene_fx(prt: &str, count: u64, extra: &str) -> Scene {
    scene_with(prt, count, "", "", extra)
}

/// [`scene`] with extra keys in `[camera]` (a lens) and `[lighting]` (the opacity rule),
/// and extra tables after the rest.
fn scene_with(prt: &str, count: u64, camera: &str, lighting: &str, extra: &str) -> Scene {
    Scene::parse(
        &format!(
            r#"
[camera]
width = 640
height = 480
hfov_deg = 40
exposure_s = 0.016
{camera}
[rain]
count = {count}
near = 1.0
far = 15.0
seed = 9
[lighting]
prt = "{prt}"
{lighting}
[plate]
color = [0.3, 0.32, 0.35]
{extra}
"#
        ),
        Path::new("bench.toml"),
    )
    .unwrap()
}

/// Frame time with each effect at 640×480 and 40k visible strokes.
fn bench_effects(c: &mut Criterion) {
    let quick = std::env::var_os("RAINBAKE_BENCH_QUICK").is_some();
    let pack = pack();
    let dir = tempfile::tempdir().unwrap();
    // A level camera over a ground 1.6 m below; 40 m above the horizon (16-bit mm PNG).
    let k = scene("table", 1).intrinsics();
    let depth = Array2::from_shape_fn((480, 640), |(y, _)| {
        let dy = y as f64 + 0.5 - k.cy;
        let d = if dy > 0.0 { 1.6 * k.fy / dy } else { 40.0 };
        d.min(40.0) as f32
    });
    let depth_png = dir.path().join("depth.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(640, 480, |x, y| {
        image::Luma([(depth[[y as usize, x as usize]] * 1000.0).round() as u16])
    })
    .save(&depth_png)
    .unwrap();
    let depth_toml = format!(
        "[depth]\nimage = \"{}\"\nscale = 0.001\n",
        depth_png.display()
    );
    let plate = Array3::from_elem((480, 640, 3), 0.3f32);
    let cases: Vec<(&str, String)> = vec![
        ("rain_alone", String::new()),
        ("empty_effects_table", "[effects]\n".into()),
        (
            "darken",
            "[effects.darken]\namount = 0.4\nfactor = 0.85\n".into(),
        ),
        ("blur_sigma2", "[effects.blur]\nsigma = 2.0\n".into()),
        (
            "fog",
            format!("{depth_toml}[effects.fog]\ndensity = 0.08\n"),
        ),
        ("depth_clip", format!("{depth_toml}[effects.depth_clip]\n")),
        (
            "wind",
            "[effects.wind]\nvelocity = [3.0, 0.0, 1.0]\ngust = 0.3\n".into(),
        ),
        (
            "splatter",
            "[effects.splatter]\nheight = 1.6\ndensity = 0.5\nsize_m = 0.08\n".into(),
        ),
    ];
    let mut g = c.benchmark_group("effects_640x480");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(if quick { 1 } else { 3 }));
    for (name, extra) in &cases {
        let s = scene_fx("table", 200_000, extra);
        let mut r = match Renderer::new(&pack, &s, Device::Gpu) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("effects bench needs a GPU adapter: {e}");
                return;
            }
        };
        let quads = visible_quads(&r, 40_000);
        let splatters = r.splatter_quads(0);
        let d = s.depth.as_ref().map(|_| depth.clone());
        eprintln!(
            "{name}: passes {:?}, {} strokes, {} splatters",
            r.plan().ids(),
            quads.len(),
            splatters.len()
        );
        g.bench_function(*name, |b| {
            b.iter(|| {
                r.render_layers(&splatters, &quads, &plate, d.as_ref())
                    .unwrap()
            })
        });
    }
    g.finish();
}

/// Exactly `n` visible quads (the lowest particle ids that survive culling), far to near.
fn visible_quads(r: &Renderer, n: usize) -> Vec<Quad> {
    let (quads, ids) = r.quads(0);
    assert!(quads.len() >= n, "only {} visible", quads.len());
    let mut sorted = ids.clone();
    sorted.sort_unstable();
    let cut = sorted[n - 1];
    quads
        .into_iter()
        .zip(ids)
        .filter(|(_, id)| *id <= cut)
        .map(|(q, _)| q)
        .collect()
}

/// The looks of issue "Rain that looks like rain": (name, `[lighting]` keys, `[camera]`
/// keys). The first is the default, physical photometry through a pinhole, which every
/// ratio is against; the lens is data/scene.toml's example (f/2.8 focused at 3 m, 36 mm
/// sensor), whose circle of confusion at this camera is about 4 px at 15 m and 10 px at
/// 1 m: most strokes become several times wider.
const LOOKS: [(&str, &str, &str); 4] = [
    ("physical, pinhole (default)", "opacity = \"physical\"", ""),
    ("matte, pinhole", "opacity = \"matte\"", ""),
    (
        "physical, f/2.8 at 3 m",
        "opacity = \"physical\"",
        "f_number = 2.8\nfocus_m = 3.0",
    ),
    (
        "matte, f/2.8 at 3 m",
        "opacity = \"matte\"",
        "f_number = 2.8\nfocus_m = 3.0",
    ),
];

fn ms_since(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// What the look costs per frame, at `counts` visible strokes: the CPU's draw list
/// (`Renderer::quads`: every particle generated, projected with the look's opacity rule
/// and lens, culled and sorted) and the GPU stroke pass drawing it (as Table 3 times it),
/// for each of [`LOOKS`] in `rounds` interleaved rounds. Returns the Markdown rows and
/// the medians over the counts of the per-count median ratios, per look (CPU, GPU).
fn look_costs(
    pack: &Pack,
    table: &mut Renderer,
    counts: &[usize],
    rounds: usize,
) -> (String, Vec<(f64, f64)>) {
    // A particle is a pure function of (seed, id), so a scene of `count` drops holds the
    // first `count` of the 400k scene's: the smallest count whose default look has n
    // visible strokes draws exactly Table 3's n strokes. The other looks draw the same
    // drops, give or take a few at the image's edges (a wider stroke reaches in sooner).
    let (_, ids) = table.quads(0);
    let mut sorted = ids;
    sorted.sort_unstable();
    let mut rows = String::new();
    let mut per_count: Vec<Vec<(f64, f64)>> = vec![vec![]; LOOKS.len()];
    for &n in counts {
        let count = sorted[n - 1] + 1;
        // The CPU twin's renderers: `quads` is the same code whatever the device, and
        // these allocate nothing on the GPU.
        let looks: Vec<Renderer> = LOOKS
            .iter()
            .map(|(_, lighting, camera)| {
                let s = scene_with("table", count, camera, lighting, "");
                Renderer::new(pack, &s, Device::Cpu).unwrap()
            })
            .collect();
        let gpu = table.gpu().unwrap();
        // Pixels per stroke: the drawn rectangle (length × the matte's support across),
        // what the stroke pass fills; one warm-up draw of each look.
        let shape: Vec<(usize, f64)> = looks
            .iter()
            .map(|r| {
                let (q, _) = r.quads(0);
                gpu.draw(&q).unwrap();
                let px: f64 = q
                    .iter()
                    .map(|q| 2.0 * q.half[0] as f64 * (q.across[1] - q.across[0]) as f64)
                    .sum();
                (q.len(), px / q.len().max(1) as f64)
            })
            .collect();
        let v = LOOKS.len();
        let (mut cpu, mut gpu_ms) = (vec![vec![]; v], vec![vec![]; v]);
        for i in 0..rounds {
            // Each look's draw list, then its stroke pass, in rotating order.
            for k in 0..v {
                let j = (i + k) % v;
                let t = std::time::Instant::now();
                let (q, _) = looks[j].quads(0);
                cpu[j].push(ms_since(t));
                let t = std::time::Instant::now();
                gpu.draw(&q).unwrap();
                gpu_ms[j].push(ms_since(t));
            }
        }
        for j in 0..v {
            // Ratios within each round, against the default's time in the same round.
            let mut rc: Vec<f64> = (0..rounds).map(|i| cpu[j][i] / cpu[0][i]).collect();
            let mut rg: Vec<f64> = (0..rounds).map(|i| gpu_ms[j][i] / gpu_ms[0][i]).collect();
            let ratio = |r: &mut Vec<f64>| {
                if j == 0 {
                    "1".to_string()
                } else {
                    format!(
                        "**{:.2}** ({:.2}–{:.2})",
                        median(r),
                        quantile(r, 0.25),
                        quantile(r, 0.75)
                    )
                }
            };
            let line = format!(
                "| {}k | {} | {} | {:.1} | {:.1} | {} | {:.1} | {} |",
                n / 1000,
                LOOKS[j].0,
                shape[j].0,
                shape[j].1,
                // Copies: cpu[0] and gpu_ms[0] must keep their round order for the next
                // look's ratios.
                median(&mut cpu[j].clone()),
                ratio(&mut rc),
                median(&mut gpu_ms[j].clone()),
                ratio(&mut rg),
            );
            per_count[j].push((median(&mut rc), median(&mut rg)));
            eprintln!("{line}");
            rows.push_str(&line);
            rows.push('\n');
        }
    }
    let summary = per_count
        .into_iter()
        .map(|r| {
            let (mut c, mut g): (Vec<f64>, Vec<f64>) = r.into_iter().unzip();
            (median(&mut c), median(&mut g))
        })
        .collect();
    (rows, summary)
}

/// The 1-minute load average, as /proc/loadavg gives it ("?" elsewhere).
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "?".into())
}

/// The CPU model and core count, as /proc/cpuinfo gives them.
fn machine() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = info
        .lines()
        .find_map(|l| {
            l.strip_prefix("model name")
                .map(|m| m.trim_start_matches([' ', '\t', ':']))
        })
        .unwrap_or("unknown CPU");
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{model}, {cores} cores")
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let x = q * (v.len() - 1) as f64;
    let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (x - lo as f64)
}

fn median(v: &mut [f64]) -> f64 {
    quantile(v, 0.5)
}

fn bench(c: &mut Criterion) {
    let quick = std::env::var_os("RAINBAKE_BENCH_QUICK").is_some();
    let pack = pack();
    let plate = Array3::from_elem((480, 640, 3), 0.3f32);
    // Enough particles that 80k of them are on screen (about a third of the box is).
    let mut table = match Renderer::new(&pack, &scene("table", 400_000), Device::Gpu) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("render bench needs a GPU adapter: {e}");
            return;
        }
    };
    let mut closed = Renderer::new(&pack, &scene("closed_form", 400_000), Device::Gpu).unwrap();
    let device = table.device_name();
    eprintln!("device: {device}");
    let mem_t = table.gpu().unwrap().memory();
    let mem_c = closed.gpu().unwrap().memory();
    let pack_table = pack.light.table.data.len() * 4;
    let memory = format!(
        "| Data | Bytes |\n|---|---|\n\
         | transfer table in the pack (6 faces × 128² × 16 f32) | {pack_table} |\n\
         | colour cube on the GPU (6 × 130² × RGBA f32: the table × the environment, one-texel border per face) | {} |\n\
         | the same, closed-form PRT (no cube; a 16-byte placeholder) | {} |\n\
         | colour weights (closed form, 16 × RGBA f32) | {} |\n\
         | atlas (64 strokes of 16×64, 4 B per texel: each texel its 2×2 neighbourhood) | {} |\n\
         | rain layer (640×480 Rgba16Float) | {} |\n",
        mem_t.table_bytes,
        mem_c.table_bytes,
        mem_t.weights_bytes,
        mem_t.atlas_bytes,
        mem_t.target_bytes
    );
    eprintln!("{memory}");

    let all = visible_quads(&table, 80_000);
    // Table against closed form: per-drop colour and the rendered frame.
    let colour_line = {
        let ct = table.colors(&all);
        let cc = closed.colors(&all);
        let (mut max, mut sum, mut mean_c) = (0.0f64, 0.0f64, 0.0f64);
        for (a, b) in ct.iter().zip(&cc) {
            for j in 0..3 {
                let d = (a[j] - b[j]).abs() as f64;
                max = max.max(d);
                sum += d;
                mean_c += b[j] as f64;
            }
        }
        let n = (ct.len() * 3) as f64;
        let ft = table.render_quads(&all, &plate, None).unwrap();
        let fc = closed.render_quads(&all, &plate, None).unwrap();
        let mse: f64 = ft
            .rgb
            .iter()
            .zip(fc.rgb.iter())
            .map(|(a, b)| ((a - b) as f64).powi(2))
            .sum::<f64>()
            / ft.rgb.len() as f64;
        format!(
            "Table against closed form over {} drops: |ΔC| mean {:.2e}, max {:.2e} (mean C \
             {:.3}); the composited frames agree to {:.1} dB PSNR.",
            ct.len(),
            sum / n,
            max,
            mean_c / n,
            10.0 * (1.0 / mse.max(1e-30)).log10()
        )
    };
    eprintln!("{colour_line}");

    // The Table-3 sweep and the bare-pipeline ratio, measured in interleaved rounds: this
    // VM's speed drifts by 10–20% within a minute, so criterion groups run one after the
    // other can disagree on a ratio by more than the effect being measured. Each round
    // draws the same quads with the three pipelines back to back (in a rotating order);
    // the medians of the per-round ratios are the figures. Without RAINBAKE_BENCH_QUICK
    // this writes docs/render.md.
    let sweep = std::env::var_os("RAINBAKE_BENCH_RATIO").is_some() || !quick;
    let look = std::env::var_os("RAINBAKE_BENCH_LOOK").is_some() || !quick;
    if sweep || look {
        let rounds: usize = std::env::var("RAINBAKE_BENCH_ROUNDS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(21usize)
            .max(1);
        let counts: Vec<usize> = if !sweep {
            vec![]
        } else if quick {
            vec![80_000]
        } else {
            (1..=8).map(|k| k * 10_000).collect()
        };
        let load_before = load_average();
        let mut rows = String::new();
        let mut ratios = vec![];
        for &n in &counts {
            let quads = visible_quads(&table, n);
            table.render_quads(&quads, &plate, None).unwrap();
            closed.render_quads(&quads, &plate, None).unwrap();
            let time = |r: &mut Renderer, bare: bool| {
                let gpu = r.gpu().unwrap();
                let t = std::time::Instant::now();
                if bare {
                    gpu.draw_bare(&quads).unwrap();
                } else {
                    gpu.draw(&quads).unwrap();
                }
                t.elapsed().as_secs_f64() * 1e3
            };
            let (mut tt, mut tc, mut tb, mut rt, mut rc) = (vec![], vec![], vec![], vec![], vec![]);
            for i in 0..rounds {
                let mut m = [0.0f64; 3];
                for k in 0..3 {
                    let which = (i + k) % 3;
                    m[which] = match which {
                        0 => time(&mut table, false),
                        1 => time(&mut closed, false),
                        _ => time(&mut table, true),
                    };
                }
                tt.push(m[0]);
                tc.push(m[1]);
                tb.push(m[2]);
                rt.push(m[0] / m[2]);
                rc.push(m[1] / m[2]);
            }
            let ratio = median(&mut rt.clone());
            ratios.push(ratio);
            let line = format!(
                "| {}k | {:.1} | {:.1} | {:.1} | **{:.2}** ({:.2}–{:.2}) | {:.2} |",
                n / 1000,
                median(&mut tt),
                median(&mut tc),
                median(&mut tb),
                ratio,
                quantile(&mut rt.clone(), 0.25),
                quantile(&mut rt, 0.75),
                median(&mut rc),
            );
            eprintln!("{line}");
            rows.push_str(&line);
            rows.push('\n');
        }
        // The cost of the look (physical photometry, depth of field), in rounds of its own
        // after the sweep; three counts keep the whole bench within about ten minutes here.
        let look_counts: Vec<usize> = if !look {
            vec![]
        } else if quick {
            vec![20_000]
        } else {
            vec![20_000, 40_000, 80_000]
        };
        let (look_rows, look_summary) = look_costs(&pack, &mut table, &look_counts, rounds);
        let load_after = load_average();
        if !quick {
            let doc = format!(
                "# The runtime's frame time (generated)\n\n\
                 Written by `cargo bench --bench render --features bench-bare` (benches/render.rs); do not edit.\n\n\
                 - **Device:** {device}\n\
                 - **Machine:** {}; load average {load_before} before, {load_after} after\n\
                 - **What is timed:** one frame's stroke pass at 640×480 — upload of the \
                 quads, the colour pass, the instanced stroke pass, submit to completion; no \
                 readback. The quads are the lowest-id visible particles of one scene \
                 (64 strokes of 16×64, the default 128² table, 4 bands).\n\
                 - **Bare pipeline:** the same quads through `shaders/bare.wgsl`'s `vs_bare`/`fs_bare` (the `bench-bare` feature): \
                 the same vertex expansion and the same exact in-quad test, so the same \
                 pixels, but a constant colour, no colour pass and no texture or table read.\n\
                 - **How:** {rounds} interleaved rounds per count (table, closed form, bare, \
                 in rotating order); medians of the times and of the per-round ratios, \
                 quartiles of the table ratio in brackets. On the 2-core development VM the \
                 absolute times drift by up to a third between runs minutes apart; the \
                 ratios, measured within each round, hold.\n\n\
                 ## Stroke pass against stroke count (the paper's Table 3)\n\n\
                 | Visible strokes | Table PRT (ms) | Closed-form PRT (ms) | Bare quads (ms) | \
                 Table / bare | Closed form / bare |\n|---|---|---|---|---|---|\n{rows}\n\
                 Median of the table / bare ratios over the sweep: **{:.2}** (target ≤ 1.4, \
                 issue \"Rain that looks like rain\").\n\n\
                 ## What the look costs: physical photometry and depth of field\n\n\
                 The same frames in each look: `[lighting] opacity = \"physical\"` (the \
                 default: each stroke's ∫α is its drop's projected area) or `\"matte\"` (the \
                 paper's rule; besides α it differs only in its narrowest stroke, 1 px wide \
                 rather than 1.5 px), through a pinhole (the default) or a thin lens \
                 (`[camera] f_number = 2.8`, `focus_m = 3.0`, 36 mm sensor: each stroke \
                 widened and lengthened by its circle of confusion, about 4 px at 15 m and \
                 10 px at 1 m here). Each count is the default look's visible strokes, the \
                 drops of Table 3's row; the other looks draw the same drops, give or take \
                 a few percent at the image's edges (*Strokes drawn*: a wider stroke \
                 reaches into the image sooner).\n\n\
                 - **Draw list (CPU):** `Renderer::quads` for one frame — every particle of \
                 the scene generated, projected with the look's opacity rule and lens (the \
                 α of strokes under 4 px wide set from their sampled coverage), culled and \
                 sorted far to near — on the machine's cores.\n\
                 - **Stroke pass (GPU):** that list drawn as Table 3 times it (upload, \
                 colour pass, stroke pass, submit to completion).\n\
                 - **Px / stroke:** the mean drawn rectangle, what the stroke pass fills.\n\
                 - **How:** {rounds} interleaved rounds per count (the four looks in rotating \
                 order, each its list then its pass); medians of the times and of the \
                 per-round ratios against the default in the same round, quartiles in \
                 brackets.\n\n\
                 | Visible strokes (default look) | Look | Strokes drawn | Px / stroke | \
                 Draw list, CPU (ms) | CPU / default | Stroke pass, GPU (ms) | GPU / default |\n\
                 |---|---|---|---|---|---|---|---|\n{look_rows}\n\
                 Medians over the counts of the ratios to the default: matte / physical \
                 **{:.2}** on the CPU, **{:.2}** on the GPU; depth of field / pinhole \
                 **{:.2}** on the CPU, **{:.2}** on the GPU; matte with depth of field \
                 {:.2} and {:.2}.\n\n\
                 ## Table lookup against closed-form PRT\n\n{colour_line}\n\n\
                 ## GPU memory of the PRT data (the paper's Table 2)\n\n{memory}",
                machine(),
                median(&mut ratios),
                look_summary[1].0,
                look_summary[1].1,
                look_summary[2].0,
                look_summary[2].1,
                look_summary[3].0,
                look_summary[3].1,
            );
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/render.md");
            std::fs::write(&path, doc).unwrap();
            eprintln!("wrote {}", path.display());
        }
        if std::env::var_os("RAINBAKE_BENCH_RATIO_ONLY").is_some() {
            return;
        }
    }

    let mut g = c.benchmark_group("stroke_pass_640x480");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(if quick { 1 } else { 3 }));
    let counts: Vec<usize> = if quick {
        vec![10_000, 80_000]
    } else {
        (1..=8).map(|k| k * 10_000).collect()
    };
    for &n in &counts {
        let quads = visible_quads(&table, n);
        table.render_quads(&quads, &plate, None).unwrap();
        let gpu = table.gpu().unwrap();
        g.bench_with_input(BenchmarkId::new("rain_table", n), &quads, |b, q| {
            b.iter(|| gpu.draw(q).unwrap())
        });
        g.bench_with_input(BenchmarkId::new("bare_quads", n), &quads, |b, q| {
            b.iter(|| gpu.draw_bare(q).unwrap())
        });
        if n == 40_000 || (quick && n == 80_000) {
            closed.render_quads(&quads, &plate, None).unwrap();
            let gc = closed.gpu().unwrap();
            g.bench_with_input(BenchmarkId::new("rain_closed_form", n), &quads, |b, q| {
                b.iter(|| gc.draw(q).unwrap())
            });
            g.bench_with_input(
                BenchmarkId::new("frame_with_readback", n),
                &quads,
                |b, q| b.iter(|| table.render_quads(q, &plate, None).unwrap()),
            );
        }
    }
    g.finish();
}

criterion_group!(benches, bench, bench_effects);
criterion_main!(benches);
