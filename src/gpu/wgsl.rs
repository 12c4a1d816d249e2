//! WGSL composition: a shader is a source text (a file under `shaders/`, compiled in with
//! `include_str!`, or the output of a Rust generator) whose `#include "NAME"` lines are
//! replaced by shared parts, once per shader name, before wgpu sees it.
//!
//! Parts are either files under `shaders/common/` (`#include "common/epilogue.wgsl"`) or
//! definitions the caller hands over (`ops::wgsl_parts`): uniform blocks declared with
//! [`wgsl_struct!`](crate::wgsl_struct) (`#include "ConvParams"`: the Rust struct and its WGSL
//! twin come from one definition), with host constants such as the conv weight-slot count
//! written into them. An unknown name becomes a line that naga rejects with the name in its
//! message, so a broken include fails the shader tests and `Context::pipeline` (an error, not a
//! panic). Composition runs once per shader name (the result is cached for the life of the
//! process); the pipeline cache keys on that name.

use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};

/// A composed WGSL shader: its name (the pipeline cache's and dumps' key; distinct per source)
/// and its final text, with every include resolved.
#[derive(Clone, Copy, Debug)]
pub struct Shader {
    /// The file stem under `shaders/` (`conv2d_direct`) or the generated variant's name.
    pub name: &'static str,
    pub source: &'static str,
}

/// The shared parts under `shaders/common/`, by include name.
const COMMON: &[(&str, &str)] = &[
    (
        "common/epilogue.wgsl",
        include_str!("../../shaders/common/epilogue.wgsl"),
    ),
    (
        "common/erf.wgsl",
        include_str!("../../shaders/common/erf.wgsl"),
    ),
    (
        "common/unary_fns.wgsl",
        include_str!("../../shaders/common/unary_fns.wgsl"),
    ),
    (
        "common/binary_fns.wgsl",
        include_str!("../../shaders/common/binary_fns.wgsl"),
    ),
    (
        "common/grid.wgsl",
        include_str!("../../shaders/common/grid.wgsl"),
    ),
    (
        "common/token_attention.wgsl",
        include_str!("../../shaders/common/token_attention.wgsl"),
    ),
    (
        "common/matmul.wgsl",
        include_str!("../../shaders/common/matmul.wgsl"),
    ),
    (
        "common/conv.wgsl",
        include_str!("../../shaders/common/conv.wgsl"),
    ),
    (
        "common/conv_direct.wgsl",
        include_str!("../../shaders/common/conv_direct.wgsl"),
    ),
    (
        "common/online_softmax.wgsl",
        include_str!("../../shaders/common/online_softmax.wgsl"),
    ),
    (
        "common/elements.wgsl",
        include_str!("../../shaders/common/elements.wgsl"),
    ),
    (
        "common/offsets.wgsl",
        include_str!("../../shaders/common/offsets.wgsl"),
    ),
    (
        "common/rows.wgsl",
        include_str!("../../shaders/common/rows.wgsl"),
    ),
    (
        "common/conv_k3.wgsl",
        include_str!("../../shaders/common/conv_k3.wgsl"),
    ),
];

/// The include names of the shared files (for the shader tests).
pub fn common_parts() -> impl Iterator<Item = &'static str> {
    COMMON.iter().map(|(n, _)| *n)
}

/// Replaces each `#include "NAME"` line of `src` by the part NAME: first from `defs` (the
/// caller's Rust-made parts), else from the shared files; parts may include further parts
/// (each at most once per shader, so two parts can share a third).
pub fn compose(src: &str, defs: &[(&str, String)]) -> String {
    let mut out = String::with_capacity(src.len() + 1024);
    let mut seen = Vec::new();
    expand(src, defs, &mut seen, &mut out, 0);
    out
}

fn expand<'a>(
    src: &'a str,
    defs: &'a [(&str, String)],
    seen: &mut Vec<&'a str>,
    out: &mut String,
    depth: usize,
) {
    for line in src.split_inclusive('\n') {
        let Some(name) = include_name(line) else {
            out.push_str(line);
            continue;
        };
        if seen.contains(&name) {
            continue;
        }
        let part = defs
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| t.as_str())
            .or_else(|| COMMON.iter().find(|(n, _)| *n == name).map(|(_, t)| *t));
        match part {
            // Depth bound: a part that includes itself through others stops here.
            Some(text) if depth < 8 => {
                seen.push(name);
                expand(text, defs, seen, out, depth + 1);
                if !out.ends_with('\n') {
                    out.push('\n');
                }
            }
            _ => out.push_str(&format!("unresolved_include \"{name}\";\n")),
        }
    }
}

/// NAME of a line `#include "NAME"` (leading and trailing white space allowed).
fn include_name(line: &str) -> Option<&str> {
    let rest = line.trim().strip_prefix("#include")?.trim();
    rest.strip_prefix('"')?.strip_suffix('"')
}

/// Composed sources by shader name, each built once and kept for the process (a bounded set:
/// one per shader file or generated variant).
fn cache() -> &'static Mutex<HashMap<&'static str, &'static str>> {
    static CACHE: OnceLock<Mutex<HashMap<&'static str, &'static str>>> = OnceLock::new();
    CACHE.get_or_init(Default::default)
}

impl Shader {
    /// The shader `name` whose text `build` makes (composing it); built on first use only.
    pub fn cached(name: &'static str, build: impl FnOnce() -> String) -> Shader {
        let mut map = cache().lock().unwrap_or_else(|p| p.into_inner());
        let source = *map
            .entry(name)
            .or_insert_with(|| Box::leak(build().into_boxed_str()));
        Shader { name, source }
    }

    /// The shader `name` from `raw` (a file's or a generator's text) with its includes
    /// resolved against `defs` (the Rust-made parts) and the shared files; composed once.
    pub fn composed(
        name: &'static str,
        raw: impl FnOnce() -> String,
        defs: fn() -> Vec<(&'static str, String)>,
    ) -> Shader {
        Shader::cached(name, || compose(&raw(), &defs()))
    }
}

/// A host struct that has a WGSL twin (see [`wgsl_struct!`](crate::wgsl_struct)).
pub trait WgslStruct: bytemuck::Pod {
    /// The struct's name, in Rust and in WGSL.
    const NAME: &'static str;
    /// The WGSL member lines, in the Rust field order.
    fn members() -> String;
    /// `struct NAME { ... }`.
    fn wgsl() -> String {
        format!("struct {} {{\n{}}}\n", Self::NAME, Self::members())
    }
    /// (field, byte offset) of each Rust field, for the layout tests.
    fn offsets() -> Vec<(&'static str, usize)>;
}

/// The WGSL member declaration(s) of a field of this Rust type (only types whose uniform
/// layout matches `#[repr(C)]`; the layout tests compare naga's offsets with Rust's).
pub trait WgslType {
    fn decl(name: &str) -> String;
}

macro_rules! scalar {
    ($($t:ty => $w:literal),*) => {$(
        impl WgslType for $t {
            fn decl(name: &str) -> String {
                format!("    {name}: {},\n", $w)
            }
        }
        /// `[T; 4]` is a vec4, `[T; 4 k]` an array of k vec4s (16-byte stride, as uniform
        /// arrays need), other lengths N separate members name_0 .. name_{N-1} (padding).
        impl<const N: usize> WgslType for [$t; N] {
            fn decl(name: &str) -> String {
                match N {
                    4 => format!("    {name}: vec4<{}>,\n", $w),
                    n if n % 4 == 0 => format!("    {name}: array<vec4<{}>, {}>,\n", $w, n / 4),
                    n => (0..n).map(|i| format!("    {name}_{i}: {},\n", $w)).collect(),
                }
            }
        }
        impl<const N: usize> WgslType for [[$t; 4]; N] {
            fn decl(name: &str) -> String {
                format!("    {name}: array<vec4<{}>, {N}>,\n", $w)
            }
        }
    )*};
}
scalar!(u32 => "u32", i32 => "i32", f32 => "f32");

/// Declares a `#[repr(C)]` Pod uniform struct and its WGSL declaration from one field list,
/// so host and shader layouts cannot drift; shaders take it as `#include "NAME"` (the part
/// list is `ops::wgsl_parts`). A field of another such struct is flattened into its members.
/// The ranked kernels' structs are written as their layout reads: the 16-byte row of scalars
/// on one line, then the per-axis `[_; MAX_RANK]` arrays.
#[macro_export]
macro_rules! wgsl_struct {
    (
        $(#[$meta:meta])*
        $vis:vis struct $name:ident {
            $($(#[doc = $doc:literal])* $fvis:vis $field:ident : $ty:ty),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Clone, Copy, Default, Debug, bytemuck::Pod, bytemuck::Zeroable)]
        $vis struct $name {
            $($(#[doc = $doc])* $fvis $field: $ty),*
        }

        impl $crate::gpu::wgsl::WgslStruct for $name {
            const NAME: &'static str = stringify!($name);
            fn members() -> String {
                let mut s = String::new();
                $(
                    $(s.push_str(&format!("    //{}\n", $doc));)*
                    s.push_str(&<$ty as $crate::gpu::wgsl::WgslType>::decl(stringify!($field)));
                )*
                s
            }
            fn offsets() -> Vec<(&'static str, usize)> {
                vec![$((stringify!($field), std::mem::offset_of!($name, $field))),*]
            }
        }

        impl $crate::gpu::wgsl::WgslType for $name {
            fn decl(_name: &str) -> String {
                <$name as $crate::gpu::wgsl::WgslStruct>::members()
            }
        }
    };
}

/// Lines of generated WGSL (the generators' writer): joined with newlines, one at the end.
#[derive(Default)]
pub struct Lines(Vec<String>);

impl Lines {
    pub fn w(&mut self, line: impl Into<String>) {
        self.0.push(line.into());
    }
    pub fn extend(&mut self, lines: Lines) {
        self.0.extend(lines.0);
    }
    pub fn finish(self) -> String {
        let mut s = self.0.join("\n");
        s.push('\n');
        s
    }
}

/// The generated subgroup kernels' exchange within a lane group: value `name` of lane `src` of
/// the caller's group of `g` lanes (`groups` = 8 / g groups, the caller's index in `grp`), as
/// one expression: subgroupBroadcast needs a constant lane, so one broadcast per group and a
/// select on the group index.
pub(crate) fn group_broadcast(
    name: &str,
    src: usize,
    g: usize,
    groups: usize,
    grp: &str,
) -> String {
    let mut terms = format!("subgroupBroadcast({name}, {src}u)");
    for k in 1..groups {
        terms = format!(
            "select({terms}, subgroupBroadcast({name}, {}u), {grp} == {k}u)",
            k * g + src
        );
    }
    terms
}
