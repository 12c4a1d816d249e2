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
//! Cold start: a load spends at most a time budget on tuning ([`TuneCache::with_budget`]; the
//! session's is [`budget_from_env`], `BEVRT_AUTOTUNE_BUDGET_MS`, default
//! [`DEFAULT_BUDGET_MS`]; none on a machine's first load, [`first_load`]). Once it is spent,
//! the remaining signatures take the op's first
//! choice without timing and are not recorded, so each later load tunes a few more until the
//! cache holds them all. Within one signature, a candidate more than [`PRUNE`] times slower
//! than the best after the first round is not timed again (it cannot win).
//!
//! Every variant is tested against the CPU twin, so any choice is correct; a choice can differ
//! between machines (or after the cache is deleted), which changes float rounding only.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::error::Result;
use crate::gpu::{Context, Dispatch};

/// Timed rounds (each runs every candidate once, after one untimed run each); per candidate
/// the minimum is kept.
const ROUNDS: usize = 5;
/// The kernels' generation, part of every key: bumped when a candidate's kernel changes (g2:
/// the 2-D subgroup tile `matmul_sg2d` under every shared-B product, the im2col convs'
/// included), so that choices timed against the old kernels are timed again instead of kept.
pub const GENERATION: &str = "g2";
/// How much faster than the op's first choice another kernel must measure to replace it.
const MARGIN: f64 = 0.1;
/// After the first timed round, candidates slower than the best by more than this factor
/// drop out of the later rounds.
pub const PRUNE: f64 = 1.5;
/// The session's tuning budget per load, milliseconds (`BEVRT_AUTOTUNE_BUDGET_MS`).
pub const DEFAULT_BUDGET_MS: u64 = 1500;

pub struct TuneCache {
    path: Option<PathBuf>,
    map: BTreeMap<String, String>,
    dirty: bool,
    /// Time this cache may spend preparing and timing candidates (None: unlimited).
    budget: Option<Duration>,
    spent: Duration,
    /// Signatures left untuned because the budget was spent.
    skipped: usize,
    /// This is a machine's first load ([`first_load`]): it tunes nothing and writes the file.
    first: bool,
}

/// The tuning budget from `BEVRT_AUTOTUNE_BUDGET_MS` (milliseconds; `none` = unlimited),
/// else [`DEFAULT_BUDGET_MS`].
pub fn budget_from_env() -> Option<Duration> {
    match std::env::var("BEVRT_AUTOTUNE_BUDGET_MS") {
        Ok(v) if v.trim().eq_ignore_ascii_case("none") => None,
        Ok(v) => match v.trim().parse::<u64>() {
            Ok(ms) => Some(Duration::from_millis(ms)),
            Err(_) => {
                log::warn!("BEVRT_AUTOTUNE_BUDGET_MS={v}: not a number of milliseconds; using {DEFAULT_BUDGET_MS}");
                Some(Duration::from_millis(DEFAULT_BUDGET_MS))
            }
        },
        Err(_) => Some(Duration::from_millis(DEFAULT_BUDGET_MS)),
    }
}

/// True for a machine's first load: no cache file at `path` yet and no budget set in the
/// environment. That load tunes nothing (each op's first choice): the driver then compiles
/// every kernel the network runs for the first time, and the candidates' compiles would come on
/// top (1.5 s of a 10 s first load, measured: docs/performance.md "Session 9"). It writes the
/// file, so the loads after it tune within the budget.
pub fn first_load(path: Option<&std::path::Path>) -> bool {
    path.is_some_and(|p| !p.exists()) && std::env::var_os("BEVRT_AUTOTUNE_BUDGET_MS").is_none()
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
            budget: None,
            spent: Duration::ZERO,
            skipped: 0,
            first: false,
        }
    }

    /// Makes this a machine's first load ([`first_load`]): no budget, and the file is written
    /// by `save` even with nothing recorded, so the next load knows it is not the first.
    pub fn as_first_load(mut self) -> TuneCache {
        self.budget = Some(Duration::ZERO);
        self.dirty = true;
        self.first = true;
        self
    }

    /// True when this load tunes nothing because it is the machine's first.
    pub fn is_first_load(&self) -> bool {
        self.first
    }

    /// Limits the time this cache spends tuning (None: unlimited, the default of `open`).
    pub fn with_budget(mut self, budget: Option<Duration>) -> TuneCache {
        self.budget = budget;
        self
    }

    /// True while there is budget left for another signature.
    pub fn budget_left(&self) -> bool {
        self.budget.is_none_or(|b| self.spent < b)
    }

    /// Counts time spent tuning (preparing candidates and timing them).
    pub fn spend(&mut self, t: Duration) {
        self.spent += t;
    }

    /// Time spent tuning so far.
    pub fn spent(&self) -> Duration {
        self.spent
    }

    /// Notes a signature left untuned (budget spent).
    pub fn skip(&mut self) {
        self.skipped += 1;
    }

    /// Signatures left untuned because the budget was spent.
    pub fn skipped(&self) -> usize {
        self.skipped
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
        let mut live = vec![true; candidates.len()];
        for round in 0..ROUNDS {
            for (i, &(_, dispatches)) in candidates.iter().enumerate() {
                if !live[i] {
                    continue;
                }
                let start = Instant::now();
                ctx.run(dispatches)?;
                best[i] = best[i].min(start.elapsed().as_secs_f64());
            }
            if round == 0 {
                let fastest = best.iter().copied().fold(f64::INFINITY, f64::min);
                for (i, l) in live.iter_mut().enumerate() {
                    // The first choice stays: it is what the others are compared against.
                    *l = i == 0 || best[i] <= fastest * PRUNE;
                }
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
