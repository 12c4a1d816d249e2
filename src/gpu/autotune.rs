//! Kernel-variant autotune with an on-disk cache.
//!
//! Where an op has several kernels that compute the same result (`Op::variants`: a conv's
//! subgroup, plain-k3 and row8 kernels, ...), the plan may time each on its real buffers once
//! and keep the fastest. The choice is cached per adapter and op signature in one JSON file, so
//! only the first load of a model on a machine pays for it (a few runs of each candidate).
//!
//! File: `$BEVRT_CACHE_DIR/autotune.json`, else `$XDG_CACHE_HOME/bevrt/autotune.json`, else
//! `$HOME/.cache/bevrt/autotune.json`. It maps "adapter | op signature" to the variant's name.
//! An unreadable or malformed file is ignored (and rewritten); a failed write only logs a
//! warning: the cache makes loading faster, never different in result.
//!
//! Every variant is tested against the CPU twin, so any choice is correct; a choice can differ
//! between machines (or after the cache is deleted), which changes float rounding only.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use crate::error::Result;
use crate::gpu::{Context, Dispatch};

/// Timed rounds (each runs every candidate once, after one untimed run each); per candidate
/// the minimum is kept.
const ROUNDS: usize = 5;
/// How much faster than the op's first choice another kernel must measure to replace it.
const MARGIN: f64 = 0.1;

pub struct TuneCache {
    path: Option<PathBuf>,
    map: BTreeMap<String, String>,
    dirty: bool,
}

/// The cache file's path from the environment (None when no directory can be named).
pub fn cache_path() -> Option<PathBuf> {
    let env = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    let dir = env("BEVRT_CACHE_DIR")
        .or_else(|| env("XDG_CACHE_HOME").map(|d| d.join("bevrt")))
        .or_else(|| env("HOME").map(|d| d.join(".cache").join("bevrt")))?;
    Some(dir.join("autotune.json"))
}

impl TuneCache {
    /// Reads the cache at `path` (a missing or unreadable file is an empty cache).
    pub fn open(path: Option<PathBuf>) -> TuneCache {
        let map = path
            .as_ref()
            .and_then(|p| std::fs::read_to_string(p).ok())
            .and_then(|s| serde_json::from_str(&s).ok())
            .unwrap_or_default();
        TuneCache {
            path,
            map,
            dirty: false,
        }
    }

    pub fn len(&self) -> usize {
        self.map.len()
    }

    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }

    pub fn get(&self, key: &str) -> Option<&str> {
        self.map.get(key).map(String::as_str)
    }

    /// Times every candidate (its name and prepared dispatches; the op's own first choice
    /// first) on the GPU, records the fastest under `key` and returns its index. Rounds
    /// alternate the candidates and each keeps its best time, so a burst of load elsewhere on
    /// the machine hits them alike; another candidate replaces the first choice only when it
    /// is faster by more than `MARGIN`, so noise cannot pin a worse kernel into the cache.
    pub fn measure(
        &mut self,
        ctx: &Context,
        key: &str,
        candidates: &[(&str, &[Dispatch])],
    ) -> Result<usize> {
        for &(_, dispatches) in candidates {
            ctx.run(dispatches)?; // warm-up: first-use costs out of the timing
        }
        let mut best = vec![f64::INFINITY; candidates.len()];
        for _ in 0..ROUNDS {
            for (i, &(_, dispatches)) in candidates.iter().enumerate() {
                let start = Instant::now();
                ctx.run(dispatches)?;
                best[i] = best[i].min(start.elapsed().as_secs_f64());
            }
        }
        let mut pick = 0;
        for (i, &t) in best.iter().enumerate().skip(1) {
            if t < best[pick].min(best[0] * (1.0 - MARGIN)) {
                pick = i;
            }
        }
        self.map
            .insert(key.to_string(), candidates[pick].0.to_string());
        self.dirty = true;
        Ok(pick)
    }

    /// Writes the cache back when it changed (atomically: a temporary file, then a rename).
    pub fn save(&mut self) {
        let (Some(path), true) = (&self.path, self.dirty) else {
            return;
        };
        let write = || -> std::io::Result<()> {
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir)?;
            }
            let tmp = path.with_extension(format!("json.{}.tmp", std::process::id()));
            let text = serde_json::to_string_pretty(&self.map).map_err(std::io::Error::other)?;
            std::fs::write(&tmp, text)?;
            std::fs::rename(&tmp, path)
        };
        match write() {
            Ok(()) => self.dirty = false,
            Err(e) => log::warn!("autotune cache {}: not written: {e}", path.display()),
        }
    }
}
