#!/usr/bin/env python3
"""Builds the ONNX single-op fixtures and copies the onnx package's node conformance cases.

tests/fixtures/onnx/<case>/: model.onnx, input_<k>.npy (graph inputs in order), output_<k>.npy
(onnxruntime's results, graph outputs in order). Constant operands (weights, indices, shapes)
are initializers, so every graph input is float32.
tests/fixtures/onnx_zoo/<case>/: small multi-node models of the model zoos' activations
(squeeze-excite with HardSigmoid/HardSwish at opset 11 and 14, PRelu, the variadic ops with
broadcasting, Mod, every new unary op at opsets 11 to 21), same layout as tests/fixtures/onnx,
several outputs per model.
tests/fixtures/onnx_node/<case>/: the onnx backend node tests for the supported ops (model.onnx,
test_data_set_0/{input,output}_<k>.pb), generated with onnx's own test generator.

Run: /work/venv/bin/python training/make_onnx_fixtures.py   (from the repository root)
"""
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
OUT = os.path.join(ROOT, "tests", "fixtures", "onnx")
ZOO_OUT = os.path.join(ROOT, "tests", "fixtures", "onnx_zoo")
NODE_OUT = os.path.join(ROOT, "tests", "fixtures", "onnx_node")
rng = np.random.default_rng(1234)


def rnd(*shape, lo=-1.0, hi=1.0):
    return rng.uniform(lo, hi, size=shape).astype(np.float32)


def case(name, nodes, inputs, consts=None, opset=17, n_outputs=1):
    """inputs: {name: array} (graph inputs, f32); consts: {name: array} (initializers)."""
    consts = consts or {}
    out_names = []
    for n in nodes:
        out_names = list(n.output)
    et = TensorProto.INT64 if nodes[-1].op_type == "ArgMax" else TensorProto.FLOAT
    outs = [helper.make_tensor_value_info(o, et, None) for o in out_names[:n_outputs]]
    g = helper.make_graph(
        nodes,
        name,
        [helper.make_tensor_value_info(k, TensorProto.FLOAT, v.shape) for k, v in inputs.items()],
        outs,
        [numpy_helper.from_array(v, k) for k, v in consts.items()],
    )
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", opset)], producer_name="make_onnx_fixtures")
    m.ir_version = 8
    sess = ort.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"])
    res = sess.run(None, inputs)
    d = os.path.join(OUT, name)
    os.makedirs(d, exist_ok=True)
    onnx.save(m, os.path.join(d, "model.onnx"))
    for k, v in enumerate(inputs.values()):
        np.save(os.path.join(d, f"input_{k}.npy"), v)
    for k, v in enumerate(res):
        np.save(os.path.join(d, f"output_{k}.npy"), v)


N = helper.make_node
I64 = lambda *v: np.array(v, dtype=np.int64)


def fixtures():
    x = rnd(1, 3, 7, 9)
    # Conv family
    case("conv_3x3_pad1", [N("Conv", ["x", "w", "b"], ["y"], pads=[1, 1, 1, 1])], {"x": x}, {"w": rnd(4, 3, 3, 3), "b": rnd(4)})
    case("conv_stride2_odd", [N("Conv", ["x", "w"], ["y"], strides=[2, 2], pads=[1, 0, 1, 2])], {"x": rnd(2, 3, 9, 11)}, {"w": rnd(5, 3, 3, 3)})
    case("conv_dilated", [N("Conv", ["x", "w", "b"], ["y"], dilations=[2, 2], pads=[2, 2, 2, 2])], {"x": x}, {"w": rnd(4, 3, 3, 3), "b": rnd(4)})
    case("conv_groups", [N("Conv", ["x", "w", "b"], ["y"], group=2, pads=[1, 1, 1, 1])], {"x": rnd(1, 4, 6, 5)}, {"w": rnd(6, 2, 3, 3), "b": rnd(6)})
    case("conv_depthwise", [N("Conv", ["x", "w"], ["y"], group=4, kernel_shape=[3, 3], pads=[1, 1, 1, 1], strides=[2, 1])], {"x": rnd(1, 4, 7, 6)}, {"w": rnd(4, 1, 3, 3)})
    case("conv_same_upper", [N("Conv", ["x", "w"], ["y"], auto_pad="SAME_UPPER", strides=[2, 2])], {"x": rnd(1, 2, 8, 7)}, {"w": rnd(3, 2, 4, 4)})
    case("conv_1x1", [N("Conv", ["x", "w", "b"], ["y"])], {"x": rnd(1, 8, 5, 13)}, {"w": rnd(6, 8, 1, 1), "b": rnd(6)})
    case("conv_1d", [N("Conv", ["x", "w", "b"], ["y"], pads=[1, 2], strides=[2])], {"x": rnd(2, 3, 17)}, {"w": rnd(4, 3, 5), "b": rnd(4)})
    case("conv_relu_fused", [N("Conv", ["x", "w", "b"], ["c"], pads=[1, 1, 1, 1]), N("Relu", ["c"], ["y"])], {"x": x}, {"w": rnd(4, 3, 3, 3), "b": rnd(4)})
    case("conv_add_relu_fused", [N("Conv", ["x", "w", "b"], ["c"], pads=[1, 1, 1, 1]), N("Add", ["c", "r"], ["s"]), N("Relu", ["s"], ["y"])],
         {"x": x, "r": rnd(1, 3, 7, 9)}, {"w": rnd(3, 3, 3, 3), "b": rnd(3)})
    case("conv_bn_fused", [N("Conv", ["x", "w"], ["c"], pads=[1, 1, 1, 1]), N("BatchNormalization", ["c", "s", "bb", "m", "v"], ["y"], epsilon=1e-3)],
         {"x": x}, {"w": rnd(4, 3, 3, 3), "s": rnd(4), "bb": rnd(4), "m": rnd(4), "v": rnd(4, lo=0.5, hi=2.0)})
    case("convtranspose_s2", [N("ConvTranspose", ["x", "w", "b"], ["y"], strides=[2, 2], pads=[1, 1, 1, 1], output_padding=[1, 1])], {"x": rnd(1, 4, 5, 6)}, {"w": rnd(4, 3, 3, 3), "b": rnd(3)})
    case("convtranspose_groups_dil", [N("ConvTranspose", ["x", "w"], ["y"], group=2, dilations=[2, 1], strides=[1, 2])], {"x": rnd(1, 4, 4, 5)}, {"w": rnd(4, 2, 3, 2)})
    case("convtranspose_output_shape", [N("ConvTranspose", ["x", "w"], ["y"], strides=[2, 2], output_shape=[10, 12], kernel_shape=[3, 3])], {"x": rnd(1, 2, 5, 6)}, {"w": rnd(2, 3, 3, 3)})
    case("convtranspose_k2s2", [N("ConvTranspose", ["x", "w", "b"], ["y"], strides=[2, 2])], {"x": rnd(2, 8, 4, 6)}, {"w": rnd(8, 4, 2, 2), "b": rnd(4)})
    # Elementwise
    u = rnd(2, 3, 4, 5, lo=-3, hi=3)
    for op, attrs in [("Relu", {}), ("LeakyRelu", {"alpha": 0.2}), ("Sigmoid", {}), ("Tanh", {}), ("Erf", {})]:
        case(f"unary_{op.lower()}", [N(op, ["x"], ["y"], **attrs)], {"x": u})
    case("unary_sqrt", [N("Sqrt", ["x"], ["y"])], {"x": rnd(3, 17, lo=0.0, hi=4.0)})
    case("unary_clip", [N("Clip", ["x", "lo", "hi"], ["y"])], {"x": u}, {"lo": np.array(-0.5, np.float32), "hi": np.array(1.5, np.float32)})
    case("unary_clip_min_only", [N("Clip", ["x", "lo"], ["y"])], {"x": u}, {"lo": np.array(0.25, np.float32)})
    case("unary_gelu", [N("Gelu", ["x"], ["y"])], {"x": u}, opset=20)
    case("unary_gelu_tanh", [N("Gelu", ["x"], ["y"], approximate="tanh")], {"x": u}, opset=20)
    for op in ["Add", "Sub", "Mul", "Div"]:
        case(f"binary_{op.lower()}_broadcast", [N(op, ["a", "b"], ["y"])], {"a": rnd(2, 3, 4, 5), "b": rnd(3, 1, 5, lo=0.5, hi=2.0)})
    case("binary_add_const", [N("Add", ["a", "c"], ["y"])], {"a": rnd(2, 6)}, {"c": rnd(6)})
    case("binary_pow", [N("Pow", ["a", "b"], ["y"])], {"a": rnd(4, 5, lo=0.1, hi=3.0), "b": rnd(5, lo=-2, hi=2)})
    # Layout
    case("concat_axis1", [N("Concat", ["a", "b", "c"], ["y"], axis=1)], {"a": rnd(2, 1, 3, 4), "b": rnd(2, 3, 3, 4), "c": rnd(2, 2, 3, 4)})
    case("concat_axis_last", [N("Concat", ["a", "b"], ["y"], axis=-1)], {"a": rnd(2, 3, 5), "b": rnd(2, 3, 2)})
    case("concat_axis0", [N("Concat", ["a", "b"], ["y"], axis=0)], {"a": rnd(1, 4), "b": rnd(3, 4)})
    case("split_equal", [N("Split", ["x"], ["y0", "y1", "y2"], axis=1)], {"x": rnd(2, 6, 3)}, n_outputs=3)
    case("split_sizes", [N("Split", ["x", "s"], ["y0", "y1"], axis=-1)], {"x": rnd(2, 3, 7)}, {"s": I64(2, 5)}, n_outputs=2)
    case("slice_steps", [N("Slice", ["x", "st", "en", "ax", "sp"], ["y"])], {"x": rnd(4, 6, 8)},
         {"st": I64(1, -1), "en": I64(100, 0), "ax": I64(2, 1), "sp": I64(2, -2)})
    case("slice_basic", [N("Slice", ["x", "st", "en"], ["y"])], {"x": rnd(5, 7)}, {"st": I64(1, 2), "en": I64(4, -1)})
    case("gather_axis0", [N("Gather", ["x", "i"], ["y"], axis=0)], {"x": rnd(5, 4)}, {"i": I64(3, 0, -1, 3)})
    case("gather_axis1_2d_idx", [N("Gather", ["x", "i"], ["y"], axis=1)], {"x": rnd(2, 6, 3)}, {"i": np.array([[0, 5], [2, -2]], np.int64)})
    case("gather_scalar", [N("Gather", ["x", "i"], ["y"], axis=2)], {"x": rnd(2, 3, 4)}, {"i": np.array(1, np.int64)})
    case("shape_chain_reshape", [
        N("Shape", ["x"], ["s"]), N("Gather", ["s", "i0"], ["n"], axis=0), N("Unsqueeze", ["n", "ax0"], ["nu"]),
        N("Concat", ["nu", "m1"], ["tgt"], axis=0), N("Reshape", ["x", "tgt"], ["y"])],
        {"x": rnd(2, 3, 4, 5)}, {"i0": np.array(0, np.int64), "ax0": I64(0), "m1": I64(-1)})
    case("identity", [N("Identity", ["x"], ["y"])], {"x": rnd(3, 4)})
    case("reshape_zero_minus1", [N("Reshape", ["x", "s"], ["y"])], {"x": rnd(2, 3, 4, 5)}, {"s": I64(0, -1, 5)})
    case("transpose_perm", [N("Transpose", ["x"], ["y"], perm=[0, 2, 3, 1])], {"x": rnd(2, 3, 4, 5)})
    case("transpose_default", [N("Transpose", ["x"], ["y"])], {"x": rnd(2, 3, 4)})
    case("flatten_axis2", [N("Flatten", ["x"], ["y"], axis=2)], {"x": rnd(2, 3, 4, 5)})
    case("squeeze_unsqueeze", [N("Squeeze", ["x", "a"], ["s"]), N("Unsqueeze", ["s", "b"], ["y"])], {"x": rnd(1, 3, 1, 5)}, {"a": I64(0, 2), "b": I64(-1, 1)})
    case("expand", [N("Expand", ["x", "s"], ["y"])], {"x": rnd(3, 1)}, {"s": I64(2, 1, 4)})
    # Pools
    case("maxpool_3x3_s2_pad1", [N("MaxPool", ["x"], ["y"], kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1])], {"x": rnd(1, 3, 9, 8)})
    case("maxpool_ceil_dil", [N("MaxPool", ["x"], ["y"], kernel_shape=[2, 3], strides=[2, 2], dilations=[2, 1], ceil_mode=1)], {"x": rnd(2, 2, 9, 10)})
    case("maxpool_1d", [N("MaxPool", ["x"], ["y"], kernel_shape=[3], strides=[2], pads=[1, 1])], {"x": rnd(2, 3, 11)})
    case("avgpool_include_pad", [N("AveragePool", ["x"], ["y"], kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1], count_include_pad=1)], {"x": rnd(1, 3, 7, 8)})
    case("avgpool_exclude_pad_ceil", [N("AveragePool", ["x"], ["y"], kernel_shape=[3, 2], strides=[2, 2], pads=[1, 0, 1, 1], ceil_mode=1)], {"x": rnd(1, 2, 8, 9)})
    case("globalavgpool", [N("GlobalAveragePool", ["x"], ["y"])], {"x": rnd(2, 5, 6, 7)})
    case("batchnorm", [N("BatchNormalization", ["x", "s", "b", "m", "v"], ["y"])], {"x": rnd(2, 3, 4, 5)},
         {"s": rnd(3), "b": rnd(3), "m": rnd(3), "v": rnd(3, lo=0.5, hi=1.5)})
    # Matmul family
    case("matmul_2d", [N("MatMul", ["a", "b"], ["y"])], {"a": rnd(5, 7), "b": rnd(7, 3)})
    case("matmul_batched_broadcast", [N("MatMul", ["a", "b"], ["y"])], {"a": rnd(2, 3, 4, 6), "b": rnd(3, 6, 5)})
    case("matmul_const_weight", [N("MatMul", ["a", "w"], ["m"]), N("Add", ["m", "bias"], ["y"])], {"a": rnd(2, 9, 8)}, {"w": rnd(8, 12), "bias": rnd(12)})
    case("matmul_1d", [N("MatMul", ["a", "b"], ["y"])], {"a": rnd(6), "b": rnd(2, 6, 4)})
    case("gemm_transb", [N("Gemm", ["a", "b", "c"], ["y"], alpha=0.5, beta=2.0, transB=1)], {"a": rnd(4, 6)}, {"b": rnd(5, 6), "c": rnd(5)})
    case("gemm_transa", [N("Gemm", ["a", "b"], ["y"], transA=1)], {"a": rnd(6, 4), "b": rnd(6, 3)})
    # Normalisation
    case("softmax_axis1", [N("Softmax", ["x"], ["y"], axis=1)], {"x": rnd(2, 5, 3, 4, lo=-4, hi=4)})
    case("softmax_last", [N("Softmax", ["x"], ["y"])], {"x": rnd(3, 10, lo=-4, hi=4)})
    case("softmax_legacy_opset11", [N("Softmax", ["x"], ["y"], axis=1)], {"x": rnd(2, 3, 4, lo=-3, hi=3)}, opset=11)
    case("layernorm_last", [N("LayerNormalization", ["x", "s", "b"], ["y"], epsilon=1e-5)], {"x": rnd(2, 6, 16)}, {"s": rnd(16), "b": rnd(16)})
    case("layernorm_axis1", [N("LayerNormalization", ["x", "s"], ["y"], axis=1)], {"x": rnd(2, 3, 4, 5)}, {"s": rnd(3, 4, 5)})
    case("reducemean_keep", [N("ReduceMean", ["x"], ["y"], axes=[1, 3])], {"x": rnd(2, 3, 4, 5)}, opset=13)
    case("reducemean_nokeep_input_axes", [N("ReduceMean", ["x", "a"], ["y"], keepdims=0)], {"x": rnd(2, 3, 4, 5)}, {"a": I64(-1)}, opset=18)
    case("reducemean_all", [N("ReduceMean", ["x"], ["y"])], {"x": rnd(3, 4, 5)}, opset=13)
    # Sampling
    gx = rnd(2, 3, 6, 7)
    grid = rnd(2, 5, 4, 2, lo=-1.2, hi=1.2)
    for mode in ["bilinear", "nearest", "bicubic"]:
        for pad in ["zeros", "border", "reflection"]:
            for ac in [0, 1]:
                if mode != "bilinear" and ac == 1 and pad != "zeros":
                    continue
                case(f"gridsample_{mode}_{pad}_ac{ac}", [N("GridSample", ["x", "g"], ["y"], mode=mode, padding_mode=pad, align_corners=ac)], {"x": gx, "g": grid}, opset=16)
    rx = rnd(1, 2, 4, 5)
    case("resize_nearest_scales", [N("Resize", ["x", "", "sc"], ["y"], mode="nearest")], {"x": rx}, {"sc": np.array([1, 1, 2, 3], np.float32)})
    case("resize_nearest_asym_floor", [N("Resize", ["x", "", "sc"], ["y"], mode="nearest", coordinate_transformation_mode="asymmetric", nearest_mode="floor")], {"x": rx}, {"sc": np.array([1, 1, 2, 2], np.float32)})
    case("resize_linear_half_pixel", [N("Resize", ["x", "", "sc"], ["y"], mode="linear")], {"x": rx}, {"sc": np.array([1, 1, 2, 1.5], np.float32)})
    case("resize_linear_align_corners", [N("Resize", ["x", "", "", "sz"], ["y"], mode="linear", coordinate_transformation_mode="align_corners")], {"x": rx}, {"sz": I64(1, 2, 7, 9)})
    case("resize_linear_pytorch_down", [N("Resize", ["x", "", "sc"], ["y"], mode="linear", coordinate_transformation_mode="pytorch_half_pixel")], {"x": rnd(1, 2, 8, 9)}, {"sc": np.array([1, 1, 0.5, 0.4], np.float32)})
    case("resize_nearest_sizes_ceil", [N("Resize", ["x", "", "", "sz"], ["y"], mode="nearest", nearest_mode="ceil", coordinate_transformation_mode="half_pixel")], {"x": rx}, {"sz": I64(1, 2, 9, 7)})
    # ArgMax
    case("argmax_axis1_keep", [N("ArgMax", ["x"], ["y"], axis=1)], {"x": rnd(2, 5, 3, 4)})
    case("argmax_last_nokeep", [N("ArgMax", ["x"], ["y"], axis=-1, keepdims=0)], {"x": rnd(3, 4, 6)})


def zoo_case(name, nodes, inputs, outputs, consts=None, opset=11):
    """A multi-node model (graph outputs `outputs`, all float32) with onnxruntime's results."""
    consts = consts or {}
    g = helper.make_graph(
        nodes,
        name,
        [helper.make_tensor_value_info(k, TensorProto.FLOAT, v.shape) for k, v in inputs.items()],
        [helper.make_tensor_value_info(o, TensorProto.FLOAT, None) for o in outputs],
        [numpy_helper.from_array(v, k) for k, v in consts.items()],
    )
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", opset)], producer_name="make_onnx_fixtures")
    m.ir_version = 8
    sess = ort.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"])
    res = sess.run(None, inputs)
    d = os.path.join(ZOO_OUT, name)
    os.makedirs(d, exist_ok=True)
    onnx.save(m, os.path.join(d, "model.onnx"))
    for k, v in enumerate(inputs.values()):
        np.save(os.path.join(d, f"input_{k}.npy"), v)
    for k, v in enumerate(res):
        np.save(os.path.join(d, f"output_{k}.npy"), v)


def zoo_fixtures():
    z = np.random.default_rng(4321)

    def r(*shape, lo=-1.0, hi=1.0):
        return z.uniform(lo, hi, size=shape).astype(np.float32)

    # Squeeze-excite as MobileNetV3 exports it: conv -> hard-swish -> global pool -> 1x1 conv ->
    # relu -> 1x1 conv -> hard-sigmoid -> scale. Opset 11 has no HardSwish: torch writes
    # x * HardSigmoid(x, 1/6, 1/2) there; opset 14 has the HardSwish node.
    for opset in (11, 14):
        hs = ([N("HardSwish", ["c"], ["h"])] if opset >= 14 else
              [N("HardSigmoid", ["c"], ["hg"], alpha=1.0 / 6, beta=0.5), N("Mul", ["c", "hg"], ["h"])])
        zoo_case(f"se_hardswish_opset{opset}", [
            N("Conv", ["x", "w0", "b0"], ["c"], pads=[1, 1, 1, 1]), *hs,
            N("GlobalAveragePool", ["h"], ["g"]),
            N("Conv", ["g", "w1", "b1"], ["g1"]), N("Relu", ["g1"], ["g2"]),
            N("Conv", ["g2", "w2", "b2"], ["g3"]), N("HardSigmoid", ["g3"], ["s"], alpha=1.0 / 6, beta=0.5),
            N("Mul", ["h", "s"], ["y"]), N("HardSigmoid", ["y"], ["y2"])],
            {"x": r(2, 8, 10, 12, lo=-3, hi=3)}, ["y", "y2"],
            {"w0": r(8, 8, 3, 3), "b0": r(8), "w1": r(4, 8, 1, 1), "b1": r(4), "w2": r(8, 4, 1, 1), "b2": r(8)}, opset=opset)
    # Every new unary op on one input, at each opset from 11 to 21 where the op exists (Celu from
    # 12, HardSwish from 14, Mish from 18); edge values (zeros, halves, large magnitudes) included.
    ux = np.concatenate([r(2 * 3 * 5 * 7 - 14, lo=-6, hi=6),
                         np.array([0, -0.0, 0.5, -0.5, 1.5, -2.5, 2.5, 30, -30, 89, -89, 1e-6, -1e-6, 7], np.float32)]).reshape(2, 3, 5, 7)
    for opset in (11, 12, 13, 14, 18, 21):
        ops = [("Elu", {"alpha": 0.7}), ("Selu", {}), ("Softplus", {}), ("Softsign", {}), ("HardSigmoid", {"alpha": 0.3, "beta": 0.4}),
               ("Neg", {}), ("Abs", {}), ("Floor", {}), ("Ceil", {}), ("Round", {}), ("Sign", {}), ("Sin", {}), ("Cos", {}),
               ("Reciprocal", {})]
        if opset >= 12:
            ops.append(("Celu", {"alpha": 1.5}))
        if opset >= 14:
            ops.append(("HardSwish", {}))
        if opset >= 18:
            ops.append(("Mish", {}))
        nodes = [N(op, ["x"], [f"y_{op.lower()}"], **a) for op, a in ops]
        # Exp and Log on a bounded range (Exp(89) overflows f32): Log(Exp(clip(x)) + 1).
        nodes += [N("Clip", ["x", "lo", "hi"], ["xc"]), N("Exp", ["xc"], ["y_exp"]), N("Add", ["y_exp", "one"], ["e1"]),
                  N("Log", ["e1"], ["y_log"])]
        outs = [f"y_{op.lower()}" for op, _ in ops] + ["y_exp", "y_log"]
        zoo_case(f"unary_opset{opset}", nodes, {"x": ux}, outs,
                 {"lo": np.array(-20, np.float32), "hi": np.array(20, np.float32), "one": np.array(1, np.float32)}, opset=opset)
    # PRelu: a per-channel slope (constant, as exported) and a graph-input slope broadcast from [W].
    zoo_case("prelu_channel_slope", [N("PRelu", ["x", "s"], ["y"]), N("PRelu", ["x", "t"], ["y2"])],
             {"x": r(2, 4, 5, 6, lo=-2, hi=2), "t": r(6)}, ["y", "y2"], {"s": r(4, 1, 1)}, opset=16)
    zoo_case("prelu_opset11", [N("PRelu", ["x", "s"], ["y"])], {"x": r(1, 3, 4, 4, lo=-2, hi=2)}, ["y"], {"s": r(3, 1, 1)}, opset=11)
    # The variadic ops with numpy broadcasting (1, 2, 3 and 4 inputs), at opsets 11 and 13.
    va, vb, vc, vd = r(2, 3, 4), r(3, 1), r(4), r(1, 1, 1, 4)
    for opset in (11, 13):
        nodes, outs = [], []
        for op in ("Sum", "Mean", "Max", "Min"):
            for k, ins in enumerate((["a"], ["a", "b"], ["a", "b", "c"], ["b", "c", "a", "d"])):
                nodes.append(N(op, ins, [f"{op.lower()}{k}"]))
                outs.append(f"{op.lower()}{k}")
        zoo_case(f"variadic_broadcast_opset{opset}", nodes, {"a": va, "b": vb, "c": vc, "d": vd}, outs, opset=opset)
    # Mod on floats, both fmod modes, broadcasting, mixed signs, divisors away from zero.
    ma = r(3, 4, 5, lo=-10, hi=10)
    mb = (r(5, lo=0.5, hi=3) * np.array([1, -1, 1, -1, 1], np.float32)).astype(np.float32)
    zoo_case("mod_fmod1_broadcast_opset13", [N("Mod", ["a", "b"], ["y"], fmod=1)], {"a": ma, "b": mb}, ["y"], opset=13)
    # Float Mod with fmod=0 (the divisor's sign) is defined from opset 28 (onnxruntime refuses it before).
    zoo_case("mod_fmod0_broadcast_opset28", [N("Mod", ["a", "b"], ["y"])], {"a": ma, "b": mb}, ["y"], opset=28)


def reduce_norm_fixtures():
    """The reductions and normalisations at every opset form from 11 to 21 (axes attribute
    before opset 18, ReduceSum's before 13; LogSoftmax's coerce-2d form before 13; GroupNorm's
    per-group scale at 18, per-channel at 21), one model per opset in tests/fixtures/onnx_zoo.
    Outputs named i_* are int64 (ArgMin)."""
    z = np.random.default_rng(2468)

    def r(*shape, lo=-1.0, hi=1.0):
        return z.uniform(lo, hi, size=shape).astype(np.float32)

    x = r(2, 4, 3, 5, lo=-2, hi=2)
    pos = r(2, 4, 3, 5, lo=0.5, hi=1.5)  # ReduceLogSum and ReduceProd on positive values
    for opset in (11, 13, 17, 18, 21):
        nodes, outs, consts = [], [], {}
        for op in ("ReduceSum", "ReduceMean", "ReduceMax", "ReduceMin", "ReduceProd", "ReduceL1", "ReduceL2",
                   "ReduceSumSquare", "ReduceLogSum", "ReduceLogSumExp"):
            src = "p" if op in ("ReduceLogSum", "ReduceProd") else "x"
            for k, (axes, keep) in enumerate((([1, 3], 1), ([-1], 0), (None, 1))):
                o = f"{op.lower()}{k}"
                attrs = {"keepdims": keep}
                ins = [src]
                if axes is not None:
                    if opset >= 18 or (op == "ReduceSum" and opset >= 13):
                        consts[f"ax_{o}"] = np.array(axes, np.int64)
                        ins.append(f"ax_{o}")
                    else:
                        attrs["axes"] = axes
                nodes.append(N(op, ins, [o], **attrs))
                outs.append(o)
        for k, axis in enumerate((1, -1)):
            nodes.append(N("LogSoftmax", ["x"], [f"logsoftmax{k}"], axis=axis))
            outs.append(f"logsoftmax{k}")
        for k, (axis, ex, rev) in enumerate(((1, 0, 0), (-1, 1, 0), (2, 0, 1), (0, 1, 1))):
            consts[f"cax{k}"] = np.array(axis, np.int64)
            nodes.append(N("CumSum", ["x", f"cax{k}"], [f"cumsum{k}"], exclusive=ex, reverse=rev))
            outs.append(f"cumsum{k}")
        consts.update({"in_s": r(4), "in_b": r(4)})
        nodes.append(N("InstanceNormalization", ["x", "in_s", "in_b"], ["instnorm"], epsilon=1e-3))
        outs.append("instnorm")
        for pp in (1, 2):
            nodes.append(N("LpNormalization", ["x"], [f"lpnorm{pp}"], axis=1, p=pp))
            outs.append(f"lpnorm{pp}")
        if opset >= 18:
            g = 2
            per = 2 if opset < 21 else 4
            consts.update({"gn_s": r(per), "gn_b": r(per)})
            nodes.append(N("GroupNormalization", ["x", "gn_s", "gn_b"], ["groupnorm"], num_groups=g, epsilon=1e-4))
            outs.append("groupnorm")
        for k, (axis, keep, last) in enumerate(((1, 1, 0), (-1, 0, 1))):
            attrs = {"axis": axis, "keepdims": keep}
            if opset >= 12:
                attrs["select_last_index"] = last
            nodes.append(N("ArgMin", ["q"], [f"i_argmin{k}"], **attrs))
            outs.append(f"i_argmin{k}")
        inputs = {"x": x, "p": pos, "q": np.round(x * 2).astype(np.float32)}
        g = helper.make_graph(
            nodes, f"reduce_norm_opset{opset}",
            [helper.make_tensor_value_info(k, TensorProto.FLOAT, v.shape) for k, v in inputs.items()],
            [helper.make_tensor_value_info(o, TensorProto.INT64 if o.startswith("i_") else TensorProto.FLOAT, None) for o in outs],
            [numpy_helper.from_array(v, k) for k, v in consts.items()],
        )
        m = helper.make_model(g, opset_imports=[helper.make_opsetid("", opset)], producer_name="make_onnx_fixtures")
        m.ir_version = 8
        sess = ort.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"])
        res = sess.run(None, inputs)
        d = os.path.join(ZOO_OUT, f"reduce_norm_opset{opset}")
        os.makedirs(d, exist_ok=True)
        onnx.save(m, os.path.join(d, "model.onnx"))
        for k, v in enumerate(inputs.values()):
            np.save(os.path.join(d, f"input_{k}.npy"), v)
        for k, v in enumerate(res):
            np.save(os.path.join(d, f"output_{k}.npy"), v)


SUPPORTED = ("conv", "convtranspose", "relu", "leakyrelu", "clip", "add", "sub", "mul", "div", "pow", "sqrt", "erf", "gelu",
             "sigmoid", "tanh", "concat", "split", "slice", "gather", "shape", "constant", "identity", "reshape", "transpose",
             "flatten", "squeeze", "unsqueeze", "expand", "maxpool", "averagepool", "globalaveragepool", "batchnorm",
             "matmul", "gemm", "softmax", "layer_normalization", "reduce_mean", "gridsample", "resize", "argmax",
             "hardsigmoid", "hardswish", "prelu", "elu", "selu", "celu", "softplus", "softsign", "mish", "neg", "abs",
             "exp", "log", "reciprocal", "floor", "ceil", "round", "sign", "sin", "cos", "min", "max", "mean", "sum",
             "mod")
# Comparison and logic ops, Where, CastLike, Einsum (bools are exact 0.0 / 1.0 floats on the GPU).
SUPPORTED += ("equal", "less", "greater", "not", "and", "or", "xor", "where", "castlike", "einsum")
SUPPORTED += ("pad", "constant_pad", "edge_pad", "reflect_pad", "wrap_pad", "tile", "depthtospace", "spacetodepth",
              "tril", "triu", "gather_elements", "scatternd", "scatter_elements", "onehot", "top_k")
SUPPORTED += ("reduce_sum", "reduce_max", "reduce_min", "reduce_prod", "reduce_l1", "reduce_l2", "reduce_log_sum",
              "argmin", "logsoftmax", "cumsum", "instancenorm", "group_normalization", "lpnormalization")
# Test-name prefixes that belong to other ops (matched by the prefixes above) or to data types
# this runtime does not take: left out, see docs/onnx.md.
EXCLUDE = ("test_constantofshape", "test_convinteger", "test_gathernd", "test_matmulinteger",
           "test_softmax_cross_entropy", "test_reshape_allowzero", "test_sequence", "test_split_to_sequence",
           "test_concatfromsequence", "test_add_uint8", "test_div_uint8", "test_mul_uint8", "test_sub_uint8",
           "test_pow_types", "test_clip_default_int8", "test_argmax_", "test_identity_opt", "test_identity_sequence",
           "test_shape")


def node_cases():
    import warnings

    from onnx.backend.test.case import node

    warnings.simplefilter("ignore")
    shutil.rmtree(NODE_OUT, ignore_errors=True)
    os.makedirs(NODE_OUT)
    kept = 0
    for c in node.collect_testcases(None):
        base = c.name[len("test_"):]
        if not any(base == p or base.startswith(p + "_") for p in SUPPORTED):
            continue
        if "_expanded" in base:
            continue  # function-expanded variants exercise other ops
        if base.startswith("castlike_") and any(t in base for t in ("BFLOAT16", "FLOAT8", "FLOAT4", "INT4", "INT2")):
            continue  # CastLike to or from element types the runtime does not take (docs/onnx.md)
        d = os.path.join(NODE_OUT, c.name)
        os.makedirs(d)
        with open(os.path.join(d, "model.onnx"), "wb") as f:
            f.write(c.model.SerializeToString())
        inputs, outputs = c.data_sets[0]
        ds = os.path.join(d, "test_data_set_0")
        os.makedirs(ds)
        ok = True
        for kind, vals, vis in (("input", inputs, c.model.graph.input), ("output", outputs, c.model.graph.output)):
            for j, v in enumerate(vals):
                if not vis[j].type.HasField("tensor_type"):
                    ok = False
                    break
                t = v if isinstance(v, TensorProto) else numpy_helper.from_array(np.asarray(v), vis[j].name)
                with open(os.path.join(ds, f"{kind}_{j}.pb"), "wb") as f:
                    f.write(t.SerializeToString())
        size = sum(os.path.getsize(os.path.join(r, f)) for r, _, fs in os.walk(d) for f in fs)
        if not ok or size > 256_000:
            # Non-tensor inputs, or too large to commit (listed in docs/onnx.md).
            print(f"skipped {c.name} ({'non-tensor values' if not ok else f'{size} bytes'})")
            shutil.rmtree(d)
            continue
        kept += 1
    print(f"copied {kept} node conformance cases")


if __name__ == "__main__":
    shutil.rmtree(OUT, ignore_errors=True)
    os.makedirs(OUT)
    fixtures()
    print(f"wrote {len(os.listdir(OUT))} fixtures to {OUT}")
    shutil.rmtree(ZOO_OUT, ignore_errors=True)
    os.makedirs(ZOO_OUT)
    zoo_fixtures()
    reduce_norm_fixtures()
    print(f"wrote {len(os.listdir(ZOO_OUT))} fixtures to {ZOO_OUT}")
    if "--no-node" not in sys.argv:
        node_cases()
