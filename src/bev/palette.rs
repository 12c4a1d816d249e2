//! Class palettes: CSV files of `index,class,r,g,b,source` lines (`#` comments), where
//! several colours may name one class. Colours are matched exactly through a 24-bit lookup
//! table built once, so encoding an image is one table read per pixel.
//!
//! Images as tools write them (JPEG, resampled) carry colours a little off the palette. A
//! palette given a tolerance ([`Palette::with_tolerance`]) maps such a colour to the class of
//! the nearest palette colour (Euclidean distance in 8-bit RGB) when that is at most the
//! tolerance away, through a second 24-bit table built once; the encoders count those pixels
//! apart from the exact ones and from the ones still outside.

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// Class index of a colour that is not in the palette.
pub const UNKNOWN: u8 = 255;

/// Colour written by [`Palette::decode`] for a class index the palette does not have
/// (magenta, in no Cam2BEV palette).
pub const INVALID_CLASS_COLOUR: [u8; 3] = [255, 0, 255];

/// The default tolerance of `run_bev` (Euclidean distance in 8-bit RGB): what JPEG at the
/// usual qualities and bilinear resampling add to flat class colours away from their edges
/// (docs/reliability.md "Labels and photos as tools write them" has the measurements).
pub const DEFAULT_TOLERANCE: f64 = 32.0;

/// The largest tolerance accepted: beyond it the nearest colour says little about the class
/// (and the distances no longer fit the table builder's 16-bit scratch).
pub const MAX_TOLERANCE: f64 = 128.0;

/// What encoding an image found: pixels of no class, and pixels that took the class of a
/// palette colour within the tolerance (not exactly on it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PixelCounts {
    pub unknown: usize,
    pub snapped: usize,
}

#[derive(Clone)]
pub struct Palette {
    pub file: PathBuf,
    /// Class names by index.
    classes: Vec<String>,
    /// Every colour listed for each class, in file order; the first is the output colour.
    colours: Vec<Vec<[u8; 3]>>,
    /// rgb24 -> class index or UNKNOWN (16 MiB, shared by clones).
    lut: std::sync::Arc<[u8]>,
    /// With a tolerance: rgb24 -> class of the nearest palette colour within it, or UNKNOWN
    /// (read only where `lut` has UNKNOWN).
    near: Option<std::sync::Arc<[u8]>>,
    tolerance: f64,
}

impl std::fmt::Debug for Palette {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Palette")
            .field("file", &self.file)
            .field("classes", &self.classes)
            .finish()
    }
}

fn rgb24(c: [u8; 3]) -> usize {
    ((c[0] as usize) << 16) | ((c[1] as usize) << 8) | c[2] as usize
}

impl Palette {
    pub fn load(path: &Path) -> Result<Palette> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Palette::parse(&text, path)
    }

    /// The input (camera) palette shipped in palettes/cam2bev_input_10.csv.
    pub fn input_default() -> Result<Palette> {
        Palette::load(&Self::default_dir().join("cam2bev_input_10.csv"))
    }

    /// The BEV (output) palette shipped in palettes/cam2bev_bev_9_occl.csv.
    pub fn bev_default() -> Result<Palette> {
        Palette::load(&Self::default_dir().join("cam2bev_bev_9_occl.csv"))
    }

    pub fn default_dir() -> PathBuf {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/palettes"))
    }

    /// Parses the CSV text; `file` names errors. Indices must run 0..n without gaps, one
    /// name per index, and a colour may belong to one class only.
    pub fn parse(text: &str, file: &Path) -> Result<Palette> {
        let err = |line: usize, msg: String| Error::Config {
            file: file.to_path_buf(),
            key: format!("line {line}"),
            msg,
        };
        let mut classes: Vec<Option<String>> = Vec::new();
        let mut colours: Vec<Vec<[u8; 3]>> = Vec::new();
        let mut lut = vec![UNKNOWN; 1 << 24];
        for (i, raw) in text.lines().enumerate() {
            let lineno = i + 1;
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let f: Vec<&str> = line.split(',').map(str::trim).collect();
            if f.len() < 5 {
                return Err(err(
                    lineno,
                    format!("expected `index,class,r,g,b[,source]`, got `{line}`"),
                ));
            }
            let index: usize = f[0].parse().map_err(|_| {
                err(
                    lineno,
                    format!("index `{}` is not a non-negative integer", f[0]),
                )
            })?;
            if index >= UNKNOWN as usize {
                return Err(err(
                    lineno,
                    format!("index {index} too large (at most 254)"),
                ));
            }
            let name = f[1];
            if name.is_empty() {
                return Err(err(lineno, "empty class name".into()));
            }
            let mut c = [0u8; 3];
            for k in 0..3 {
                c[k] = f[2 + k].parse().map_err(|_| {
                    err(
                        lineno,
                        format!(
                            "{} value `{}` is not an integer 0..255",
                            ["r", "g", "b"][k],
                            f[2 + k]
                        ),
                    )
                })?;
            }
            if classes.len() <= index {
                classes.resize(index + 1, None);
                colours.resize(index + 1, Vec::new());
            }
            match &classes[index] {
                Some(n) if n != name => {
                    return Err(err(
                        lineno,
                        format!("index {index} is `{n}` earlier, `{name}` here"),
                    ));
                }
                Some(_) => {}
                None => {
                    if let Some(j) = classes.iter().position(|n| n.as_deref() == Some(name)) {
                        return Err(err(
                            lineno,
                            format!("class `{name}` has two indices, {j} and {index}"),
                        ));
                    }
                    classes[index] = Some(name.to_string());
                }
            }
            let slot = &mut lut[rgb24(c)];
            if *slot != UNKNOWN && *slot as usize != index {
                return Err(err(
                    lineno,
                    format!("colour {c:?} already belongs to class {}", *slot),
                ));
            }
            *slot = index as u8;
            if !colours[index].contains(&c) {
                colours[index].push(c);
            }
        }
        if classes.is_empty() {
            return Err(err(0, "no classes".into()).with_key("(file)"));
        }
        let mut names = Vec::with_capacity(classes.len());
        for (i, n) in classes.into_iter().enumerate() {
            names.push(n.ok_or_else(|| {
                err(
                    0,
                    format!("class index {i} is missing (indices must be 0..n)"),
                )
                .with_key("index")
            })?);
        }
        Ok(Palette {
            file: file.to_path_buf(),
            classes: names,
            colours,
            lut: lut.into(),
            near: None,
            tolerance: 0.0,
        })
    }

    /// This palette, mapping colours within `tolerance` (Euclidean distance in 8-bit RGB) of a
    /// palette colour to the class of the nearest one (ties: the lower class index). 0 = exact
    /// matches only. Builds a 16 MiB table once (well under a second), shared by clones.
    pub fn with_tolerance(mut self, tolerance: f64) -> Result<Palette> {
        if !(0.0..=MAX_TOLERANCE).contains(&tolerance) {
            return Err(Error::invalid(
                "palette tolerance",
                format!(
                    "must be a number from 0 to {MAX_TOLERANCE} (RGB distance), got {tolerance}"
                ),
            ));
        }
        self.tolerance = tolerance;
        self.near = (tolerance >= 1.0).then(|| nearest_table(&self.colours, tolerance).into());
        Ok(self)
    }

    /// The tolerance of [`Palette::with_tolerance`] (0: exact colours only).
    pub fn tolerance(&self) -> f64 {
        if self.near.is_some() {
            self.tolerance
        } else {
            0.0
        }
    }

    /// The class of one pixel and whether it was snapped (not exactly a palette colour).
    #[inline]
    fn lookup(&self, p: &[u8]) -> (u8, bool) {
        let i = rgb24([p[0], p[1], p[2]]);
        let c = self.lut[i];
        match &self.near {
            Some(near) if c == UNKNOWN => (near[i], near[i] != UNKNOWN),
            _ => (c, false),
        }
    }

    pub fn num_classes(&self) -> usize {
        self.classes.len()
    }

    pub fn class_names(&self) -> &[String] {
        &self.classes
    }

    pub fn class_name(&self, class: usize) -> Option<&str> {
        self.classes.get(class).map(String::as_str)
    }

    pub fn class_index(&self, name: &str) -> Option<usize> {
        self.classes.iter().position(|n| n == name)
    }

    /// All colours listed for a class (first = output colour).
    pub fn colours(&self, class: usize) -> &[[u8; 3]] {
        self.colours.get(class).map(Vec::as_slice).unwrap_or(&[])
    }

    /// Class of an exact colour, None when not in the palette.
    pub fn class_of(&self, rgb: [u8; 3]) -> Option<u8> {
        let c = self.lut[rgb24(rgb)];
        (c != UNKNOWN).then_some(c)
    }

    /// Output colour of a class (the first colour listed for it).
    pub fn colour_of(&self, class: usize) -> Option<[u8; 3]> {
        self.colours.get(class).map(|v| v[0])
    }

    /// RGB8 interleaved pixels -> class indices (UNKNOWN for colours outside the palette).
    /// `out` is resized to the pixel count and reused. Returns the unknown-pixel count.
    pub fn encode_classes(&self, rgb: &[u8], out: &mut Vec<u8>) -> Result<usize> {
        Ok(self.encode_classes_counted(rgb, out)?.unknown)
    }

    /// [`Palette::encode_classes`], also counting the pixels snapped within the tolerance.
    pub fn encode_classes_counted(&self, rgb: &[u8], out: &mut Vec<u8>) -> Result<PixelCounts> {
        check_rgb(rgb)?;
        out.clear();
        out.reserve(rgb.len() / 3);
        let mut n = PixelCounts::default();
        for p in rgb.chunks_exact(3) {
            let (c, snapped) = self.lookup(p);
            n.unknown += (c == UNKNOWN) as usize;
            n.snapped += snapped as usize;
            out.push(c);
        }
        Ok(n)
    }

    /// RGB8 interleaved pixels (h·w of them) -> one-hot f32 CHW (`num_classes` planes of
    /// h·w) written into `out` (length num_classes·h·w). An unknown colour encodes to all
    /// zeros. Returns the unknown-pixel count.
    pub fn encode_one_hot(&self, rgb: &[u8], out: &mut [f32]) -> Result<usize> {
        check_rgb(rgb)?;
        let hw = rgb.len() / 3;
        let n = self.num_classes();
        if out.len() != n * hw {
            return Err(Error::shape(
                "palette one-hot",
                "output",
                format!("{n} classes x {hw} pixels = {} values", n * hw),
                format!("{} values", out.len()),
            ));
        }
        out.fill(0.0);
        let mut unknown = 0usize;
        for (i, p) in rgb.chunks_exact(3).enumerate() {
            let (c, _) = self.lookup(p);
            if c == UNKNOWN {
                unknown += 1;
            } else {
                out[c as usize * hw + i] = 1.0;
            }
        }
        Ok(unknown)
    }

    /// Class indices -> RGB8 interleaved (class colours; an index outside the palette,
    /// UNKNOWN included, becomes [`INVALID_CLASS_COLOUR`]). `out` is reused.
    pub fn decode(&self, classes: &[u8], out: &mut Vec<u8>) {
        out.clear();
        out.reserve(classes.len() * 3);
        for &c in classes {
            let rgb = self.colour_of(c as usize).unwrap_or(INVALID_CLASS_COLOUR);
            out.extend_from_slice(&rgb);
        }
    }

    /// For each class of `self` the class of `to` that its output colour belongs to
    /// (e.g. input "sky" -> BEV "obstacle"). Error naming the class when none does.
    pub fn class_map_to(&self, to: &Palette) -> Result<Vec<u8>> {
        (0..self.num_classes())
            .map(|c| {
                let rgb = self.colours[c][0];
                to.class_of(rgb).ok_or_else(|| Error::Config {
                    file: to.file.clone(),
                    key: self.classes[c].clone(),
                    msg: format!(
                        "colour {rgb:?} of class `{}` ({}) is in no class of this palette",
                        self.classes[c],
                        self.file.display()
                    ),
                })
            })
            .collect()
    }
}

/// rgb24 -> class of the nearest colour of `colours` within `tolerance`, else UNKNOWN. Each
/// colour's cube of side 2·tolerance is visited once, keeping per entry the smallest squared
/// distance seen (a 32 MiB scratch dropped on return); classes are visited by index, their
/// colours in file order, and only a strictly nearer colour replaces an entry, so a tie goes
/// to the lower class index.
fn nearest_table(colours: &[Vec<[u8; 3]>], tolerance: f64) -> Vec<u8> {
    let r = tolerance.floor() as i32;
    let limit = (tolerance * tolerance).floor() as u32;
    let mut table = vec![UNKNOWN; 1 << 24];
    let mut best = vec![u16::MAX; 1 << 24];
    let axis = |v: u8| (v as i32 - r).max(0)..=(v as i32 + r).min(255);
    for (class, list) in colours.iter().enumerate() {
        for c in list {
            for x in axis(c[0]) {
                let dx = (x - c[0] as i32).pow(2) as u32;
                for y in axis(c[1]) {
                    let dxy = dx + (y - c[1] as i32).pow(2) as u32;
                    if dxy > limit {
                        continue;
                    }
                    let row = ((x as usize) << 16) | ((y as usize) << 8);
                    for z in axis(c[2]) {
                        let d = dxy + (z - c[2] as i32).pow(2) as u32;
                        let i = row | z as usize;
                        // `limit` <= MAX_TOLERANCE² < u16::MAX.
                        if d <= limit && (d as u16) < best[i] {
                            best[i] = d as u16;
                            table[i] = class as u8;
                        }
                    }
                }
            }
        }
    }
    table
}

fn check_rgb(rgb: &[u8]) -> Result<()> {
    if rgb.len() % 3 != 0 {
        return Err(Error::shape(
            "palette",
            "image",
            "RGB8 (3 bytes per pixel)",
            format!("{} bytes", rgb.len()),
        ));
    }
    Ok(())
}

trait WithKey {
    fn with_key(self, key: &str) -> Self;
}
impl WithKey for Error {
    fn with_key(self, key: &str) -> Self {
        match self {
            Error::Config { file, msg, .. } => Error::Config {
                file,
                key: key.into(),
                msg,
            },
            e => e,
        }
    }
}
