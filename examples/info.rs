//! Prints the GPU adapter the runtime picks (name, device type, backend), its limits and features.
//! `cargo run --release --example info`

fn main() {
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
        "max uniform buffer binding: {} bytes",
        ctx.limits.max_uniform_buffer_binding_size
    );
    println!(
        "max invocations per workgroup: {}",
        ctx.limits.max_compute_invocations_per_workgroup
    );
    println!("features: {:?}", ctx.features);
}
