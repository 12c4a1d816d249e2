//! Using bevrt as an inference backend from Rust: load a model, inspect its inputs and
//! outputs, run it with named tensors, read the outputs; then the no-copy loop for repeated
//! runs (inputs written in place, outputs read into reused buffers).
//!
//! `cargo run --release --example backend -- tests/fixtures/onnx/conv_relu_fused/model.onnx`

use std::collections::HashMap;

use bevrt::session::Session;
use bevrt::tensor::Tensor;

fn main() -> bevrt::Result<()> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "tests/fixtures/onnx/conv_relu_fused/model.onnx".into());
    let mut session = Session::load(&path)?;
    for i in session.inputs() {
        println!("input  {} {:?}", i.name, i.shape);
    }
    for o in session.outputs() {
        println!("output {} {:?}", o.name, o.shape);
    }
    // One call: named inputs in, named outputs out.
    let inputs: HashMap<String, Tensor> = session
        .inputs()
        .iter()
        .map(|i| {
            let n: usize = i.shape.iter().product();
            (
                i.name.clone(),
                Tensor::new(
                    i.shape.clone(),
                    (0..n).map(|k| (k % 7) as f32 * 0.25).collect(),
                )
                .expect("shape"),
            )
        })
        .collect();
    let outputs = session.run(&inputs)?;
    for (name, t) in &outputs {
        println!(
            "{name}: {:?}, first values {:?}",
            t.shape,
            &t.data[..t.data.len().min(4)]
        );
    }
    // Repeated runs: no GPU allocation, no pipeline creation, output buffers reused.
    let mut out = Tensor {
        shape: vec![],
        data: vec![],
    };
    for _ in 0..3 {
        for (name, t) in &inputs {
            session.set_input(name, t)?;
        }
        session.execute()?;
        session.read_output_into(0, &mut out)?;
    }
    println!(
        "after 3 more runs: {:?}",
        &out.data[..out.data.len().min(4)]
    );
    Ok(())
}
