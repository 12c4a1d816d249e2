//! One error type for the crate. Every variant says *what* went wrong and *where*
//! (file, key, node, tensor, camera), so a user can act on it without a debugger.

use std::path::PathBuf;

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("no GPU adapter found: {0}")]
    NoAdapter(String),

    #[error("GPU error: {0}")]
    Gpu(String),

    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// A configuration file (rig YAML, palette CSV, class map) with a bad or missing key.
    #[error("{file}: key `{key}`: {msg}")]
    Config {
        file: PathBuf,
        key: String,
        msg: String,
    },

    /// A data file (image, label, .npy) that cannot be used.
    #[error("{file}: {msg}")]
    Data { file: PathBuf, msg: String },

    /// A tensor handed to an op has the wrong shape or the op's attributes do not fit it.
    #[error("{op}: tensor `{tensor}`: expected {expected}, got {got}")]
    Shape {
        op: String,
        tensor: String,
        expected: String,
        got: String,
    },

    /// A problem with one ONNX node.
    #[error("ONNX node `{node}` ({op}): {msg}")]
    Onnx {
        node: String,
        op: String,
        msg: String,
    },

    /// Every unsupported op / attribute / dtype of a model, found at load time.
    #[error("model uses what this runtime does not support:\n  {}", .items.join("\n  "))]
    Unsupported { items: Vec<String> },

    /// Anything else the caller got wrong, with the name of what was wrong.
    #[error("{what}: {msg}")]
    Invalid { what: String, msg: String },
}

impl Error {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
    pub fn invalid(what: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Invalid {
            what: what.into(),
            msg: msg.into(),
        }
    }
    pub fn shape(
        op: impl Into<String>,
        tensor: impl Into<String>,
        expected: impl Into<String>,
        got: impl Into<String>,
    ) -> Self {
        Error::Shape {
            op: op.into(),
            tensor: tensor.into(),
            expected: expected.into(),
            got: got.into(),
        }
    }
    pub fn data(file: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Error::Data {
            file: file.into(),
            msg: msg.into(),
        }
    }
    pub fn onnx(node: impl Into<String>, op: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Onnx {
            node: node.into(),
            op: op.into(),
            msg: msg.into(),
        }
    }
}
