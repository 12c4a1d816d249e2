//! The onnx package's node conformance cases for the supported ops (tests/fixtures/onnx_node,
//! copied by training/make_onnx_fixtures.py). Float inputs are fed at run time; integer inputs
//! (shapes, axes, indices) are bound as constants at load time, since this runtime needs static
//! shapes. Prints pass counts per op; every case not in `LEFT_OUT` must pass. The left-out
//! cases and their reasons are also listed in docs/onnx.md.

mod onnx_common;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use bevrt::internals::graph::ir::Data;
use bevrt::onnx::import::{declared_input_types, parameter_inputs, tensor_from_bytes};
use bevrt::onnx::proto::data_type;
use bevrt::session::{Session, SessionOptions};

/// Cases left out, with the reason (kept in sync with docs/onnx.md).
const LEFT_OUT: &[(&str, &str)] = &[
    ("test_averagepool_2d_ceil_last_window_starts_on_pad", "the stored reference is rounded to 4 decimals (0.2841); ours and onnxruntime give 0.2840444, 2e-4 relative off the rounded value"),
    ("test_batchnorm_epsilon_training_mode", "training_mode=1 (batch statistics); this is an inference runtime"),
    ("test_batchnorm_example_training_mode", "training_mode=1 (batch statistics); this is an inference runtime"),
    ("test_celu_bfloat16", "bfloat16 tensors (the importer reads float32, float16 and float64 data)"),
    ("test_convtranspose_3d", "3-D transposed convolution; the kernels are 2-D (1-D runs as 2-D)"),
    ("test_gridsample_volumetric_bilinear_align_corners_0", "5-D (volumetric) GridSample; the warp kernel samples 2-D maps"),
    ("test_gridsample_volumetric_bilinear_align_corners_1", "5-D (volumetric) GridSample; the warp kernel samples 2-D maps"),
    ("test_gridsample_volumetric_nearest_align_corners_0", "5-D (volumetric) GridSample; the warp kernel samples 2-D maps"),
    ("test_gridsample_volumetric_nearest_align_corners_1", "5-D (volumetric) GridSample; the warp kernel samples 2-D maps"),
    ("test_onehot_with_bfloat16_values", "bfloat16 tensors (the importer reads float32, float16 and float64 data)"),
    ("test_maxpool_2d_uint8", "uint8 tensors (the runtime computes in float32)"),
    ("test_maxpool_with_argmax_2d_precomputed_pads", "the int64 Indices output of MaxPool"),
    ("test_maxpool_with_argmax_2d_precomputed_strides", "the int64 Indices output of MaxPool (storage_order=1)"),
    ("test_pow_types_int32_float32", "integer tensors computed at run time"),
    ("test_pow_types_int64_float32", "integer tensors computed at run time"),
    ("test_reduce_max_empty_set_bool", "bool tensors are held as int64, whose maximum over an empty set is the int64 minimum, not false"),
    ("test_resize_downsample_scales_cubic_antialias", "antialias=1"),
    ("test_resize_downsample_scales_linear_antialias", "antialias=1"),
    ("test_resize_downsample_sizes_cubic_antialias", "antialias=1"),
    ("test_resize_downsample_sizes_linear_antialias", "antialias=1"),
    // Comparison and logic ops, CastLike, Einsum.
    ("test_and_bcast3v1d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_and_bcast3v2d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_and_bcast4v2d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_and_bcast4v3d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_and_bcast4v4d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_or_bcast3v1d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_or_bcast3v2d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_or_bcast4v2d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_or_bcast4v3d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_or_bcast4v4d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_xor_bcast3v1d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_xor_bcast3v2d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_xor_bcast4v2d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_xor_bcast4v3d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_xor_bcast4v4d", "opset 7 (the runtime takes opset 11 and later; And / Or / Xor are unchanged since, tests/ops_logic.rs runs them at opset 13)"),
    ("test_not_2d", "opset 1 (the runtime takes opset 11 and later; Not is unchanged since, tests/ops_logic.rs runs it at opset 13)"),
    ("test_not_3d", "opset 1 (the runtime takes opset 11 and later; Not is unchanged since, tests/ops_logic.rs runs it at opset 13)"),
    ("test_not_4d", "opset 1 (the runtime takes opset 11 and later; Not is unchanged since, tests/ops_logic.rs runs it at opset 13)"),
    ("test_castlike_DOUBLE_to_FLOAT16", "a float16 result: float16 computes in float32 here and the cast does not round to half precision (scripts/onnx_conformance.py compares float16 at float16 precision and passes it)"),
    ("test_castlike_FLOAT_to_FLOAT16", "a float16 result: float16 computes in float32 here and the cast does not round to half precision (scripts/onnx_conformance.py compares float16 at float16 precision and passes it)"),
    ("test_einsum_batch_matmul_bfloat16", "bfloat16 tensors (the importer reads float32, float16 and float64 data)"),
    ("test_einsum_sum_bfloat16", "bfloat16 tensors (the importer reads float32, float16 and float64 data)"),
    ("test_einsum_transpose_bfloat16", "bfloat16 tensors (the importer reads float32, float16 and float64 data)"),
    ("test_equal_string", "string tensors"),
    ("test_equal_string_broadcast", "string tensors"),
];

fn op_of(case: &str) -> String {
    const OPS: &[&str] = &[
        "convtranspose",
        "conv",
        "leakyrelu",
        "relu",
        "clip",
        "add",
        "sub",
        "mul",
        "div",
        "pow",
        "sqrt",
        "erf",
        "gelu",
        "sigmoid",
        "tanh",
        "concat",
        "split",
        "slice",
        "gather",
        "shape",
        "constant",
        "identity",
        "reshape",
        "transpose",
        "flatten",
        "squeeze",
        "unsqueeze",
        "expand",
        "maxpool",
        "averagepool",
        "globalaveragepool",
        "batchnorm",
        "matmul",
        "gemm",
        "softmax",
        "layer_normalization",
        "reduce_mean",
        "gridsample",
        "resize",
        "argmax",
        "hardsigmoid",
        "hardswish",
        "prelu",
        "elu",
        "selu",
        "celu",
        "softplus",
        "softsign",
        "mish",
        "neg",
        "abs",
        "exp",
        "log",
        "reciprocal",
        "floor",
        "ceil",
        "round",
        "sign",
        "sin",
        "cos",
        "min",
        "max",
        "mean",
        "sum",
        "mod",
        "equal",
        "less",
        "less_equal",
        "greater",
        "greater_equal",
        "not",
        "and",
        "or",
        "xor",
        "where",
        "castlike",
        "einsum",
        "pad",
        "constant_pad",
        "edge_pad",
        "reflect_pad",
        "wrap_pad",
        "tile",
        "depthtospace",
        "spacetodepth",
        "tril",
        "triu",
        "gather_elements",
        "scatternd",
        "scatter_elements",
        "onehot",
        "top_k",
        "reduce_sum",
        "reduce_sum_square",
        "reduce_max",
        "reduce_min",
        "reduce_prod",
        "reduce_l1",
        "reduce_l2",
        "reduce_log_sum",
        "reduce_log_sum_exp",
        "argmin",
        "logsoftmax",
        "cumsum",
        "instancenorm",
        "group_normalization",
        "lpnormalization",
    ];
    let base = case.trim_start_matches("test_");
    OPS.iter()
        .filter(|o| base == **o || base.starts_with(&format!("{o}_")))
        .max_by_key(|o| o.len())
        .map(|s| s.to_string())
        .unwrap_or_default()
}

fn run_case(dir: &Path) -> Result<(), String> {
    let bytes = std::fs::read(dir.join("model.onnx")).map_err(|e| e.to_string())?;
    let types = declared_input_types(&bytes).map_err(|e| e.to_string())?;
    let params = parameter_inputs(&bytes).map_err(|e| e.to_string())?;
    let ds = dir.join("test_data_set_0");
    let mut opts = SessionOptions::default();
    let mut feeds = HashMap::new();
    for (k, (name, ty)) in types.iter().enumerate() {
        let p = ds.join(format!("input_{k}.pb"));
        let t = tensor_from_bytes(
            &std::fs::read(&p).map_err(|e| e.to_string())?,
            &p.display().to_string(),
        )
        .map_err(|e| e.to_string())?;
        if *ty == data_type::FLOAT && !params.contains(name) {
            opts.import
                .input_shapes
                .insert(name.clone(), t.shape.clone());
            feeds.insert(name.clone(), t.to_tensor());
        } else {
            opts.import.constant_inputs.insert(name.clone(), t);
        }
    }
    let mut s = Session::from_bytes_with(&bytes, &opts).map_err(|e| e.to_string())?;
    let out = s.run(&feeds).map_err(|e| e.to_string())?;
    for (k, info) in s.outputs().iter().enumerate() {
        let p = ds.join(format!("output_{k}.pb"));
        let want = tensor_from_bytes(&std::fs::read(&p).map_err(|e| e.to_string())?, "output")
            .map_err(|e| e.to_string())?;
        let got = &out[&info.name];
        if got.shape != want.shape {
            return Err(format!(
                "output {k}: shape {:?}, expected {:?}",
                got.shape, want.shape
            ));
        }
        match &want.data {
            Data::I64(v) => {
                let w: Vec<f32> = v.iter().map(|&x| x as f32).collect();
                if got.data != w {
                    return Err(format!("output {k}: integer values differ"));
                }
            }
            Data::F32(w) => {
                onnx_common::close(&got.data, w).map_err(|e| format!("output {k}: {e}"))?
            }
        }
    }
    Ok(())
}

#[test]
fn onnx_node_conformance() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/onnx_node");
    let mut dirs: Vec<_> = std::fs::read_dir(&root)
        .expect("onnx_node fixtures")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    dirs.sort();
    assert!(
        dirs.len() > 200,
        "expected the copied conformance cases, found {}",
        dirs.len()
    );
    let left_out: HashMap<&str, &str> = LEFT_OUT.iter().copied().collect();
    let mut per_op: BTreeMap<String, (usize, usize, usize)> = BTreeMap::new();
    let mut failed = Vec::new();
    for d in &dirs {
        let name = d
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        let e = per_op.entry(op_of(&name)).or_default();
        if let Some(why) = left_out.get(name.as_str()) {
            e.2 += 1;
            println!("skip {name}: {why}");
            continue;
        }
        e.1 += 1;
        match std::panic::catch_unwind(|| run_case(d)).unwrap_or_else(|_| Err("panicked".into())) {
            Ok(()) => e.0 += 1,
            Err(err) => {
                println!("FAIL {name}: {}", err.replace('\n', " | "));
                failed.push(name);
            }
        }
    }
    println!("{:<22} {:>6} {:>6} {:>9}", "op", "pass", "run", "left out");
    for (op, (p, r, s)) in &per_op {
        println!("{op:<22} {p:>6} {r:>6} {s:>9}");
    }
    let (p, r): (usize, usize) = per_op.values().fold((0, 0), |a, v| (a.0 + v.0, a.1 + v.1));
    println!("total: {p} of {r} pass, {} left out", LEFT_OUT.len());
    assert!(
        failed.is_empty(),
        "{} conformance cases fail: {failed:?}",
        failed.len()
    );
}
