//! Device loss and GPU errors outside an error scope (docs/reliability.md "Limits and device
//! loss"): an error, never a panic, and the next `Session::load` works. One test, so that
//! destroying the shared device cannot disturb another test of this binary.
//!
//! Real out-of-memory is not provoked: lavapipe allocates GPU memory from the host's, and
//! exhausting it on a shared machine would hurt other processes. An oversized buffer made
//! outside any error scope reaches the same path (wgpu's uncaptured-error handler, whose
//! default panics) that an out-of-memory in such a place takes.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

use bevrt::internals::gpu::Context;
use bevrt::onnx::npy;
use bevrt::session::{Session, SessionOptions};
use bevrt::tensor::Tensor;

fn model() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/golden/unet_tiny.onnx")
}

fn inputs(s: &Session) -> HashMap<String, Tensor> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/golden/unet_tiny");
    s.inputs()
        .iter()
        .map(|i| {
            let t = npy::read(&dir.join(format!("{}.npy", i.name)), false)
                .unwrap_or_else(|e| panic!("{}: {e}", i.name))
                .to_tensor();
            (i.name.clone(), t)
        })
        .collect()
}

fn bits(out: &HashMap<String, Tensor>) -> Vec<(String, Vec<u32>)> {
    let mut v: Vec<(String, Vec<u32>)> = out
        .iter()
        .map(|(k, t)| (k.clone(), t.data.iter().map(|x| x.to_bits()).collect()))
        .collect();
    v.sort();
    v
}

#[test]
fn uncaptured_errors_and_device_loss_are_errors_and_the_next_load_works() {
    // 1. An error outside any error scope (here: a buffer over the device's limit) is reported
    //    by the next run as an error, once; the session and the device go on working.
    let ctx = Arc::new(Context::new().expect("adapter"));
    let opts = SessionOptions {
        context: Some(ctx.clone()),
        ..Default::default()
    };
    let mut s = Session::load_with(model(), &opts).expect("load");
    let x = inputs(&s);
    let want = bits(&s.run(&x).expect("run"));
    let _too_big = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("over the limit"),
        size: ctx.limits.max_buffer_size.saturating_add(1 << 20),
        usage: wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    let e = s.run(&x).expect_err("the uncaptured error").to_string();
    assert!(e.contains("GPU validation error"), "{e}");
    assert_eq!(bits(&s.run(&x).expect("run after the error")), want);
    assert!(ctx.lost().is_none());

    // 2. Device loss on the shared context: the session's runs fail, the next load makes a new
    //    device and gives the same outputs.
    let shared = Context::shared().expect("shared");
    let mut s = Session::load(model()).expect("load on the shared context");
    assert!(Arc::ptr_eq(s.context(), &shared));
    assert_eq!(bits(&s.run(&x).expect("run")), want);
    shared.device.destroy();
    let e = s
        .run(&x)
        .expect_err("a run on the destroyed device")
        .to_string();
    assert!(e.contains("lost") || e.contains("GPU"), "{e}");
    let e = s.run(&x).expect_err("and the next").to_string();
    assert!(e.contains("lost"), "{e}");
    let mut again = Session::load(model()).expect("the next load");
    assert!(!Arc::ptr_eq(again.context(), &shared), "a new device");
    assert_eq!(bits(&again.run(&x).expect("run on the new device")), want);
}
