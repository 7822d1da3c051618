"""Builds a tiny ONNX model with YOLOv8's output layout for the detector's loading test.

Input `images` [1, 3, 64, 64] (RGB in 0..1). Output [1, 4 + 2, 8]: eight anchors (the last five empty), each a box
(cx, cy, w, h in input pixels) and two class scores. Class 0's score of anchor 0 is the mean red
of the image, so a red picture yields a detection and a black one none:
  anchor 0: box (32, 32, 16, 8), class 0 = mean red
  anchor 1: box (33, 32, 16, 8), class 0 = 0.9 * mean red (overlaps anchor 0: NMS removes it)
  anchor 2: box (10, 10, 6, 6), class 1 = 0.8 (a second class, for the class filter)
The graph is GlobalAveragePool -> 1x1 Conv -> Reshape, which OpenCV 4.6's importer reads.

usage: tiny_yolo.py OUT.onnx
"""
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

ANCHORS, ROWS = 8, 6
weights = np.zeros((3, ROWS * ANCHORS), dtype=np.float32)
bias = np.zeros((ROWS, ANCHORS), dtype=np.float32)
bias[:4, 0] = [32, 32, 16, 8]
bias[:4, 1] = [33, 32, 16, 8]
bias[:4, 2] = [10, 10, 6, 6]
bias[5, 2] = 0.8
# Output element (row, anchor) is flat index row * ANCHORS + anchor; input channel 0 is red.
weights[0, 4 * ANCHORS + 0] = 1.0
weights[0, 4 * ANCHORS + 1] = 0.9

graph = helper.make_graph(
    [
        helper.make_node("GlobalAveragePool", ["images"], ["pooled"]),
        helper.make_node("Conv", ["pooled", "W", "B"], ["scores"], kernel_shape=[1, 1]),
        helper.make_node("Reshape", ["scores", "shape"], ["output0"]),
    ],
    "tiny_yolo",
    [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 64, 64])],
    [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, ROWS, ANCHORS])],
    initializer=[
        numpy_helper.from_array(weights.T.reshape(ROWS * ANCHORS, 3, 1, 1).copy(), "W"),
        numpy_helper.from_array(bias.reshape(-1), "B"),
        numpy_helper.from_array(np.array([1, ROWS, ANCHORS], dtype=np.int64), "shape"),
    ],
)
model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
model.ir_version = 8
onnx.checker.check_model(model)
onnx.save(model, sys.argv[1])
