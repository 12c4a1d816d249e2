//! The model zoo (issue 16): random-initialised torchvision models exported by torch.onnx.export
//! as their authors export them, the dynamo exporter at opset 18 and dynamo=False at opset 17:
//! resnet18, mobilenet_v3_small, efficientnet_b0, regnet_y_400mf, convnext_tiny at 64x64,
//! swin_t at 112x112, a 2-layer 64-wide VisionTransformer (vit_b_16's code, smaller config) at
//! 96x96, deeplabv3_mobilenet_v3_large and lraspp_mobilenet_v3_large at 96x96. Each output within
//! 1e-4 relative to max |ref| of onnxruntime's (tests/onnx_common.rs `close`).
//!
//! The fixtures (tests/fixtures/onnx_zoo_models/<model>_<exporter>/, made by
//! training/zoo_fixtures.py) keep their weights out of git: weights.bin is regenerated from
//! weights.json (tests/common/generated.rs, as tests/segformer.rs).

mod common;
mod onnx_common;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use bevrt::session::Session;
use bevrt::Error;
use common::generated::Fixture;

/// "Pad x15, ScatterND x36": the op types of an unsupported-model error's items.
fn unsupported_ops(items: &[String]) -> String {
    let mut ops: BTreeMap<&str, usize> = BTreeMap::new();
    for item in items {
        let op = item
            .split_once(" (")
            .and_then(|(_, rest)| rest.split_once(')'))
            .map_or(item.as_str(), |(op, _)| op);
        *ops.entry(op).or_default() += 1;
    }
    ops.iter()
        .map(|(op, n)| format!("{op} x{n}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn parity(case: &str) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/onnx_zoo_models")
        .join(case);
    let fixture = Fixture::regenerate(&src, case, "training/zoo_fixtures.py");
    let spec = &fixture.spec;
    let mut session = match Session::load(fixture.model()) {
        Ok(s) => s,
        Err(Error::Unsupported { items }) => panic!(
            "{case}: the runtime does not support {} (first: {})",
            unsupported_ops(&items),
            items[0]
        ),
        Err(e) => panic!("{case}: the runtime cannot load this export: {e}"),
    };
    let report = session.report();
    println!(
        "{case}: {} nodes imported -> {} after passes, {} dispatches, fusions {:?}",
        report.nodes_imported, report.nodes_final, report.dispatches, report.fusions
    );
    // Attention fuses whatever the exporter wrote (canonicalisation, then one rule): every
    // Softmax of these models is an attention's.
    let attentions = match case.split_once('_').map_or(case, |c| c.0) {
        "vit" => 2,
        "swin" => 12,
        _ => 0,
    };
    assert_eq!(
        report.fusions.token_attention, attentions,
        "{case}: attention fusions ({:?})",
        report.ops
    );
    if attentions > 0 {
        let left = report.ops.iter().find(|(op, _)| op == "Softmax");
        assert!(left.is_none(), "{case}: Softmax left: {:?}", report.ops);
    }
    let want = fixture.reference();
    let out = session
        .run(&HashMap::from([(spec.input.name.clone(), fixture.input())]))
        .unwrap_or_else(|e| panic!("{case}: run failed: {e}"));
    let got = out.get(&spec.output.name).unwrap_or_else(|| {
        panic!(
            "{case}: no output `{}` (outputs: {:?})",
            spec.output.name,
            out.keys().collect::<Vec<_>>()
        )
    });
    assert_eq!(got.shape, spec.output.shape, "{case}: output shape");
    let scale = want.data.iter().fold(0f32, |m, v| m.max(v.abs()));
    let err = got
        .data
        .iter()
        .zip(&want.data)
        .fold(0f32, |m, (g, w)| m.max((g - w).abs()));
    println!(
        "{case}: max |got - ref| = {err:.3e} = {:.3e} x max |ref| ({scale:.4})",
        err / scale
    );
    onnx_common::close(&got.data, &want.data).unwrap_or_else(|e| panic!("{case}: {e}"));
}

macro_rules! zoo {
    ($($(#[$attr:meta])* $test:ident => $case:literal;)*) => {
        $(
            #[test]
            $(#[$attr])*
            fn $test() {
                parity($case);
            }
        )*
    };
}

zoo! {
    resnet18_dynamo => "resnet18_dynamo";
    resnet18_legacy => "resnet18_legacy";
    mobilenet_v3_small_dynamo => "mobilenet_v3_small_dynamo";
    mobilenet_v3_small_legacy => "mobilenet_v3_small_legacy";
    efficientnet_b0_dynamo => "efficientnet_b0_dynamo";
    efficientnet_b0_legacy => "efficientnet_b0_legacy";
    regnet_y_400mf_dynamo => "regnet_y_400mf_dynamo";
    regnet_y_400mf_legacy => "regnet_y_400mf_legacy";
    convnext_tiny_dynamo => "convnext_tiny_dynamo";
    convnext_tiny_legacy => "convnext_tiny_legacy";
    // The shifted-window attention pads the last stage's 4x4 grid to the 7x7 window and
    // PatchMerging pads 7x7 to 8x8 (Pad on activations, the GPU kernel); the attention mask is
    // built by slice assignment (ScatterND) and masked_fill (Not), folded from constants.
    swin_t_dynamo => "swin_t_dynamo";
    swin_t_legacy => "swin_t_legacy";
    vit_small_dynamo => "vit_small_dynamo";
    vit_small_legacy => "vit_small_legacy";
    deeplabv3_mobilenet_v3_large_dynamo => "deeplabv3_mobilenet_v3_large_dynamo";
    deeplabv3_mobilenet_v3_large_legacy => "deeplabv3_mobilenet_v3_large_legacy";
    lraspp_mobilenet_v3_large_dynamo => "lraspp_mobilenet_v3_large_dynamo";
    lraspp_mobilenet_v3_large_legacy => "lraspp_mobilenet_v3_large_legacy";
}
