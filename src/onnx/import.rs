//! ModelProto -> graph IR. Decodes the protobuf, checks the opset, reads initializers (raw_data,
//! typed fields, external data files next to the model, a safetensors override), maps every
//! node to a typed `Op` and collects *every* unsupported op / attribute / dtype before failing.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use prost::Message;

use crate::error::{Error, Result};
use crate::graph::ir::*;
use crate::onnx::proto::{self, attribute_type as at, data_type as dt};
use crate::ops::node::{Attributes, OnnxNode};
use std::cell::RefCell;

/// ONNX ops whose output shape depends on the input values; named as such when refused.
const DATA_DEPENDENT_SHAPES: &[&str] = &[
    "NonZero",
    "Unique",
    "Compress",
    "NonMaxSuppression",
    "Loop",
    "If",
    "Scan",
];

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
                // float16 / float64 inputs are converted to float32 on upload.
                dt::FLOAT | dt::FLOAT16 | dt::DOUBLE => DType::F32,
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
            crate::tensor::limited_numel(&shape, &format!("graph input `{}`", vi.name))?;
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
            dir,
        };
        let issues_before = self.issues.len();
        let op = if !(n.domain.is_empty() || n.domain == "ai.onnx") {
            self.issues.push(format!(
                "node `{name}` ({}): domain `{}` is not supported",
                n.op_type, n.domain
            ));
            None
        } else if n.op_type == "Constant" {
            if constant_value(&attrs, dir).is_none() {
                self.unsupported(&name, "Constant", "no value / value_float(s) / value_int(s) attribute (sparse and string constants are unsupported)".into());
            }
            None
        } else {
            self.op(n, &name, &attrs)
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
            let dtype = DType::F32; // set by shape inference
            let id = self.g.add_value(o, dtype);
            self.names.insert(o.clone(), id);
            outputs.push((k, id));
        }
        if let Some(op) = op {
            // Optional extra outputs the runtime does not produce.
            let max_out = op.graph_op().max_outputs();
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

    /// The op of a default-domain node, from the op registry (`ir::Op::from_onnx`); every
    /// issue the op's constructor finds is recorded.
    fn op(&mut self, n: &proto::NodeProto, name: &str, attrs: &Attrs) -> Option<Op> {
        let t = n.op_type.as_str();
        let on = OnnxNode {
            op_type: t,
            opset: self.opset,
            n_outputs: n.output.len(),
            attrs,
            dtype_of: |code| i32::try_from(code).ok().and_then(dtype_of),
            issues: RefCell::new(Vec::new()),
        };
        let op = match Op::from_onnx(&on) {
            None if DATA_DEPENDENT_SHAPES.contains(&t) => Err(
                "op type is not supported: its output shape depends on the input values (the runtime plans every shape before running)".to_string(),
            ),
            None => Err("op type is not supported".to_string()),
            Some(r) => r,
        };
        for m in on.issues.into_inner() {
            self.unsupported(name, t, m);
        }
        match op {
            Ok(op) => Some(op),
            Err(m) => {
                self.unsupported(name, t, m);
                None
            }
        }
    }
}

struct Attrs<'a> {
    map: HashMap<&'a str, &'a proto::AttributeProto>,
    /// Where external data of tensor attributes lives.
    dir: Option<&'a Path>,
}

impl Attributes for Attrs<'_> {
    fn has(&self, k: &str) -> bool {
        self.get(k).is_some()
    }
    fn int(&self, k: &str, d: i64) -> i64 {
        Attrs::int(self, k, d)
    }
    fn float(&self, k: &str, d: f32) -> f32 {
        Attrs::float(self, k, d)
    }
    fn ints(&self, k: &str) -> Option<Vec<i64>> {
        Attrs::ints(self, k)
    }
    fn string(&self, k: &str) -> Option<String> {
        Attrs::string(self, k)
    }
    fn tensor(&self, k: &str) -> Option<std::result::Result<HostTensor, String>> {
        let tp = self.get(k)?.t.as_ref()?;
        Some(tensor_from_proto(tp, self.dir).map_err(|e| match e {
            TensorIssue::Unsupported(m) => m,
            TensorIssue::Bad(e) => e.to_string(),
        }))
    }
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
    // Checked before any data is read: external data would otherwise be allocated by size.
    let n = crate::tensor::limited_numel(&shape, &format!("tensor `{name}`"))
        .map_err(TensorIssue::Bad)?;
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
    let parse = |k: &str| -> Result<Option<usize>> {
        get(k)
            .map(|v| {
                v.parse::<usize>()
                    .map_err(|_| Error::invalid(&what, format!("`{k}` = `{v}` is not a number")))
            })
            .transpose()
    };
    let offset = parse("offset")?.unwrap_or(0);
    // Only this tensor's bytes are read: a model's initializers usually share one file, and
    // reading all of it per tensor made loading quadratic (20 GB read for ConvNeXt-T's 114 MB).
    use std::io::{Read, Seek, SeekFrom};
    let mut file = std::fs::File::open(&path).map_err(|e| Error::io(&path, e))?;
    let size = file.metadata().map_err(|e| Error::io(&path, e))?.len() as usize;
    let length = parse("length")?.unwrap_or(size.saturating_sub(offset));
    offset.checked_add(length).filter(|&e| e <= size).ok_or_else(|| {
        Error::data(&path, format!("{what}: offset {offset} + length {length} is past the end of the file ({size} bytes)"))
    })?;
    let mut bytes = vec![0u8; length];
    file.seek(SeekFrom::Start(offset as u64))
        .and_then(|_| file.read_exact(&mut bytes))
        .map_err(|e| Error::io(&path, e))?;
    Ok(bytes)
}

/// Reads every tensor of a safetensors file as a host tensor.
pub fn read_safetensors(path: &Path) -> Result<HashMap<String, HostTensor>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    safetensors_from_bytes(&bytes, path)
}

/// [`read_safetensors`] on a file's bytes; `path` names it in errors.
pub fn safetensors_from_bytes(bytes: &[u8], path: &Path) -> Result<HashMap<String, HostTensor>> {
    use safetensors::Dtype as D;
    let st = safetensors::SafeTensors::deserialize(bytes)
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

/// A graph input as the model declares it (initializers excluded).
#[derive(Clone, Debug, PartialEq)]
pub struct DeclaredInput {
    pub name: String,
    /// None for a symbolic, missing or negative dim; an empty list when no shape is declared.
    pub dims: Vec<Option<usize>>,
    pub has_shape: bool,
    /// The ONNX element type (`proto::data_type`).
    pub elem_type: i32,
}

/// The graph inputs of a model as declared (no initializers).
pub fn declared_inputs(bytes: &[u8]) -> Result<Vec<DeclaredInput>> {
    let m = proto::ModelProto::decode(bytes)
        .map_err(|e| Error::data("model", format!("not an ONNX model: {e}")))?;
    let g = m.graph.unwrap_or_default();
    let inits: std::collections::HashSet<&str> =
        g.initializer.iter().map(|t| t.name.as_str()).collect();
    Ok(g.input
        .iter()
        .filter(|i| !inits.contains(i.name.as_str()))
        .map(|i| {
            let tt = i.r#type.as_ref().and_then(|t| t.tensor_type.as_ref());
            let shape = tt.and_then(|t| t.shape.as_ref());
            DeclaredInput {
                name: i.name.clone(),
                dims: shape
                    .map(|s| {
                        s.dim
                            .iter()
                            .map(|d| match d.value {
                                Some(proto::DimValue::DimValue(v)) if v >= 0 => Some(v as usize),
                                _ => None,
                            })
                            .collect()
                    })
                    .unwrap_or_default(),
                has_shape: shape.is_some(),
                elem_type: tt.map_or(0, |t| t.elem_type),
            }
        })
        .collect())
}

/// Our dtype for an ONNX element type (floating types compute in f32, integer and bool types
/// are i64 values); None for types the runtime does not take (strings, complex).
pub fn dtype_of_elem(t: i32) -> Option<DType> {
    dtype_of(t)
}

/// The data type declared for each graph input of a model (ONNX enum values), by name.
pub fn declared_input_types(bytes: &[u8]) -> Result<Vec<(String, i32)>> {
    Ok(declared_inputs(bytes)?
        .into_iter()
        .map(|d| (d.name, d.elem_type))
        .collect())
}

/// Graph inputs that a node reads in a host slot (`GraphOp::host_inputs`: Clip bounds, Resize
/// roi/scales/sizes, Reshape/Expand shapes, Slice/Split/Squeeze/Unsqueeze/ReduceMean axes and
/// sizes, Gather indices, ...): a session binds those per value (a plan per distinct value).
pub fn parameter_inputs(bytes: &[u8]) -> Result<std::collections::HashSet<String>> {
    let m = proto::ModelProto::decode(bytes)
        .map_err(|e| Error::data("model", format!("not an ONNX model: {e}")))?;
    let opset = m
        .opset_import
        .iter()
        .find(|o| o.domain.is_empty() || o.domain == "ai.onnx")
        .map_or(MIN_OPSET, |o| o.version);
    let g = m.graph.unwrap_or_default();
    let mut out = std::collections::HashSet::new();
    for n in &g.node {
        let attrs = Attrs {
            map: n.attribute.iter().map(|a| (a.name.as_str(), a)).collect(),
            dir: None,
        };
        let on = OnnxNode {
            op_type: &n.op_type,
            opset,
            n_outputs: n.output.len(),
            attrs: &attrs,
            dtype_of: |code| i32::try_from(code).ok().and_then(dtype_of),
            issues: RefCell::new(Vec::new()),
        };
        let Some(Ok(op)) = Op::from_onnx(&on) else {
            continue;
        };
        for &k in op.graph_op().host_inputs() {
            if let Some(name) = n.input.get(k).filter(|s| !s.is_empty()) {
                out.insert(name.clone());
            }
        }
    }
    Ok(out)
}
