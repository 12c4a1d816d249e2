//! Prints the GPU adapter the runtime picks (name, device type, backend), its limits and features.
//! `cargo run --release --example info` (`-- --ops`: the ONNX op types the importer maps, one
//! per line, and nothing else: scripts/onnx_conformance.py reads it)

fn main() {
    if std::env::args().any(|a| a == "--ops") {
        for name in bevrt::internals::graph::ir::Op::onnx_names() {
            println!("{name}");
        }
        return;
    }
    let ctx = match bevrt::internals::gpu::Context::new() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    println!("adapter: {}", ctx.describe());
    println!("cpu adapter: {}", ctx.is_cpu());
    println!(
        "max storage buffer binding: {} bytes",
        ctx.limits.max_storage_buffer_binding_size
    );
    println!("max buffer: {} bytes", ctx.limits.max_buffer_size);
    println!(
        "storage buffer offset alignment: {} bytes",
        ctx.limits.min_storage_buffer_offset_alignment
    );
    println!(
        "max uniform buffer binding: {} bytes",
        ctx.limits.max_uniform_buffer_binding_size
    );
    println!(
        "max uniform buffers per shader stage: {}",
        ctx.limits.max_uniform_buffers_per_shader_stage
    );
    println!(
        "max invocations per workgroup: {}",
        ctx.limits.max_compute_invocations_per_workgroup
    );
    println!("features: {:?}", ctx.features);
}
