//! The contact sheet: every stroke of a pack enlarged in a labelled grid, so an artist can
//! judge the atlas at a glance (`rainbake inspect --contact-sheet`).

use super::Pack;
use font8x8::UnicodeFonts;
use image::{Rgb, RgbImage};

/// Draws `text` with the 8×8 bitmap font at (x, y), each font pixel `scale` px wide.
pub fn draw_text(img: &mut RgbImage, x: i64, y: i64, text: &str, scale: u32, color: [u8; 3]) {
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

/// Renders the contact sheet: strokes enlarged `zoom`×, in a grid of `columns`, each with
/// its index and score under it.
pub fn contact_sheet(pack: &Pack, zoom: u32, columns: u32) -> RgbImage {
    let a = &pack.atlas;
    let n = pack.manifest.strokes.len().max(1) as u32;
    let columns = columns.clamp(1, n);
    let rows = n.div_ceil(columns);
    let label_h = 20;
    let pad = 8;
    let cw = (a.cell_width * zoom).max(7 * 8) + pad;
    let ch = a.cell_height * zoom + label_h + pad;
    let mut img = RgbImage::from_pixel(columns * cw + pad, rows * ch + pad + 24, Rgb([32, 32, 36]));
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
    img
}
