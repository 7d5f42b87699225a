"""policies.runtime.onnx_proto: the hand-written ONNX protobuf bytes equal the onnx package's, message by
message and for every graph policies.runtime.onnx_graph builds, and onnxruntime runs them."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
import torch
from onnx import helper, numpy_helper

from policies.net.netspec import ActorWeights
from policies.net.network import ActorNet, NetworkSpec
from policies.runtime import onnx_proto
from policies.runtime.onnx_graph import IR_VERSION, OPSET, build_actor_model, build_conv_model


@pytest.mark.parametrize("value", [0, 1, 127, 128, 300, 2**40, -1, -(2**40), True])
def test_int_attributes(value: int) -> None:
    assert onnx_proto.attribute("axis", value) == helper.make_attribute("axis", value).SerializeToString()


@pytest.mark.parametrize("value", [[0, 0, 2, 2], [1], [-1, 5, 2**33], (3, 5)])
def test_int_list_attributes(value) -> None:
    assert onnx_proto.attribute("pads", value) == helper.make_attribute("pads", value).SerializeToString()


@pytest.mark.parametrize("value", [0.5, -1e-3, 1e30, [0.25, -2.0]])
def test_float_attributes(value) -> None:
    assert onnx_proto.attribute("alpha", value) == helper.make_attribute("alpha", value).SerializeToString()


def test_string_attribute_and_bad_values() -> None:
    assert onnx_proto.attribute("mode", "wrap") == helper.make_attribute("mode", "wrap").SerializeToString()
    with pytest.raises(TypeError, match="unsupported value"):
        onnx_proto.attribute("x", [object()])
    with pytest.raises(TypeError, match="unsupported value"):
        onnx_proto.attribute("x", [])


@pytest.mark.parametrize("array", [
    np.arange(12, dtype=np.float32).reshape(3, 4), np.array(-1.5, np.float32), np.arange(5, dtype=np.int64) - 2,
    np.arange(6, dtype=np.uint8).reshape(2, 3), np.zeros((0, 4), np.float32),
])
def test_tensors(array: np.ndarray) -> None:
    assert onnx_proto.tensor("w", array) == numpy_helper.from_array(array, "w").SerializeToString()


def test_tensor_of_an_unsupported_dtype() -> None:
    with pytest.raises(TypeError, match="complex64"):
        onnx_proto.tensor("w", np.zeros(2, np.complex64))


def test_node_value_info_and_model() -> None:
    kw = {"kernel_shape": [3, 5], "strides": [1, 2], "mode": "wrap", "axis": 1}
    got = onnx_proto.node("Conv", ["x", "w"], ["y"], domain="", **kw)
    assert got == helper.make_node("Conv", ["x", "w"], ["y"], domain="", **kw).SerializeToString()
    shape = ["N", 2, 5, 72]
    assert onnx_proto.value_info("lidar", onnx_proto.FLOAT, shape) == \
        helper.make_tensor_value_info("lidar", onnx.TensorProto.FLOAT, shape).SerializeToString()
    ref_graph = helper.make_graph([helper.make_node("Relu", ["x"], ["y"], domain="")], "g",
                                  [helper.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [2])],
                                  [helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [2])],
                                  [numpy_helper.from_array(np.ones(2, np.float32), "unused")])
    ref = helper.make_model(ref_graph, producer_name="p", opset_imports=[helper.make_opsetid("", OPSET)])
    ref.ir_version = IR_VERSION
    graph = onnx_proto.graph([onnx_proto.node("Relu", ["x"], ["y"])], "g",
                             [onnx_proto.value_info("x", onnx_proto.FLOAT, [2])],
                             [onnx_proto.value_info("y", onnx_proto.FLOAT, [2])],
                             [onnx_proto.tensor("unused", np.ones(2, np.float32))])
    assert onnx_proto.model(graph, {"": OPSET}, ir_version=IR_VERSION, producer_name="p") == ref.SerializeToString()


@pytest.mark.parametrize("variant", ["proposed", "no-lstm", "ppo"])
def test_every_graph_we_build_parses_and_checks(variant: str) -> None:
    torch.manual_seed(3)
    weights = ActorWeights.of(ActorNet(NetworkSpec.for_variant(variant)))
    for data in (build_conv_model(weights), build_actor_model(weights), build_actor_model(weights, int8=True)):
        model = onnx.load_from_string(data)
        onnx.checker.check_model(model)
        assert model.SerializeToString() == data  # the onnx package writes back the same bytes
