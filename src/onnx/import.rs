//! ModelProto -> graph IR. Decodes the protobuf, checks the opset, reads initializers (raw_data,
//! typed fields, external data files next to the model, a safetensors override), maps every
//! node to a typed `Op` and collects *every* unsupported op / attribute / dtype before failing.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use prost::Message;

use crate::error::{Error, Result};
use crate::graph::ir::*;
use crate::onnx::proto::{self, attribute_type as at, data_type as dt};

/// The oldest default-domain opset the importer accepts.
pub const MIN_OPSET: i64 = 11;

/// What the caller can add to a model at load time.
#[derive(Clone, Debug, Default)]
pub struct ImportOptions {
    /// Shapes for graph inputs whose declared shape has symbolic or missing dims (or to
    /// override a declared one).
    pub input_shapes: HashMap<String, Vec<usize>>,
    /// Graph inputs bound to fixed values: they become constants and are folded (e.g. int64
    /// shape or index inputs).
    pub constant_inputs: HashMap<String, HostTensor>,
    /// A safetensors file whose tensors replace (or supply) initializers of the same name.
    pub weights: Option<PathBuf>,
}

/// An imported model: the IR plus what the file said about itself.
#[derive(Debug)]
pub struct Model {
    pub graph: Graph,
    pub opset: i64,
    pub producer: String,
}

/// Reads and imports an .onnx file (external data is looked up next to it).
pub fn load(path: &Path, opts: &ImportOptions) -> Result<Model> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let dir = path.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    import_bytes(&bytes, Some(&dir), &path.display().to_string(), opts)
}

/// Imports model bytes; `dir` is where external data files live (None: external data is an error).
pub fn import_bytes(
    bytes: &[u8],
    dir: Option<&Path>,
    what: &str,
    opts: &ImportOptions,
) -> Result<Model> {
    let model = proto::ModelProto::decode(bytes).map_err(|e| {
        Error::data(
            what,
            format!("not an ONNX model (protobuf decode failed: {e})"),
        )
    })?;
    let graph = model
        .graph
        .as_ref()
        .ok_or_else(|| Error::data(what, "not an ONNX model: it has no graph"))?;
    if graph.node.is_empty() && graph.output.is_empty() {
        return Err(Error::data(
            what,
            "not an ONNX model: the graph has no nodes and no outputs",
        ));
    }
    let mut opset = None;
    for o in &model.opset_import {
        if o.domain.is_empty() || o.domain == "ai.onnx" {
            opset = Some(o.version);
        }
    }
    let opset = match opset {
        Some(v) if v >= MIN_OPSET => v,
        Some(v) => {
            return Err(Error::Unsupported {
                items: vec![format!("{what}: default-domain opset {v}; this runtime needs opset {MIN_OPSET} or later (re-export with opset_version >= {MIN_OPSET})")],
            })
        }
        // IR without opset_import means opset 1.
        None => return Err(Error::Unsupported { items: vec![format!("{what}: the model declares no default-domain opset")] }),
    };
    let mut imp = Importer {
        g: Graph::default(),
        names: HashMap::new(),
        issues: Vec::new(),
        opset,
    };
    imp.graph(graph, dir, opts)?;
    if !imp.issues.is_empty() {
        return Err(Error::Unsupported { items: imp.issues });
    }
    Ok(Model {
        graph: imp.g,
        opset,
        producer: format!("{} {}", model.producer_name, model.producer_version)
            .trim()
            .to_string(),
    })
}

struct Importer {
    g: Graph,
    names: HashMap<String, ValueId>,
    issues: Vec<String>,
    opset: i64,
}

fn dtype_of(t: i32) -> Option<DType> {
    match t {
        dt::FLOAT | dt::DOUBLE | dt::FLOAT16 => Some(DType::F32),
        dt::INT64
        | dt::INT32
        | dt::INT16
        | dt::INT8
        | dt::UINT8
        | dt::UINT16
        | dt::UINT32
        | dt::UINT64
        | dt::BOOL => Some(DType::I64),
        _ => None,
    }
}

impl Importer {
    fn graph(
        &mut self,
        gp: &proto::GraphProto,
        dir: Option<&Path>,
        opts: &ImportOptions,
    ) -> Result<()> {
        // Initializers (a safetensors file may replace or supply them).
        let mut overrides = match &opts.weights {
            Some(p) => read_safetensors(p)?,
            None => HashMap::new(),
        };
        for t in &gp.initializer {
            let host = match overrides.remove(&t.name) {
                Some(h) => {
                    let declared: Vec<usize> = t.dims.iter().map(|&d| d.max(0) as usize).collect();
                    if h.shape != declared {
                        return Err(Error::shape(
                            "safetensors weights",
                            &t.name,
                            format!("{declared:?} (the model's initializer)"),
                            format!("{:?}", h.shape),
                        ));
                    }
                    h
                }
                None => match tensor_from_proto(t, dir) {
                    Ok(h) => h,
                    Err(TensorIssue::Unsupported(m)) => {
                        self.issues.push(format!("initializer `{}`: {m}", t.name));
                        continue;
                    }
                    Err(TensorIssue::Bad(e)) => return Err(e),
                },
            };
            let id = self.g.add_const(&t.name, host);
            self.names.insert(t.name.clone(), id);
        }
        // Graph inputs (those that are also initializers keep the initializer, as ONNX IR < 4
        // models list weights as inputs).
        for vi in &gp.input {
            if self.names.contains_key(&vi.name) {
                continue;
            }
            if let Some(h) = overrides.remove(&vi.name) {
                let id = self.g.add_const(&vi.name, h);
                self.names.insert(vi.name.clone(), id);
                continue;
            }
            if let Some(h) = opts.constant_inputs.get(&vi.name) {
                let id = self.g.add_const(&vi.name, h.clone());
                self.names.insert(vi.name.clone(), id);
                continue;
            }
            let tt = vi.r#type.as_ref().and_then(|t| t.tensor_type.as_ref());
            let Some(tt) = tt else {
                self.issues.push(format!("graph input `{}`: not a tensor (sequence, map or optional types are unsupported)", vi.name));
                continue;
            };
            let dtype = match tt.elem_type {
                dt::FLOAT => DType::F32,
                dt::INT64 | dt::INT32 => DType::I64,
                other => {
                    self.issues.push(format!("graph input `{}`: dtype {} (supported: float32; int64/int32 for constant inputs)", vi.name, dt::name(other)));
                    continue;
                }
            };
            let mut declared = Vec::new();
            let mut symbolic = Vec::new();
            for d in tt.shape.as_ref().map(|s| s.dim.as_slice()).unwrap_or(&[]) {
                match &d.value {
                    Some(proto::DimValue::DimValue(v)) if *v >= 0 => {
                        declared.push(Some(*v as usize))
                    }
                    Some(proto::DimValue::DimParam(p)) => {
                        symbolic.push(p.clone());
                        declared.push(None);
                    }
                    _ => {
                        symbolic.push("?".into());
                        declared.push(None);
                    }
                }
            }
            let show = |d: &[Option<usize>]| {
                let v: Vec<String> = d
                    .iter()
                    .map(|x| x.map(|v| v.to_string()).unwrap_or_else(|| "?".into()))
                    .collect();
                format!("[{}]", v.join(", "))
            };
            let shape = match opts.input_shapes.get(&vi.name) {
                // A given shape fills symbolic dims; it must agree with every static one.
                Some(s) => {
                    let fits = tt.shape.is_none()
                        || (s.len() == declared.len()
                            && s.iter()
                                .zip(&declared)
                                .all(|(a, b)| b.is_none_or(|b| b == *a)));
                    if !fits {
                        return Err(Error::shape(
                            "model input",
                            &vi.name,
                            show(&declared),
                            format!("{s:?}"),
                        ));
                    }
                    s.clone()
                }
                None => {
                    if tt.shape.is_none() || !symbolic.is_empty() {
                        return Err(Error::invalid(
                            format!("graph input `{}`", vi.name),
                            format!(
                                "its shape is not static ({}); give it at load time (run_onnx takes it from the --input file, the library from SessionOptions::import.input_shapes)",
                                if tt.shape.is_none() { "no shape declared".to_string() } else { format!("{} with symbolic dims {symbolic:?}", show(&declared)) }
                            ),
                        ));
                    }
                    declared.iter().map(|d| d.unwrap_or(0)).collect()
                }
            };
            let id = self.g.add_value(&vi.name, dtype);
            self.g.values[id].shape = shape;
            self.g.values[id].known = true;
            self.g.inputs.push(id);
            self.names.insert(vi.name.clone(), id);
        }
        for name in overrides.keys() {
            log::warn!(
                "safetensors tensor `{name}` matches no initializer or input of the model; ignored"
            );
        }
        for (i, n) in gp.node.iter().enumerate() {
            self.node(n, i, dir)?;
        }
        for vi in &gp.output {
            match self.names.get(&vi.name) {
                Some(&id) => {
                    self.g.outputs.push(id);
                    self.g.output_names.push(vi.name.clone());
                }
                None => {
                    return Err(Error::invalid(
                        format!("graph output `{}`", vi.name),
                        "is produced by no node, input or initializer",
                    ))
                }
            }
        }
        Ok(())
    }

    fn node(&mut self, n: &proto::NodeProto, index: usize, dir: Option<&Path>) -> Result<()> {
        let name = if n.name.is_empty() {
            format!("{}_{index}", n.op_type)
        } else {
            n.name.clone()
        };
        let mut inputs = Vec::new();
        for i in &n.input {
            if i.is_empty() {
                inputs.push(None);
                continue;
            }
            match self.names.get(i) {
                Some(&id) => inputs.push(Some(id)),
                None => {
                    return Err(Error::onnx(&name, &n.op_type, format!("input `{i}` is not produced by an earlier node, a graph input or an initializer (missing initializer, or nodes out of order)")))
                }
            }
        }
        let attrs = Attrs {
            map: n.attribute.iter().map(|a| (a.name.as_str(), a)).collect(),
        };
        let issues_before = self.issues.len();
        let op = if !(n.domain.is_empty() || n.domain == "ai.onnx") {
            self.issues.push(format!(
                "node `{name}` ({}): domain `{}` is not supported",
                n.op_type, n.domain
            ));
            None
        } else {
            self.op(n, &name, &attrs, &inputs, dir)
        };
        for a in &n.attribute {
            if !a.ref_attr_name.is_empty() {
                self.issues.push(format!(
                    "node `{name}` ({}): attribute `{}` refers to a function attribute",
                    n.op_type, a.name
                ));
            }
        }
        // Constant nodes become constant values directly.
        if n.op_type == "Constant" {
            if let (Some(out), true) = (n.output.first(), self.issues.len() == issues_before) {
                if let Some(t) = constant_value(&attrs, dir) {
                    match t {
                        Ok(h) => {
                            let id = self.g.add_const(out, h);
                            self.names.insert(out.clone(), id);
                        }
                        Err(TensorIssue::Unsupported(m)) => {
                            self.issues.push(format!("node `{name}` (Constant): {m}"))
                        }
                        Err(TensorIssue::Bad(e)) => return Err(e),
                    }
                }
            }
            return Ok(());
        }
        let mut outputs = Vec::new();
        for (k, o) in n.output.iter().enumerate() {
            if o.is_empty() {
                continue;
            }
            let dtype = match (&op, k) {
                (Some(Op::ArgMax { .. } | Op::Shape { .. }), _) => DType::I64,
                _ => DType::F32, // refined by shape inference
            };
            let id = self.g.add_value(o, dtype);
            self.names.insert(o.clone(), id);
            outputs.push((k, id));
        }
        if let Some(op) = op {
            // Optional extra outputs the runtime does not produce.
            let max_out = match &op {
                Op::Split { .. } => usize::MAX,
                Op::LayerNorm { .. } => 3,
                _ => 1,
            };
            if let Some((k, _)) = outputs.iter().find(|(k, _)| *k >= max_out) {
                self.issues.push(format!("node `{name}` ({}): output {k} (`{}`) is not supported; only the first output is produced", n.op_type, n.output[*k]));
            }
            let outputs = outputs.into_iter().map(|(_, id)| id).collect();
            self.g.nodes.push(Node {
                name,
                op,
                inputs,
                outputs,
            });
        }
        Ok(())
    }

    fn unsupported(&mut self, node: &str, op: &str, msg: String) {
        self.issues.push(format!("node `{node}` ({op}): {msg}"));
    }

    fn window(&mut self, name: &str, op: &str, a: &Attrs) -> Window {
        let auto_pad = match a.string("auto_pad").as_deref() {
            None | Some("NOTSET") => AutoPad::NotSet,
            Some("SAME_UPPER") => AutoPad::SameUpper,
            Some("SAME_LOWER") => AutoPad::SameLower,
            Some("VALID") => AutoPad::Valid,
            Some(o) => {
                self.unsupported(name, op, format!("auto_pad `{o}`"));
                AutoPad::NotSet
            }
        };
        let us = |v: Option<Vec<i64>>| {
            v.unwrap_or_default()
                .into_iter()
                .map(|x| x.max(0) as usize)
                .collect::<Vec<_>>()
        };
        Window {
            kernel_shape: us(a.ints("kernel_shape")),
            strides: us(a.ints("strides")),
            pads: us(a.ints("pads")),
            dilations: us(a.ints("dilations")),
            auto_pad,
        }
    }

    fn op(
        &mut self,
        n: &proto::NodeProto,
        name: &str,
        a: &Attrs,
        inputs: &[Option<ValueId>],
        dir: Option<&Path>,
    ) -> Option<Op> {
        let t = n.op_type.as_str();
        let op = match t {
            "Conv" => Op::Conv {
                w: self.window(name, t, a),
                group: a.int("group", 1).max(1) as usize,
                epi: Epilogue::default(),
            },
            "ConvTranspose" => Op::ConvTranspose {
                w: self.window(name, t, a),
                group: a.int("group", 1).max(1) as usize,
                output_padding: a
                    .ints("output_padding")
                    .unwrap_or_default()
                    .into_iter()
                    .map(|x| x.max(0) as usize)
                    .collect(),
                output_shape: a
                    .ints("output_shape")
                    .unwrap_or_default()
                    .into_iter()
                    .map(|x| x.max(0) as usize)
                    .collect(),
            },
            "Relu" => Op::Unary(Unary::Relu),
            "LeakyRelu" => Op::Unary(Unary::LeakyRelu(a.float("alpha", 0.01))),
            // min/max are inputs since opset 11; shape inference reads them.
            "Clip" => Op::Unary(Unary::Clip(f32::NEG_INFINITY, f32::INFINITY)),
            "Sqrt" => Op::Unary(Unary::Sqrt),
            "Erf" => Op::Unary(Unary::Erf),
            "Sigmoid" => Op::Unary(Unary::Sigmoid),
            "Tanh" => Op::Unary(Unary::Tanh),
            "Gelu" => match a.string("approximate").as_deref() {
                None | Some("none") => Op::Unary(Unary::Gelu { tanh: false }),
                Some("tanh") => Op::Unary(Unary::Gelu { tanh: true }),
                Some(o) => return self.bad(name, t, format!("approximate `{o}`")),
            },
            "Add" => Op::Binary(Binary::Add),
            "Sub" => Op::Binary(Binary::Sub),
            "Mul" => Op::Binary(Binary::Mul),
            "Div" => Op::Binary(Binary::Div),
            "Pow" => Op::Binary(Binary::Pow),
            "Concat" => Op::Concat {
                axis: a.int("axis", 0),
            },
            "Split" => Op::Split {
                axis: a.int("axis", 0),
                split: a
                    .ints("split")
                    .unwrap_or_default()
                    .into_iter()
                    .map(|x| x.max(0) as usize)
                    .collect(),
                num_outputs: n.output.len(),
            },
            "Slice" => Op::Slice {
                starts: vec![],
                ends: vec![],
                axes: vec![],
                steps: vec![],
            },
            "Gather" => Op::Gather {
                axis: a.int("axis", 0),
            },
            "Shape" => Op::Shape {
                start: a.int("start", 0),
                end: a.get("end").map(|x| x.i),
            },
            "Identity" => Op::Identity,
            "Reshape" => Op::Reshape {
                allowzero: a.int("allowzero", 0) != 0,
            },
            "Transpose" => Op::Transpose {
                perm: a
                    .ints("perm")
                    .unwrap_or_default()
                    .into_iter()
                    .map(|x| x.max(0) as usize)
                    .collect(),
            },
            "Flatten" => Op::Flatten {
                axis: a.int("axis", 1),
            },
            "Squeeze" => Op::Squeeze {
                axes: a.ints("axes"),
            },
            "Unsqueeze" => Op::Unsqueeze {
                axes: a.ints("axes"),
            },
            "Expand" => Op::Expand,
            "MaxPool" => {
                let so = a.int("storage_order", 0);
                Op::MaxPool {
                    w: self.window(name, t, a),
                    ceil_mode: a.int("ceil_mode", 0) != 0,
                    storage_order: so,
                }
            }
            "AveragePool" => Op::AveragePool {
                w: self.window(name, t, a),
                ceil_mode: a.int("ceil_mode", 0) != 0,
                count_include_pad: a.int("count_include_pad", 0) != 0,
            },
            "GlobalAveragePool" => Op::GlobalAveragePool,
            "BatchNormalization" => {
                if a.int("training_mode", 0) != 0 {
                    return self.bad(
                        name,
                        t,
                        "training_mode=1 (only inference is supported)".into(),
                    );
                }
                Op::BatchNorm {
                    epsilon: a.float("epsilon", 1e-5),
                }
            }
            "MatMul" => Op::MatMul,
            "Gemm" => Op::Gemm {
                alpha: a.float("alpha", 1.0),
                beta: a.float("beta", 1.0),
                trans_a: a.int("transA", 0) != 0,
                trans_b: a.int("transB", 0) != 0,
            },
            "Softmax" => {
                let axis = a.int("axis", if self.opset >= 13 { -1 } else { 1 });
                Op::Softmax {
                    axis,
                    legacy: self.opset < 13,
                }
            }
            "LayerNormalization" => {
                if let Some(st) = a.get("stash_type") {
                    if st.i != 1 {
                        self.unsupported(
                            name,
                            t,
                            format!("stash_type {} (only 1 = float32)", st.i),
                        );
                    }
                }
                Op::LayerNorm {
                    axis: a.int("axis", -1),
                    epsilon: a.float("epsilon", 1e-5),
                }
            }
            "ReduceMean" => Op::ReduceMean {
                axes: a.ints("axes"),
                keepdims: a.int("keepdims", 1) != 0,
                noop_with_empty_axes: a.int("noop_with_empty_axes", 0) != 0,
            },
            "GridSample" => {
                let mode = match a.string("mode").as_deref() {
                    None | Some("bilinear") | Some("linear") => 0,
                    Some("nearest") => 1,
                    Some("bicubic") | Some("cubic") => 2,
                    Some(o) => {
                        return self.bad(
                            name,
                            t,
                            format!(
                                "mode `{o}` (supported: bilinear/linear, nearest, bicubic/cubic)"
                            ),
                        )
                    }
                };
                let padding = match a.string("padding_mode").as_deref() {
                    None | Some("zeros") => GridPadding::Zeros,
                    Some("border") => GridPadding::Border,
                    Some("reflection") => GridPadding::Reflection,
                    Some(o) => return self.bad(name, t, format!("padding_mode `{o}`")),
                };
                Op::GridSample {
                    mode,
                    padding,
                    align_corners: a.int("align_corners", 0) != 0,
                }
            }
            "Resize" => {
                let mode = match a.string("mode").as_deref() {
                    None | Some("nearest") => ResizeMode::Nearest,
                    Some("linear") => ResizeMode::Linear,
                    Some("cubic") => ResizeMode::Cubic,
                    Some(o) => {
                        return self.bad(
                            name,
                            t,
                            format!("mode `{o}` (supported: nearest, linear, cubic)"),
                        )
                    }
                };
                let coord = match a.string("coordinate_transformation_mode").as_deref() {
                    None | Some("half_pixel") => CoordMode::HalfPixel,
                    Some("half_pixel_symmetric") => CoordMode::HalfPixelSymmetric,
                    Some("pytorch_half_pixel") => CoordMode::PytorchHalfPixel,
                    Some("align_corners") => CoordMode::AlignCorners,
                    Some("asymmetric") => CoordMode::Asymmetric,
                    Some("tf_crop_and_resize") => CoordMode::TfCropAndResize,
                    Some(o) => {
                        return self.bad(name, t, format!("coordinate_transformation_mode `{o}`"))
                    }
                };
                let nearest = match a.string("nearest_mode").as_deref() {
                    None | Some("round_prefer_floor") => NearestMode::RoundPreferFloor,
                    Some("round_prefer_ceil") => NearestMode::RoundPreferCeil,
                    Some("floor") => NearestMode::Floor,
                    Some("ceil") => NearestMode::Ceil,
                    Some(o) => return self.bad(name, t, format!("nearest_mode `{o}`")),
                };
                let antialias = a.int("antialias", 0) != 0;
                if antialias {
                    self.unsupported(name, t, "antialias=1".into());
                }
                let policy = a
                    .string("keep_aspect_ratio_policy")
                    .unwrap_or_else(|| "stretch".into());
                if !["stretch", "not_larger", "not_smaller"].contains(&policy.as_str()) {
                    self.unsupported(name, t, format!("keep_aspect_ratio_policy `{policy}`"));
                }
                Op::Resize(Box::new(ResizeAttrs {
                    mode,
                    coord,
                    nearest,
                    exclude_outside: a.int("exclude_outside", 0) != 0,
                    cubic_coeff_a: a.float("cubic_coeff_a", -0.75),
                    extrapolation_value: a.float("extrapolation_value", 0.0),
                    antialias,
                    axes: a.ints("axes"),
                    keep_aspect_ratio_policy: policy,
                    scales: vec![],
                    roi: vec![],
                }))
            }
            "ArgMax" => Op::ArgMax {
                axis: a.int("axis", 0),
                keepdims: a.int("keepdims", 1) != 0,
                select_last_index: a.int("select_last_index", 0) != 0,
            },
            "Cast" => match dtype_of(a.int("to", 0) as i32) {
                Some(to) => Op::Cast { to },
                None => {
                    return self.bad(
                        name,
                        t,
                        format!("cast to {}", dt::name(a.int("to", 0) as i32)),
                    )
                }
            },
            "ConstantOfShape" => {
                let value = match a.get("value").and_then(|v| v.t.as_ref()) {
                    None => HostTensor::f32(vec![1], vec![0.0]),
                    Some(tp) => match tensor_from_proto(tp, dir) {
                        Ok(h) => h,
                        Err(TensorIssue::Unsupported(m)) => return self.bad(name, t, m),
                        Err(TensorIssue::Bad(e)) => return self.bad(name, t, e.to_string()),
                    },
                };
                Op::ConstantOfShape { value }
            }
            "Equal" => Op::Equal,
            "Where" => Op::Where,
            "Range" => Op::Range,
            "Constant" => {
                if constant_value(a, dir).is_none() {
                    return self.bad(name, t, "no value / value_float(s) / value_int(s) attribute (sparse and string constants are unsupported)".into());
                }
                Op::Identity
            }
            _ => return self.bad(name, t, "op type is not supported".into()),
        };
        let _ = inputs;
        if let Op::MaxPool { storage_order, .. } = &op {
            if *storage_order != 0 && n.output.len() > 1 {
                self.unsupported(name, t, "storage_order=1 with the Indices output".into());
            }
        }
        Some(op)
    }

    fn bad(&mut self, name: &str, op: &str, msg: String) -> Option<Op> {
        self.unsupported(name, op, msg);
        None
    }
}

struct Attrs<'a> {
    map: HashMap<&'a str, &'a proto::AttributeProto>,
}

impl<'a> Attrs<'a> {
    fn get(&self, k: &str) -> Option<&'a proto::AttributeProto> {
        self.map.get(k).copied()
    }
    fn int(&self, k: &str, d: i64) -> i64 {
        self.get(k).map(|a| a.i).unwrap_or(d)
    }
    fn float(&self, k: &str, d: f32) -> f32 {
        self.get(k).map(|a| a.f).unwrap_or(d)
    }
    fn ints(&self, k: &str) -> Option<Vec<i64>> {
        self.get(k).map(|a| a.ints.clone())
    }
    fn string(&self, k: &str) -> Option<String> {
        self.get(k)
            .map(|a| String::from_utf8_lossy(&a.s).into_owned())
    }
}

enum TensorIssue {
    Unsupported(String),
    Bad(Error),
}

fn constant_value(a: &Attrs, dir: Option<&Path>) -> Option<Result<HostTensor, TensorIssue>> {
    if let Some(v) = a.get("value") {
        if v.r#type == at::TENSOR || v.t.is_some() {
            return v.t.as_ref().map(|t| tensor_from_proto(t, dir));
        }
    }
    if let Some(v) = a.get("value_float") {
        return Some(Ok(HostTensor::f32(vec![], vec![v.f])));
    }
    if let Some(v) = a.get("value_floats") {
        return Some(Ok(HostTensor::f32(vec![v.floats.len()], v.floats.clone())));
    }
    if let Some(v) = a.get("value_int") {
        return Some(Ok(HostTensor::i64(vec![], vec![v.i])));
    }
    if let Some(v) = a.get("value_ints") {
        return Some(Ok(HostTensor::i64(vec![v.ints.len()], v.ints.clone())));
    }
    None
}

/// Decodes a TensorProto (raw_data, typed fields or external data) into a host tensor:
/// floating types become f32, integer and bool types i64.
fn tensor_from_proto(
    t: &proto::TensorProto,
    dir: Option<&Path>,
) -> Result<HostTensor, TensorIssue> {
    let name = &t.name;
    if t.dims.iter().any(|&d| d < 0) {
        return Err(TensorIssue::Bad(Error::invalid(
            format!("tensor `{name}`"),
            format!("negative dimension in {:?}", t.dims),
        )));
    }
    let shape: Vec<usize> = t.dims.iter().map(|&d| d as usize).collect();
    let n: usize = shape.iter().product();
    let external;
    let raw: &[u8] = if t.data_location == proto::DATA_LOCATION_EXTERNAL {
        external = read_external(t, dir).map_err(TensorIssue::Bad)?;
        &external
    } else {
        &t.raw_data
    };
    let bad_len = |got: usize, what: &str| {
        TensorIssue::Bad(Error::invalid(
            format!("tensor `{name}`"),
            format!("shape {shape:?} needs {n} values, {what} holds {got}"),
        ))
    };
    let use_raw = !raw.is_empty() || t.data_location == proto::DATA_LOCATION_EXTERNAL;
    macro_rules! from_raw {
        ($ty:ty, $size:expr, $conv:expr) => {{
            if raw.len() != n * $size {
                return Err(bad_len(raw.len() / $size, "raw_data"));
            }
            raw.chunks_exact($size)
                .map(|c| $conv(<$ty>::from_le_bytes(c.try_into().unwrap_or_default())))
                .collect::<Vec<_>>()
        }};
    }
    let check = |len: usize, what: &str| {
        if len == n {
            Ok(())
        } else {
            Err(bad_len(len, what))
        }
    };
    let data = match t.data_type {
        dt::FLOAT => Data::F32(if use_raw {
            from_raw!(f32, 4, |x: f32| x)
        } else {
            check(t.float_data.len(), "float_data")?;
            t.float_data.clone()
        }),
        dt::DOUBLE => Data::F32(if use_raw {
            from_raw!(f64, 8, |x: f64| x as f32)
        } else {
            check(t.double_data.len(), "double_data")?;
            t.double_data.iter().map(|&x| x as f32).collect()
        }),
        dt::FLOAT16 => Data::F32(if use_raw {
            from_raw!(u16, 2, f16_to_f32)
        } else {
            check(t.int32_data.len(), "int32_data")?;
            t.int32_data.iter().map(|&x| f16_to_f32(x as u16)).collect()
        }),
        dt::INT64 => Data::I64(if use_raw {
            from_raw!(i64, 8, |x: i64| x)
        } else {
            check(t.int64_data.len(), "int64_data")?;
            t.int64_data.clone()
        }),
        dt::INT32 | dt::INT16 | dt::INT8 | dt::UINT8 | dt::UINT16 | dt::BOOL => {
            Data::I64(if use_raw {
                match t.data_type {
                    dt::INT32 => from_raw!(i32, 4, |x: i32| x as i64),
                    dt::INT16 => from_raw!(i16, 2, |x: i16| x as i64),
                    dt::UINT16 => from_raw!(u16, 2, |x: u16| x as i64),
                    dt::INT8 => from_raw!(i8, 1, |x: i8| x as i64),
                    _ => from_raw!(u8, 1, |x: u8| x as i64),
                }
            } else {
                check(t.int32_data.len(), "int32_data")?;
                t.int32_data.iter().map(|&x| x as i64).collect()
            })
        }
        dt::UINT32 | dt::UINT64 => Data::I64(if use_raw {
            if t.data_type == dt::UINT32 {
                from_raw!(u32, 4, |x: u32| x as i64)
            } else {
                from_raw!(u64, 8, |x: u64| x as i64)
            }
        } else {
            check(t.uint64_data.len(), "uint64_data")?;
            t.uint64_data.iter().map(|&x| x as i64).collect()
        }),
        other => {
            return Err(TensorIssue::Unsupported(format!(
                "dtype {}",
                dt::name(other)
            )))
        }
    };
    Ok(HostTensor { shape, data })
}

fn f16_to_f32(h: u16) -> f32 {
    let s = ((h >> 15) & 1) as u32;
    let e = ((h >> 10) & 0x1f) as u32;
    let m = (h & 0x3ff) as u32;
    let bits = if e == 0 {
        if m == 0 {
            s << 31
        } else {
            // Subnormal: normalise.
            let mut e = 127 - 15 + 1;
            let mut m = m;
            while m & 0x400 == 0 {
                m <<= 1;
                e -= 1;
            }
            (s << 31) | ((e as u32) << 23) | ((m & 0x3ff) << 13)
        }
    } else if e == 31 {
        (s << 31) | (0xff << 23) | (m << 13)
    } else {
        (s << 31) | ((e + 127 - 15) << 23) | (m << 13)
    };
    f32::from_bits(bits)
}

/// Reads a tensor's bytes from its external data file (location, offset, length).
fn read_external(t: &proto::TensorProto, dir: Option<&Path>) -> Result<Vec<u8>> {
    let what = format!("tensor `{}` (external data)", t.name);
    let get = |k: &str| {
        t.external_data
            .iter()
            .find(|e| e.key == k)
            .map(|e| e.value.clone())
    };
    let location = get("location").ok_or_else(|| Error::invalid(&what, "no `location` entry"))?;
    let dir = dir.ok_or_else(|| Error::invalid(&what, "the model was loaded from bytes, so external data files cannot be found; load it from its path"))?;
    let rel = Path::new(&location);
    if rel.is_absolute()
        || rel
            .components()
            .any(|c| matches!(c, std::path::Component::ParentDir))
    {
        return Err(Error::invalid(
            &what,
            format!("location `{location}` must be a relative path inside the model's folder"),
        ));
    }
    let path = dir.join(rel);
    let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
    let parse = |k: &str| -> Result<Option<usize>> {
        get(k)
            .map(|v| {
                v.parse::<usize>()
                    .map_err(|_| Error::invalid(&what, format!("`{k}` = `{v}` is not a number")))
            })
            .transpose()
    };
    let offset = parse("offset")?.unwrap_or(0);
    let length = parse("length")?.unwrap_or(bytes.len().saturating_sub(offset));
    let end = offset.checked_add(length).filter(|&e| e <= bytes.len()).ok_or_else(|| {
        Error::data(&path, format!("{what}: offset {offset} + length {length} is past the end of the file ({} bytes)", bytes.len()))
    })?;
    Ok(bytes[offset..end].to_vec())
}

/// Reads every tensor of a safetensors file as a host tensor.
pub fn read_safetensors(path: &Path) -> Result<HashMap<String, HostTensor>> {
    use safetensors::Dtype as D;
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| Error::data(path, format!("not a safetensors file: {e}")))?;
    let mut out = HashMap::new();
    for (name, view) in st.iter() {
        let raw = view.data();
        let shape = view.shape().to_vec();
        let data = match view.dtype() {
            D::F32 => Data::F32(
                raw.chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
            ),
            D::F64 => Data::F32(
                raw.chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap_or_default()) as f32)
                    .collect(),
            ),
            D::F16 => Data::F32(
                raw.chunks_exact(2)
                    .map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]])))
                    .collect(),
            ),
            D::I64 => Data::I64(
                raw.chunks_exact(8)
                    .map(|c| i64::from_le_bytes(c.try_into().unwrap_or_default()))
                    .collect(),
            ),
            D::I32 => Data::I64(
                raw.chunks_exact(4)
                    .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64)
                    .collect(),
            ),
            other => {
                return Err(Error::data(
                    path,
                    format!(
                    "tensor `{name}`: dtype {other:?} is not supported (float32/64/16, int64/32)"
                ),
                ))
            }
        };
        out.insert(name.to_string(), HostTensor { shape, data });
    }
    Ok(out)
}

/// Decodes a serialized TensorProto (the onnx backend tests' `.pb` files) into a host tensor.
pub fn tensor_from_bytes(bytes: &[u8], what: &str) -> Result<HostTensor> {
    let t = proto::TensorProto::decode(bytes)
        .map_err(|e| Error::data(what, format!("not a TensorProto: {e}")))?;
    match tensor_from_proto(&t, None) {
        Ok(h) => Ok(h),
        Err(TensorIssue::Unsupported(m)) => Err(Error::data(what, m)),
        Err(TensorIssue::Bad(e)) => Err(e),
    }
}

/// The data type declared for each graph input of a model (ONNX enum values), by name.
pub fn declared_input_types(bytes: &[u8]) -> Result<Vec<(String, i32)>> {
    let m = proto::ModelProto::decode(bytes)
        .map_err(|e| Error::data("model", format!("not an ONNX model: {e}")))?;
    let g = m.graph.unwrap_or_default();
    let inits: std::collections::HashSet<&str> =
        g.initializer.iter().map(|t| t.name.as_str()).collect();
    Ok(g.input
        .iter()
        .filter(|i| !inits.contains(i.name.as_str()))
        .map(|i| {
            (
                i.name.clone(),
                i.r#type
                    .as_ref()
                    .and_then(|t| t.tensor_type.as_ref())
                    .map(|t| t.elem_type)
                    .unwrap_or(0),
            )
        })
        .collect())
}

/// Graph inputs that a node reads in a parameter slot (Clip bounds, Resize roi/scales/sizes,
/// Reshape/Expand shapes, Slice/Split/Squeeze/Unsqueeze/ReduceMean axes and sizes, Gather
/// indices): this runtime needs those constant, so a caller binds them with
/// `ImportOptions::constant_inputs` (the conformance harness does).
pub fn parameter_inputs(bytes: &[u8]) -> Result<std::collections::HashSet<String>> {
    let m = proto::ModelProto::decode(bytes)
        .map_err(|e| Error::data("model", format!("not an ONNX model: {e}")))?;
    let g = m.graph.unwrap_or_default();
    let mut out = std::collections::HashSet::new();
    for n in &g.node {
        let slots: &[usize] = match n.op_type.as_str() {
            "Clip" => &[1, 2],
            "Resize" => &[1, 2, 3],
            "Reshape" | "Expand" | "Split" | "Squeeze" | "Unsqueeze" | "ReduceMean" | "Gather" => {
                &[1]
            }
            "Slice" => &[1, 2, 3, 4],
            "ConstantOfShape" => &[0],
            _ => &[],
        };
        for &k in slots {
            if let Some(name) = n.input.get(k).filter(|s| !s.is_empty()) {
                out.insert(name.clone());
            }
        }
    }
    Ok(out)
}
