"""A stand-in for DeepFace's emotion weights, for machines that cannot download the real ones.

``write_standin_emotion_onnx`` writes an ONNX graph with the layers and shapes of DeepFace's
emotion model (input ``(n, 48, 48, 1)`` channels last, the same convolutions, pooling and dense
layers, output ``(n, 7)`` softmax over DeepFace's labels) and random weights. It runs through
DeepFace and ONNX Runtime exactly as the real file does, with about the same cost, so it proves
the wiring and measures timing; its answers mean nothing. ``favourite`` biases the last layer so
every face gets that label, which lets a test check the label mapping end to end.

Needs the ``onnx`` package (the ``dev`` extra); the robot never uses this.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from protocol.messages import Emotion

#: DeepFace's order of the emotion model's outputs (deepface.models.demography.DemographyUtils)
DEEPFACE_EMOTION_ORDER = ("angry", "disgust", "fear", "happy", "sad", "surprise", "neutral")
STANDIN_NOTE = "stand-in with random weights (services.vision.standin): proves wiring and timing, not accuracy"


def write_standin_emotion_onnx(
    path: str | os.PathLike[str], *, seed: int = 0, favourite: Emotion | None = None
) -> Path:
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(seed)
    weights: list[onnx.TensorProto] = []
    nodes: list[onnx.NodeProto] = []

    def tensor(name: str, shape: tuple[int, ...], fan_in: int, value: np.ndarray | None = None) -> str:
        data = value if value is not None else rng.normal(0.0, np.sqrt(2.0 / fan_in), shape)
        weights.append(numpy_helper.from_array(np.asarray(data, dtype=np.float32), name))
        return name

    def conv(x: str, name: str, out: int, into: int, k: int) -> str:
        w = tensor(f"{name}_w", (out, into, k, k), into * k * k)
        b = tensor(f"{name}_b", (out,), 1, np.zeros(out))
        nodes.append(helper.make_node("Conv", [x, w, b], [f"{name}_c"]))
        nodes.append(helper.make_node("Relu", [f"{name}_c"], [name]))
        return name

    def dense(x: str, name: str, out: int, into: int, relu: bool, bias: np.ndarray | None = None) -> str:
        w = tensor(f"{name}_w", (into, out), into)
        b = tensor(f"{name}_b", (out,), 1, bias if bias is not None else np.zeros(out))
        nodes.append(helper.make_node("Gemm", [x, w, b], [f"{name}_g" if relu else name]))
        if relu:
            nodes.append(helper.make_node("Relu", [f"{name}_g"], [name]))
        return name

    nodes.append(helper.make_node("Transpose", ["input"], ["nchw"], perm=[0, 3, 1, 2]))
    x = conv("nchw", "conv1", 64, 1, 5)  # 48 -> 44
    nodes.append(helper.make_node("MaxPool", [x], ["pool1"], kernel_shape=[5, 5], strides=[2, 2]))  # -> 20
    x = conv("pool1", "conv2", 64, 64, 3)  # -> 18
    x = conv(x, "conv3", 64, 64, 3)  # -> 16
    nodes.append(helper.make_node("AveragePool", [x], ["pool2"], kernel_shape=[3, 3], strides=[2, 2]))  # -> 7
    x = conv("pool2", "conv4", 128, 64, 3)  # -> 5
    x = conv(x, "conv5", 128, 128, 3)  # -> 3
    nodes.append(helper.make_node("AveragePool", [x], ["pool3"], kernel_shape=[3, 3], strides=[2, 2]))  # -> 1
    nodes.append(helper.make_node("Flatten", ["pool3"], ["flat"], axis=1))
    x = dense("flat", "dense1", 1024, 128, relu=True)
    x = dense(x, "dense2", 1024, 1024, relu=True)
    bias = np.zeros(7)
    if favourite is not None:
        bias[DEEPFACE_EMOTION_ORDER.index(Emotion(favourite).value)] = 50.0
    x = dense(x, "logits", 7, 1024, relu=False, bias=bias)
    nodes.append(helper.make_node("Softmax", [x], ["emotion"], axis=1))

    graph = helper.make_graph(
        nodes,
        "deepface_emotion_standin",
        [helper.make_tensor_value_info("input", TensorProto.FLOAT, ["n", 48, 48, 1])],
        [helper.make_tensor_value_info("emotion", TensorProto.FLOAT, ["n", 7])],
        initializer=weights,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)], producer_name="manami-standin")
    model.ir_version = 8
    model.doc_string = STANDIN_NOTE
    onnx.checker.check_model(model)
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(target))
    return target
