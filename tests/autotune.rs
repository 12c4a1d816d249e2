//! The kernel-variant autotune: choices recorded per adapter and op signature in the on-disk
//! cache, honoured on the next compile, and a bad cache file ignored rather than fatal.
mod common;
use std::path::PathBuf;

use bevrt::internals::gpu::autotune::TuneCache;
use bevrt::internals::graph::plan::Plan;
use bevrt::onnx::{self, ImportOptions};
use bevrt::session::{optimize, SessionOptions};
use common::*;

fn golden_graph() -> bevrt::internals::graph::ir::Graph {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/golden/unet_tiny.onnx"
    );
    let model = onnx::load(std::path::Path::new(path), &ImportOptions::default()).unwrap();
    optimize(model, &SessionOptions::default()).unwrap().0
}

fn temp_cache(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("bevrt-autotune-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir.join("autotune.json")
}

fn conv_kernels(plan: &Plan) -> Vec<String> {
    plan.dispatches()
        .iter()
        .filter(|d| d.label.starts_with("Conv "))
        .map(|d| d.label.split(' ').nth(1).unwrap_or("").to_string())
        .collect()
}

#[test]
fn choices_are_recorded_and_honoured() {
    let ctx = ctx();
    let g = golden_graph();
    let path = temp_cache("record");
    let mut cache = TuneCache::open(Some(path.clone()));
    assert!(cache.is_empty());
    Plan::compile_with(&ctx, &g, Some(&mut cache)).unwrap();
    cache.save();
    let n = cache.len();
    assert!(n > 0, "the golden U-Net has convs with several kernels");
    let text = std::fs::read_to_string(&path).unwrap();
    let map: std::collections::BTreeMap<String, String> = serde_json::from_str(&text).unwrap();
    assert_eq!(map.len(), n);
    for (key, v) in &map {
        assert!(key.starts_with(&ctx.describe()), "{key}");
        // One of the key's own candidates (which one wins is the adapter's: on one host the 1x1
        // kernel, on another the product).
        let names = key.rsplit(" | ").next().unwrap();
        assert!(names.split(" / ").any(|n| n == v), "{key}: {v}");
    }
    // Force each signature's last candidate (never the op's first choice): the next compile
    // must use it there.
    let forced: std::collections::BTreeMap<String, String> = map
        .keys()
        .map(|k| {
            let names = k.rsplit(" | ").next().unwrap();
            (k.clone(), names.rsplit(" / ").next().unwrap().to_string())
        })
        .collect();
    std::fs::write(&path, serde_json::to_string(&forced).unwrap()).unwrap();
    let mut cache = TuneCache::open(Some(path.clone()));
    let plan = Plan::compile_with(&ctx, &g, Some(&mut cache)).unwrap();
    let kernels = conv_kernels(&plan);
    assert!(
        kernels.iter().any(|k| forced.values().any(|v| v == k)),
        "{kernels:?}"
    );
    assert!(
        !kernels
            .iter()
            .any(|k| k == "K3sg" || k == "K3s2sg" || k == "K1sg"),
        "{kernels:?}"
    );
    assert_eq!(cache.len(), n, "nothing new to measure");
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

#[test]
fn a_malformed_cache_file_is_replaced() {
    let ctx = ctx();
    let g = golden_graph();
    let path = temp_cache("malformed");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(&path, "{ not json").unwrap();
    let mut cache = TuneCache::open(Some(path.clone()));
    assert!(cache.is_empty());
    Plan::compile_with(&ctx, &g, Some(&mut cache)).unwrap();
    cache.save();
    let again = TuneCache::open(Some(path.clone()));
    assert_eq!(again.len(), cache.len());
    assert!(!again.is_empty());
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

#[test]
fn a_spent_budget_takes_first_choices_and_records_nothing() {
    let ctx = ctx();
    let g = golden_graph();
    let path = temp_cache("budget");
    let mut cache =
        TuneCache::open(Some(path.clone())).with_budget(Some(std::time::Duration::ZERO));
    let plan = Plan::compile_with(&ctx, &g, Some(&mut cache)).unwrap();
    assert!(cache.is_empty(), "nothing timed");
    assert!(
        cache.skipped() > 0,
        "the golden U-Net has convs with several kernels"
    );
    // Untuned, each op takes its first choice: the kernels of a compile without autotune.
    let untuned = Plan::compile(&ctx, &g).unwrap();
    assert_eq!(conv_kernels(&plan), conv_kernels(&untuned));
    cache.save();
    assert!(!path.exists(), "an unchanged cache is not written");
}
