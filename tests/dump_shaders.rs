//! Seeing the WGSL a model runs: with a dump folder set (`Context::dump_shaders_to`, or
//! `BEVRT_DUMP_SHADERS=DIR` when the context is created), loading a model writes one composed
//! shader per distinct source, named after the shader; each validates with naga and is the text
//! `bevrt::all_shaders` lists under that name.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use bevrt::internals::gpu::Context;
use bevrt::session::{Session, SessionOptions};

/// tests/fixtures/onnx/NAME/model.onnx.
fn fixture(name: &str) -> PathBuf {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/onnx");
    [root, name, "model.onnx"].iter().collect()
}

/// A dump folder of this process that does not exist yet (the dump creates it).
fn fresh_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bevrt_dump_{tag}_{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    d
}

/// Loads `model` on `ctx` and returns the dumped files (stem -> text).
fn load_and_read(ctx: Arc<Context>, model: &str, dir: &Path) -> BTreeMap<String, String> {
    let opts = SessionOptions {
        context: Some(ctx),
        ..Default::default()
    };
    Session::load_with(fixture(model), &opts).expect("load");
    std::fs::read_dir(dir)
        .expect("the dump folder exists")
        .map(|e| {
            let path = e.expect("entry").path();
            assert_eq!(path.extension().and_then(|e| e.to_str()), Some("wgsl"));
            let stem = path.file_stem().unwrap().to_str().unwrap().to_string();
            (stem, std::fs::read_to_string(&path).expect("read"))
        })
        .collect()
}

/// Every file is a valid composed shader of `bevrt::all_shaders`, one named `prefix*` among them.
fn check(files: &BTreeMap<String, String>, prefix: &str) {
    assert!(
        files.keys().any(|k| k.starts_with(prefix)),
        "no {prefix}*.wgsl among {:?}",
        files.keys()
    );
    let all: BTreeMap<&str, &str> = bevrt::all_shaders()
        .iter()
        .map(|s| (s.name, s.source))
        .collect();
    for (name, text) in files {
        assert_eq!(all.get(name.as_str()), Some(&text.as_str()), "{name}.wgsl");
        let module = naga::front::wgsl::parse_str(text)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(text)));
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::all(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(text)));
    }
}

#[test]
fn loading_a_model_dumps_the_composed_shaders_it_uses() {
    // The environment variable, read when a context is created (one test in this file, so no
    // other thread reads the environment meanwhile).
    let env_dir = fresh_dir("env");
    std::env::set_var("BEVRT_DUMP_SHADERS", &env_dir);
    let ctx = Arc::new(Context::new().expect("adapter"));
    std::env::remove_var("BEVRT_DUMP_SHADERS");
    let files = load_and_read(ctx, "conv_add_relu_fused", &env_dir);
    check(&files, "conv2d");

    // The call, on a context that has compiled shaders already: those are written too.
    let ctx = Arc::new(Context::new().expect("adapter"));
    let opts = SessionOptions {
        context: Some(ctx.clone()),
        ..Default::default()
    };
    Session::load_with(fixture("softmax_axis1"), &opts).expect("load");
    let dir = fresh_dir("call");
    ctx.dump_shaders_to(&dir).expect("dump");
    let files = load_and_read(ctx, "conv_add_relu_fused", &dir);
    check(&files, "softmax");
    check(&files, "conv2d");
    let _ = std::fs::remove_dir_all(&env_dir);
    let _ = std::fs::remove_dir_all(&dir);
}
