//! The per-frame panel a person looks at: the four camera inputs as the network sees them
//! (cropped and resized, input palette) on the top row; the IPM baseline, the network output,
//! the label (when there is one) and a class legend on the bottom row; each tile captioned.
//! With `--rgb` a first row shows the RGB frames the segmentation came from.

use super::font::{draw_text, text_width, GLYPH_H};
use crate::bev::palette::{Palette, INVALID_CLASS_COLOUR};

const BACKGROUND: [u8; 3] = [32, 32, 32];
const TEXT: [u8; 3] = [235, 235, 235];
const GAP: usize = 4;
const COLUMNS: usize = 4;

/// Sizes of a panel for a network grid of h x w (tiles scaled by whole factors to a
/// readable width of about 384..512 pixels).
#[derive(Debug, Clone, PartialEq)]
pub struct PanelLayout {
    pub h: usize,
    pub w: usize,
    pub tile_h: usize,
    pub tile_w: usize,
    /// Caption bar height and font scale.
    pub caption_h: usize,
    pub font_scale: usize,
    pub width: usize,
    pub height: usize,
    /// Tile rows: 2, or 3 with the RGB row on top.
    pub rows: usize,
}

impl PanelLayout {
    pub fn new(h: usize, w: usize) -> PanelLayout {
        Self::with_rows(h, w, 2)
    }

    /// The `--rgb` layout: RGB frames, their segmentation, then the BEV row.
    pub fn with_rgb_row(h: usize, w: usize) -> PanelLayout {
        Self::with_rows(h, w, 3)
    }

    fn with_rows(h: usize, w: usize, rows: usize) -> PanelLayout {
        let (h, w) = (h.max(1), w.max(1));
        let (num, den) = if w < 384 {
            (384usize.div_ceil(w), 1)
        } else if w > 512 {
            (1, w.div_ceil(512))
        } else {
            (1, 1)
        };
        let (tile_h, tile_w) = ((h * num / den).max(1), (w * num / den).max(1));
        let font_scale = if tile_w >= 384 { 2 } else { 1 };
        let caption_h = GLYPH_H * font_scale + 6;
        let width = COLUMNS * tile_w + (COLUMNS + 1) * GAP;
        let height = rows * (caption_h + tile_h) + (rows + 1) * GAP;
        PanelLayout {
            h,
            w,
            tile_h,
            tile_w,
            caption_h,
            font_scale,
            width,
            height,
            rows,
        }
    }

    /// Top-left pixel of the caption bar of tile (row, col); the image follows below it.
    fn origin(&self, row: usize, col: usize) -> (usize, usize) {
        (
            GAP + col * (self.tile_w + GAP),
            GAP + row * (self.caption_h + self.tile_h + GAP),
        )
    }
}

/// What one panel shows; all maps are class indices on the network grid (h·w).
pub struct PanelContent<'a> {
    /// `--rgb`: the RGB frames (RGB8, h·w·3, camera order of `cameras`), shown on a row above
    /// the segmentation when the layout has it; empty otherwise.
    pub rgb: Vec<&'a [u8]>,
    /// (camera name, input-palette classes) in rig order; up to four are shown.
    pub cameras: Vec<(&'a str, &'a [u8])>,
    pub ipm: &'a [u8],
    pub network: Option<&'a [u8]>,
    pub label: Option<&'a [u8]>,
    /// Caption of the network tile (e.g. with the frame's mIoU).
    pub network_caption: String,
    pub ipm_caption: String,
}

/// Class -> colour for all 256 indices (an index the palette lacks: [`INVALID_CLASS_COLOUR`]).
fn lut(p: &Palette) -> Box<[[u8; 3]; 256]> {
    let mut t = Box::new([INVALID_CLASS_COLOUR; 256]);
    for (c, slot) in t.iter_mut().enumerate() {
        if let Some(rgb) = p.colour_of(c) {
            *slot = rgb;
        }
    }
    t
}

/// A panel renderer for one layout and pair of palettes (colour tables built once).
pub struct Panel {
    pub layout: PanelLayout,
    input: Box<[[u8; 3]; 256]>,
    bev: Box<[[u8; 3]; 256]>,
    /// (name, colour) per BEV class, for the legend.
    classes: Vec<(String, [u8; 3])>,
}

impl Panel {
    pub fn new(layout: PanelLayout, input_palette: &Palette, bev_palette: &Palette) -> Panel {
        let classes = (0..bev_palette.num_classes())
            .map(|c| {
                let name = bev_palette.class_name(c).unwrap_or("?").to_uppercase();
                (
                    name,
                    bev_palette.colour_of(c).unwrap_or(INVALID_CLASS_COLOUR),
                )
            })
            .collect();
        Panel {
            layout,
            input: lut(input_palette),
            bev: lut(bev_palette),
            classes,
        }
    }

    /// Renders the panel into `out` (RGB8, layout.width x layout.height, reused).
    pub fn render(&self, content: &PanelContent, out: &mut Vec<u8>) {
        render(
            &self.layout,
            content,
            &self.input,
            &self.bev,
            &self.classes,
            out,
        )
    }
}

fn render(
    layout: &PanelLayout,
    content: &PanelContent,
    input_palette: &[[u8; 3]; 256],
    bev_palette: &[[u8; 3]; 256],
    bev_names: &[(String, [u8; 3])],
    out: &mut Vec<u8>,
) {
    out.clear();
    out.resize(layout.width * layout.height * 3, 0);
    for px in out.chunks_exact_mut(3) {
        px.copy_from_slice(&BACKGROUND);
    }
    // Row of the camera classes; the BEV row follows it.
    let top = usize::from(layout.rows > 2);
    if top == 1 {
        for (col, ((name, _), rgb)) in content
            .cameras
            .iter()
            .zip(&content.rgb)
            .take(COLUMNS)
            .enumerate()
        {
            rgb_tile(
                layout,
                out,
                col,
                &format!("{} RGB", name.to_uppercase()),
                rgb,
            );
        }
    }
    for (col, (name, classes)) in content.cameras.iter().take(COLUMNS).enumerate() {
        let caption = if top == 1 {
            format!("{} SEGMENTED", name.to_uppercase())
        } else {
            name.to_uppercase()
        };
        tile(
            layout,
            out,
            top,
            col,
            &caption,
            Some(classes),
            input_palette,
        );
    }
    let bev_row = top + 1;
    tile(
        layout,
        out,
        bev_row,
        0,
        &content.ipm_caption,
        Some(content.ipm),
        bev_palette,
    );
    match content.network {
        Some(n) => tile(
            layout,
            out,
            bev_row,
            1,
            &content.network_caption,
            Some(n),
            bev_palette,
        ),
        None => tile(
            layout,
            out,
            bev_row,
            1,
            "NETWORK: NOT RUN",
            None,
            bev_palette,
        ),
    }
    match content.label {
        Some(l) => tile(layout, out, bev_row, 2, "LABEL", Some(l), bev_palette),
        None => tile(layout, out, bev_row, 2, "NO LABEL", None, bev_palette),
    }
    legend(layout, out, bev_names);
}

fn tile(
    layout: &PanelLayout,
    out: &mut [u8],
    row: usize,
    col: usize,
    caption: &str,
    classes: Option<&[u8]>,
    colours: &[[u8; 3]; 256],
) {
    let (x0, y0) = layout.origin(row, col);
    let s = layout.font_scale;
    // Shorten a caption that does not fit rather than spill into the next tile.
    let max_chars = layout.tile_w / (super::font::ADVANCE * s);
    let caption: String = caption.chars().take(max_chars).collect();
    let tx = x0 + (layout.tile_w.saturating_sub(text_width(&caption, s))) / 2;
    draw_text(out, layout.width, tx, y0 + 3, &caption, s, TEXT);
    let Some(classes) = classes else { return };
    if classes.len() != layout.h * layout.w {
        return; // never panics on a wrong-size map: the tile stays blank
    }
    let iy = y0 + layout.caption_h;
    for r in 0..layout.tile_h {
        let sr = r * layout.h / layout.tile_h;
        let dst = ((iy + r) * layout.width + x0) * 3;
        let src_row = &classes[sr * layout.w..(sr + 1) * layout.w];
        for c in 0..layout.tile_w {
            let rgb = colours[src_row[c * layout.w / layout.tile_w] as usize];
            out[dst + 3 * c..dst + 3 * c + 3].copy_from_slice(&rgb);
        }
    }
}

/// An RGB8 image tile (h·w·3) on the top row.
fn rgb_tile(layout: &PanelLayout, out: &mut [u8], col: usize, caption: &str, rgb: &[u8]) {
    let (x0, y0) = layout.origin(0, col);
    let s = layout.font_scale;
    let max_chars = layout.tile_w / (super::font::ADVANCE * s);
    let caption: String = caption.chars().take(max_chars).collect();
    let tx = x0 + (layout.tile_w.saturating_sub(text_width(&caption, s))) / 2;
    draw_text(out, layout.width, tx, y0 + 3, &caption, s, TEXT);
    if rgb.len() != layout.h * layout.w * 3 {
        return;
    }
    let iy = y0 + layout.caption_h;
    for r in 0..layout.tile_h {
        let sr = r * layout.h / layout.tile_h;
        let dst = ((iy + r) * layout.width + x0) * 3;
        for c in 0..layout.tile_w {
            let i = (sr * layout.w + c * layout.w / layout.tile_w) * 3;
            out[dst + 3 * c..dst + 3 * c + 3].copy_from_slice(&rgb[i..i + 3]);
        }
    }
}

fn legend(layout: &PanelLayout, out: &mut [u8], classes: &[(String, [u8; 3])]) {
    let (x0, y0) = layout.origin(layout.rows - 1, 3);
    draw_text(
        out,
        layout.width,
        x0 + 4,
        y0 + 3,
        "CLASSES",
        layout.font_scale,
        TEXT,
    );
    let n = classes.len().max(1);
    let row_h = (layout.tile_h / n).max(1);
    // Scale 2 only when the rows are tall enough for it.
    let s = if row_h >= 2 * GLYPH_H + 4 {
        layout.font_scale
    } else {
        1
    };
    let sw = (row_h.saturating_sub(2)).clamp(1, 4 * GLYPH_H);
    for (c, (name, rgb)) in classes.iter().enumerate() {
        let y = y0 + layout.caption_h + c * row_h;
        for dy in 0..sw {
            for dx in 0..2 * sw {
                let (px, py) = (x0 + 4 + dx, y + dy);
                if px < layout.width && py < layout.height {
                    let i = (py * layout.width + px) * 3;
                    out[i..i + 3].copy_from_slice(rgb);
                }
            }
        }
        let ty = y + sw.saturating_sub(GLYPH_H * s) / 2;
        draw_text(out, layout.width, x0 + 8 + 2 * sw, ty, name, s, TEXT);
    }
}
