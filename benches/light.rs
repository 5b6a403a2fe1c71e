//! Light-module benchmarks (docs/math.md §3–§4): the default transfer-table bake, zonal
//! coefficients for the paper's 9 orders, and SH projection of a 2048×1024 panorama.

use criterion::{Criterion, criterion_group, criterion_main};
use rainbake::bake::transfer::bake_table;
use rainbake::light::envmap::project_equirect;
use rainbake::light::optics::zonal_coefficients;
use rainbake::light::{WATER_IOR, ZonalWindow};
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let z = zonal_coefficients(WATER_IOR, 9, 4, ZonalWindow::None);
    c.bench_function("bake_table 6x128x128x16", |b| {
        b.iter(|| bake_table(black_box(&z), 128, 4))
    });
    c.bench_function("zonal_coefficients 9 orders 4 bands", |b| {
        b.iter(|| zonal_coefficients(black_box(WATER_IOR), 9, 4, ZonalWindow::None))
    });
    let pano = ndarray::Array3::<f32>::from_shape_fn((1024, 2048, 3), |(r, c, j)| {
        ((r * 7 + c * 3 + j) % 97) as f32 / 97.0
    });
    c.bench_function("project_equirect 2048x1024 4 bands", |b| {
        b.iter(|| project_equirect(black_box(&pano), 4))
    });
}

criterion_group! {
    name = light;
    config = Criterion::default().sample_size(20);
    targets = benches
}
criterion_main!(light);
