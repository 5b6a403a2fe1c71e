//! The asset pack: round trip, validation of every file, the CLI's errors on damaged packs,
//! and random/mutated bytes fed to both decoders.

mod common;

use common::rainbake;
use ndarray::Array2;
use proptest::prelude::*;
use rainbake::light::table::TransferTable;
use rainbake::light::{LightData, OpticsSettings};
use rainbake::pack::manifest::{
    self, AtlasInfo, LightInfo, Manifest, RainInfo, Source, StrokeEntry,
};
use rainbake::pack::{Atlas, Pack, codec};
use std::path::Path;
use std::process::Command;

fn sample_pack(strokes: usize) -> Pack {
    let optics = OpticsSettings {
        table_resolution: 4,
        ..OpticsSettings::default()
    };
    let n = TransferTable::expected_len(4, 4).unwrap();
    let light = LightData {
        optics: optics.clone(),
        power_kept: [0.998, 0.998, 0.998],
        zonal: vec![
            [0.28, 0.28, 0.28],
            [-0.1, -0.1, -0.1],
            [0.05, 0.05, 0.05],
            [0.01, 0.01, 0.01],
        ],
        table: TransferTable {
            resolution: 4,
            bands: 4,
            // Within the physical bound |t_lm| ≤ √((2l+1)/4π) the loader checks (l = 0: 0.28).
            data: (0..n).map(|i| 0.25 * (i as f32 * 0.37).sin()).collect(),
        },
        env_sh: (0..16).map(|i| [i as f32 * 0.1, 0.5, -0.25]).collect(),
    };
    let mattes: Vec<Array2<f32>> = (0..strokes)
        .map(|k| {
            Array2::from_shape_fn((64, 16), |(y, x)| {
                ((x * 7 + y * 3 + k) % 256) as f32 / 255.0
            })
        })
        .collect();
    let atlas = Atlas::from_mattes(&mattes, 16, 64, 8);
    let entries = (0..strokes)
        .map(|i| StrokeEntry {
            cell: atlas.cell_rect(i),
            source_frame: (i % 3) as u32,
            source_position: [10.0 + i as f32, 20.5],
            source_length_px: 30.0 + i as f32,
            source_width_px: 2.5,
            cell_length_px: 30.0 + i as f32,
            cell_width_px: 2.5,
            peak_alpha: 0.75,
            score: 1.0 / (1.0 + i as f32),
        })
        .collect();
    let manifest = Manifest {
        format: manifest::PACK_FORMAT.into(),
        format_version: manifest::PACK_FORMAT_VERSION,
        rainbake_version: "test".into(),
        source: Source {
            digest: "ab".repeat(32),
            frames: vec!["f1.png".into(), "f2.png".into(), "f3.png".into()],
            width: 320,
            height: 240,
            video: None,
        },
        settings: serde_json::json!({"lambda": 0.05}),
        rain: RainInfo {
            direction_deg: 12.0,
            direction_confidence: 0.9,
            color: [0.8, 0.85, 0.9],
        },
        atlas: AtlasInfo {
            file: "atlas.png".into(),
            cell_width: 16,
            cell_height: 64,
            columns: atlas.columns,
            rows: atlas.rows,
        },
        light: LightInfo {
            file: "light.bin".into(),
            bytes: 0,
            bands: 4,
            table_resolution: 4,
            orders: 9,
            ior: optics.ior,
        },
        strokes: entries,
    };
    Pack {
        manifest,
        atlas,
        light,
    }
}

fn write_sample(dir: &Path) -> Pack {
    let mut p = sample_pack(10);
    p.save(dir).unwrap();
    p
}

fn inspect(pack: &Path) -> (i32, String, String) {
    rainbake(&["inspect".as_ref(), pack.as_os_str()])
}

#[test]
fn a_pack_written_and_read_back_is_identical_field_by_field() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("rain.rainpack");
    let written = write_sample(&dir);
    let read = Pack::load(&dir).unwrap();
    assert_eq!(read.manifest, written.manifest);
    assert_eq!(read.light, written.light);
    assert_eq!(read.atlas, written.atlas);
    // The matte values survive the 8-bit atlas to within one quantisation step.
    let m = read.atlas.matte(3);
    // Pixel (x 5, y 9) of matte 3 holds (7x + 3y + k) mod 256 = 65.
    let expected = 65.0 / 255.0;
    assert!((m[[9, 5]] - expected).abs() <= 0.5 / 255.0 + 1e-6);
}

#[test]
fn saving_over_a_pack_replaces_it_whole_and_leaves_no_temporary_files() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("rain.rainpack");
    write_sample(&dir);
    let mut second = sample_pack(3);
    second.save(&dir).unwrap();
    assert_eq!(Pack::load(&dir).unwrap().manifest.strokes.len(), 3);
    let names: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("rain.rainpack")]);
}

#[test]
fn inspect_summarises_a_good_pack() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("rain.rainpack");
    write_sample(&dir);
    let (code, out, err) = inspect(&dir);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("10 in a 128×128 atlas"), "{out}");
    assert!(out.contains("+12.00°"), "{out}");
    // 6 faces × 4² texels × 16 coefficients × 4 bytes.
    assert!(
        out.contains(&format!(
            "transfer table {:.1} KiB",
            (6 * 16 * 16 * 4) as f64 / 1024.0
        )),
        "{out}"
    );
}

#[test]
fn inspect_writes_a_contact_sheet() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("rain.rainpack");
    write_sample(&dir);
    let sheet = tmp.path().join("sheet.png");
    let out = Command::new(env!("CARGO_BIN_EXE_rainbake"))
        .args(["inspect", "--json", "--contact-sheet"])
        .arg(&sheet)
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["strokes"], 10);
    assert_eq!(v["memory"]["table_bytes"], 6 * 16 * 16 * 4);
    let img = image::open(&sheet).unwrap();
    assert!(img.width() >= 10 * 16 * 4 && img.height() >= 64 * 4);
}

fn assert_bad(dir: &Path, file: &str, problem: &str) {
    let (code, _, err) = inspect(dir);
    assert_eq!(code, 2, "stderr: {err}");
    assert!(err.contains(file), "error should name {file}: {err}");
    assert!(
        err.to_lowercase().contains(problem),
        "error should say '{problem}': {err}"
    );
}

#[test]
fn a_flipped_byte_in_light_bin_is_a_checksum_error() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("p.rainpack");
    write_sample(&dir);
    let path = dir.join("light.bin");
    let mut b = std::fs::read(&path).unwrap();
    let i = b.len() / 2;
    b[i] ^= 0x01;
    std::fs::write(&path, b).unwrap();
    assert_bad(&dir, "light.bin", "checksum");
}

#[test]
fn a_truncated_light_bin_is_reported_as_truncated() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("p.rainpack");
    write_sample(&dir);
    let path = dir.join("light.bin");
    let b = std::fs::read(&path).unwrap();
    std::fs::write(&path, &b[..b.len() - 100]).unwrap();
    assert_bad(&dir, "light.bin", "truncated");
    std::fs::write(&path, &b[..10]).unwrap();
    assert_bad(&dir, "light.bin", "truncated");
}

#[test]
fn a_manifest_with_a_wrong_version_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("p.rainpack");
    write_sample(&dir);
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let current = format!("\"format_version\": {}", manifest::PACK_FORMAT_VERSION);
    assert!(text.contains(&current));
    let text = text.replace(&current, "\"format_version\": 99");
    std::fs::write(&path, text).unwrap();
    assert_bad(&dir, "manifest.json", "version 99 is not supported");
}

#[test]
fn a_missing_atlas_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("p.rainpack");
    write_sample(&dir);
    std::fs::remove_file(dir.join("atlas.png")).unwrap();
    assert_bad(&dir, "atlas.png", "missing");
}

#[test]
fn an_atlas_repainted_in_colour_still_loads_but_a_resized_one_does_not() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("p.rainpack");
    let p = write_sample(&dir);
    // An artist saves it as RGB: same grey values in three channels.
    let g = p.atlas.to_image();
    let rgb = image::RgbImage::from_fn(g.width(), g.height(), |x, y| {
        let v = g.get_pixel(x, y)[0];
        image::Rgb([v, v, v])
    });
    rgb.save(dir.join("atlas.png")).unwrap();
    assert_eq!(Pack::load(&dir).unwrap().atlas, p.atlas);
    // A cropped atlas no longer matches the grid.
    image::imageops::crop_imm(&g, 0, 0, g.width() - 3, g.height())
        .to_image()
        .save(dir.join("atlas.png"))
        .unwrap();
    assert_bad(&dir, "atlas.png", "grid");
}

#[test]
fn light_bin_that_disagrees_with_the_manifest_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("p.rainpack");
    write_sample(&dir);
    let path = dir.join("manifest.json");
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    m["light"]["bands"] = 3.into();
    std::fs::write(&path, serde_json::to_vec(&m).unwrap()).unwrap();
    assert_bad(&dir, "light.bin", "disagrees");
}

#[test]
fn a_manifest_cannot_point_outside_its_pack() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("p.rainpack");
    write_sample(&dir);
    let path = dir.join("manifest.json");
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    m["atlas"]["file"] = "../atlas.png".into();
    std::fs::write(&path, serde_json::to_vec(&m).unwrap()).unwrap();
    assert_bad(&dir, "manifest.json", "plain file name");
}

#[test]
fn header_fields_are_checked_before_the_payload() {
    let p = sample_pack(1);
    let good = codec::encode_light(&p.light).unwrap();
    let mut b = good.clone();
    b[0] = b'X';
    assert_eq!(codec::decode_light(&b), Err(codec::LightError::BadMagic));
    let mut b = good.clone();
    b[8..12].copy_from_slice(&7u32.to_le_bytes());
    assert_eq!(
        codec::decode_light(&b),
        Err(codec::LightError::Version { found: 7 })
    );
    // A header claiming a huge payload is refused without allocating it.
    let mut b = good.clone();
    b[12..20].copy_from_slice(&u64::MAX.to_le_bytes());
    assert_eq!(
        codec::decode_light(&b),
        Err(codec::LightError::TooLarge(u64::MAX))
    );
    assert_eq!(codec::decode_light(&good).unwrap(), p.light);
}

/// A payload that passes the checksum but whose vector length field is absurd must be
/// refused by the decode limit, not allocated.
#[test]
fn a_valid_checksum_over_a_hostile_length_does_not_allocate() {
    // bincode standard config: varint lengths; 0xFD + u64 encodes a huge length.
    let mut payload = Vec::new();
    payload.extend_from_slice(&[0u8; 24]); // ior as 3 f64
    payload.push(9); // orders
    payload.push(4); // bands
    payload.push(0); // window
    payload.push(4); // resolution
    payload.extend_from_slice(&[0u8; 24]); // power_kept
    payload.push(0xFD);
    payload.extend_from_slice(&(1u64 << 60).to_le_bytes());
    let mut b = Vec::new();
    b.extend_from_slice(&codec::MAGIC);
    b.extend_from_slice(&codec::LIGHT_FORMAT_VERSION.to_le_bytes());
    b.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    b.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    b.extend_from_slice(&payload);
    assert!(matches!(
        codec::decode_light(&b),
        Err(codec::LightError::Decode(_))
    ));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic_either_decoder(bytes in proptest::collection::vec(any::<u8>(), 0..4096)) {
        let _ = codec::decode_light(&bytes);
        let _ = manifest::parse(&bytes);
    }

    #[test]
    fn mutated_light_bin_is_rejected_or_identical(pos in 0usize..100_000, value in any::<u8>(), cut in 0usize..50) {
        let p = sample_pack(2);
        let mut b = codec::encode_light(&p.light).unwrap();
        let i = pos % b.len();
        let changed = b[i] != value;
        b[i] = value;
        let len = b.len() - cut.min(b.len());
        b.truncate(len);
        match codec::decode_light(&b) {
            Ok(l) => prop_assert!(!changed && cut == 0 && l == p.light),
            Err(_) => prop_assert!(changed || cut > 0),
        }
    }

    #[test]
    fn mutated_manifests_never_panic(pos in 0usize..100_000, value in any::<u8>()) {
        let p = sample_pack(4);
        let mut b = serde_json::to_vec_pretty(&p.manifest).unwrap();
        let i = pos % b.len();
        b[i] = value;
        let _ = manifest::parse(&b);
    }
}
