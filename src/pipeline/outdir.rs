//! The output folder of a run: the rules that keep user data safe, and atomic writes.
//!
//! - An output folder that exists and holds anything is refused unless `force`.
//! - Exception (so that the README's first command can be run twice): when `replace_own` is set
//!   (run_bev without `--out`) and the folder holds nothing but a previous run's outputs
//!   (our marker file, `bev/`, `ipm/`, `panels/` of PNGs, `metrics.json`, `summary.json`,
//!   temporary files), those outputs are removed and the folder reused.
//! - `--resume` ([`Prepare::resume`]) accepts a folder that holds nothing but an earlier run's
//!   outputs (the same test, `frames/` of JSON records included) without `force` and removes
//!   nothing; a folder holding anything else is refused unless `force`.
//! - The output folder may not be, or lie inside, the input folder (never written).
//! - Every file is written to a temporary name in the same folder and renamed, so an
//!   interrupted run never leaves a half-written file under its final name.

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// Written first into every output folder: marks it as ours.
pub const MARKER: &str = ".bevrt-run_bev";
/// The files and folders a run writes at the top of its output folder.
pub const OWN_FILES: [&str; 2] = ["metrics.json", "summary.json"];
pub const OWN_DIRS: [&str; 3] = ["bev", "ipm", "panels"];
/// The per-frame records of a `--shard` / `--resume` run (JSON files).
pub const RECORDS_DIR: &str = super::records::RECORDS_DIR;

/// How [`OutputDir::prepare_with`] treats an existing folder.
#[derive(Debug, Clone, Copy, Default)]
pub struct Prepare {
    /// Write into an existing non-empty folder, whatever it holds.
    pub force: bool,
    /// Remove an earlier run's outputs first when the folder holds nothing else.
    pub replace_own: bool,
    /// `--resume`: write into a folder that holds nothing but an earlier run's outputs,
    /// keeping them (wins over `replace_own`).
    pub resume: bool,
}

/// A prepared output folder.
#[derive(Debug, Clone)]
pub struct OutputDir {
    pub root: PathBuf,
}

impl OutputDir {
    /// Checks the rules above and creates the folder (and `subdirs`).
    pub fn prepare(
        root: &Path,
        input: &Path,
        force: bool,
        replace_own: bool,
        subdirs: &[&str],
    ) -> Result<OutputDir> {
        let how = Prepare {
            force,
            replace_own,
            resume: false,
        };
        OutputDir::prepare_with(root, input, how, subdirs)
    }

    /// [`OutputDir::prepare`] with `--resume`: a non-empty folder is accepted without `force`
    /// when it holds only an earlier run's outputs, and nothing in it is removed.
    pub fn prepare_with(
        root: &Path,
        input: &Path,
        how: Prepare,
        subdirs: &[&str],
    ) -> Result<OutputDir> {
        let Prepare {
            force,
            replace_own,
            resume,
        } = how;
        if is_inside(root, input) {
            return Err(Error::data(
                root,
                format!(
                    "output folder is the input set {} or inside it; the input is never written, choose another --out",
                    input.display()
                ),
            ));
        }
        if root.exists() {
            if !root.is_dir() {
                return Err(Error::data(root, "output path exists and is not a folder"));
            }
            let entries = list(root)?;
            if !entries.is_empty() && !force {
                if resume {
                    if !holds_only_own_outputs(root)? {
                        return Err(Error::data(
                            root,
                            "output folder holds files that are not outputs of an earlier run_bev; \
                             --resume writes only into its own earlier run's folder (add --force \
                             to write into it anyway), or choose another --out",
                        ));
                    }
                } else if replace_own && holds_only_own_outputs(root)? {
                    remove_own_outputs(root)?;
                } else if replace_own {
                    return Err(Error::data(
                        root,
                        "output folder holds files that are not outputs of an earlier run_bev; \
                         pass --force to write into it, or choose another --out",
                    ));
                } else {
                    return Err(Error::data(
                        root,
                        "output folder exists and is not empty; pass --force to write into it, \
                         or choose another --out",
                    ));
                }
            }
        }
        std::fs::create_dir_all(root).map_err(|e| Error::io(root, e))?;
        write_atomic(
            &root.join(MARKER),
            b"written by bevrt run_bev / evaluate; \
            a folder holding only this run's outputs may be replaced by the next run\n",
        )?;
        for d in subdirs {
            let p = root.join(d);
            std::fs::create_dir_all(&p).map_err(|e| Error::io(&p, e))?;
        }
        Ok(OutputDir {
            root: root.to_path_buf(),
        })
    }

    pub fn path(&self, rel: &str) -> PathBuf {
        self.root.join(rel)
    }
}

fn list(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut v = Vec::new();
    for e in rd {
        v.push(e.map_err(|e| Error::io(dir, e))?.path());
    }
    v.sort();
    Ok(v)
}

fn name_of(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// A leftover of an interrupted atomic write (`.NAME.tmpPID`).
fn is_temp(name: &str) -> bool {
    name.starts_with('.') && name.contains(".tmp")
}

/// True when the folder has our marker and nothing but what a run writes.
pub fn holds_only_own_outputs(root: &Path) -> Result<bool> {
    if !root.join(MARKER).is_file() {
        return Ok(false);
    }
    for p in list(root)? {
        let name = name_of(&p);
        let ok = if name == MARKER || is_temp(&name) || OWN_FILES.contains(&name.as_str()) {
            p.is_file()
        } else if name == RECORDS_DIR && p.is_dir() {
            list(&p)?.iter().all(|f| {
                let n = name_of(f);
                f.is_file() && (is_temp(&n) || n.ends_with(".json"))
            })
        } else if OWN_DIRS.contains(&name.as_str()) && p.is_dir() {
            list(&p)?.iter().all(|f| {
                let n = name_of(f);
                f.is_file() && (is_temp(&n) || n.ends_with(".png"))
            })
        } else {
            false
        };
        if !ok {
            return Ok(false);
        }
    }
    Ok(true)
}

fn remove_own_outputs(root: &Path) -> Result<()> {
    for p in list(root)? {
        let name = name_of(&p);
        if p.is_dir() {
            std::fs::remove_dir_all(&p).map_err(|e| Error::io(&p, e))?;
        } else if name != MARKER {
            std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
        }
    }
    Ok(())
}

/// Temporary sibling of `path`, unique per process and thread.
pub fn temp_name(path: &Path) -> PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{}.tmp{}-{n}", name_of(path), std::process::id()))
}

/// Writes `bytes` to `path` via a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = temp_name(path);
    if let Err(e) = std::fs::write(&tmp, bytes) {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// Encodes an RGB8 image as PNG in memory.
pub fn encode_png(width: usize, height: usize, rgb: &[u8], out: &mut Vec<u8>) -> Result<()> {
    use image::ImageEncoder;
    if rgb.len() != width * height * 3 {
        return Err(Error::invalid(
            "PNG encoder",
            format!("{} bytes for a {width}x{height} RGB image", rgb.len()),
        ));
    }
    out.clear();
    image::codecs::png::PngEncoder::new(&mut *out)
        .write_image(
            rgb,
            width as u32,
            height as u32,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| Error::invalid("PNG encoder", e.to_string()))
}

/// Encodes and writes an RGB8 PNG atomically; `scratch` is reused between calls.
pub fn write_png(
    path: &Path,
    width: usize,
    height: usize,
    rgb: &[u8],
    scratch: &mut Vec<u8>,
) -> Result<()> {
    encode_png(width, height, rgb, scratch).map_err(|e| Error::data(path, e.to_string()))?;
    write_atomic(path, scratch)
}

/// Resolves `p` as far as it exists (the rest appended), so a folder that does not exist
/// yet can still be compared with another.
fn resolve(p: &Path) -> Option<PathBuf> {
    let mut existing = if p.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        p.to_path_buf()
    };
    let mut rest = Vec::new();
    while !existing.exists() {
        let name = existing.file_name()?.to_os_string();
        let parent = existing.parent()?;
        rest.push(name);
        existing = if parent.as_os_str().is_empty() {
            PathBuf::from(".")
        } else {
            parent.to_path_buf()
        };
    }
    let mut r = existing.canonicalize().ok()?;
    for n in rest.into_iter().rev() {
        r.push(n);
    }
    Some(r)
}

/// Whether `out` is `input` or inside it.
pub fn is_inside(out: &Path, input: &Path) -> bool {
    match (resolve(out), resolve(input)) {
        (Some(o), Some(i)) => o.starts_with(i),
        _ => false,
    }
}
