//! The contact sheet: every stroke of a pack enlarged in a labelled grid, so an artist can
//! judge the atlas at a glance (`rainbake inspect --contact-sheet`).

use super::Pack;
use font8x8::UnicodeFonts;
use image::{Rgb, RgbImage};

/// Draws `text` with the 8×8 bitmap font at (x, y), each font pixel `scale` px wide.
pub(crate) fn draw_text(
    img: &mut RgbImage,
    x: i64,
    y: i64,
    text: &str,
    scale: u32,
    color: [u8; 3],
) {
    for (ci, ch) in text.chars().enumerate() {
        let Some(glyph) = font8x8::BASIC_FONTS.get(ch) else {
            continue;
        };
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let px = x + ((ci * 8 + col) as u32 * scale + dx) as i64;
                        let py = y + (row as u32 * scale + dy) as i64;
                        if px >= 0
                            && py >= 0
                            && (px as u32) < img.width()
                            && (py as u32) < img.height()
                        {
                            img.put_pixel(px as u32, py as u32, Rgb(color));
                        }
                    }
                }
            }
        }
    }
}

/// Most pixels a contact sheet may have (192 MiB of RGB): a pack may hold 65,536 strokes
/// or cells 16,384 px tall, which enlarged would need tens of gigabytes.
pub(crate) const MAX_SHEET_PIXELS: u64 = 64 << 20;

/// Renders the contact sheet: strokes enlarged `zoom`× (less when the sheet would exceed
/// [`MAX_SHEET_PIXELS`]), in a grid of `columns`, each with its index and score under it.
/// `Err` says why a pack's sheet is too large even unenlarged.
pub(crate) fn contact_sheet(pack: &Pack, zoom: u32, columns: u32) -> Result<RgbImage, String> {
    let a = &pack.atlas;
    let n = pack.manifest.strokes.len().max(1) as u32;
    let columns = columns.clamp(1, n);
    let rows = n.div_ceil(columns);
    let label_h = 20u64;
    let pad = 8u64;
    let size = |zoom: u64| {
        let cw = (a.cell_width as u64 * zoom).max(7 * 8) + pad;
        let ch = a.cell_height as u64 * zoom + label_h + pad;
        (
            columns as u64 * cw + pad,
            rows as u64 * ch + pad + 24,
            cw,
            ch,
        )
    };
    let Some(zoom) = (1..=zoom.max(1) as u64).rev().find(|&z| {
        let (w, h, _, _) = size(z);
        w * h <= MAX_SHEET_PIXELS
    }) else {
        let (w, h, _, _) = size(1);
        return Err(format!(
            "a contact sheet of {} strokes of {}×{} px would be {w}×{h} px, above {MAX_SHEET_PIXELS} pixels",
            n, a.cell_width, a.cell_height
        ));
    };
    let (sheet_w, sheet_h, cw, ch) = size(zoom);
    let (zoom, pad) = (zoom as u32, pad as u32);
    let (cw, ch) = (cw as u32, ch as u32);
    let mut img = RgbImage::from_pixel(sheet_w as u32, sheet_h as u32, Rgb([32, 32, 36]));
    let title = format!(
        "{} strokes  dir {:.1} deg  conf {:.2}",
        pack.manifest.strokes.len(),
        pack.manifest.rain.direction_deg,
        pack.manifest.rain.direction_confidence
    );
    draw_text(&mut img, pad as i64, 6, &title, 1, [230, 230, 230]);
    for (i, s) in pack.manifest.strokes.iter().enumerate() {
        let gx = (i as u32 % columns) * cw + pad;
        let gy = (i as u32 / columns) * ch + pad + 24;
        let [x0, y0, w, h] = s.cell;
        for y in 0..h * zoom {
            for x in 0..w * zoom {
                let v = a.pixels[((y0 + y / zoom) * a.width() + x0 + x / zoom) as usize];
                img.put_pixel(gx + x, gy + y, Rgb([v, v, v]));
            }
        }
        draw_text(
            &mut img,
            gx as i64,
            (gy + h * zoom + 2) as i64,
            &format!("{i}"),
            1,
            [255, 210, 120],
        );
        draw_text(
            &mut img,
            gx as i64,
            (gy + h * zoom + 11) as i64,
            &format!("{:.2}", s.score),
            1,
            [150, 200, 255],
        );
    }
    Ok(img)
}
