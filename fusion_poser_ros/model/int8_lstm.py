"""LSTM weights stored and multiplied as int8: `fusion-poser export --int8`.

Live, one pose every 33 ms, ONNX Runtime takes about twice as long per run as in a tight
loop (the weights and code are out of the caches by the next run: 1.9-2.1 against 0.86
ms for the low-latency ensemble on this VM). The LSTMs hold 88 % of its weights; as int8
(ONNX Runtime's dynamic quantisation: ``DynamicQuantizeLSTM``, activations quantised per
run) there is a quarter as much to read and the products are integer: 1.2-1.6 ms paced,
0.62 in a loop. Per tensor, not per channel (per channel was 1.9 mm worse on validation,
per tensor the same as float32 to 0.2 mm per lab), and the MatMuls of the heads stay float
(quantising them too cost 0.7 mm): docs/results.md "Speed".
"""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path

QUANTIZED_OP = "DynamicQuantizeLSTM"
INT8_NOTE = "LSTM weights int8 (ONNX Runtime dynamic quantisation, per tensor)"


def quantize_lstms(proto):
    """``proto`` (float32 weights) with every LSTM node's weights as int8; a new ModelProto.
    Raises ValueError when the graph has no LSTM to quantise."""
    import onnx
    from onnxruntime.quantization import QuantType, quantize_dynamic

    if not any(n.op_type == "LSTM" for n in proto.graph.node):
        raise ValueError("--int8: the model has no LSTM node to quantise")
    quiet = logging.getLogger().level
    logging.getLogger().setLevel(logging.ERROR)     # its advice to pre-process: not for LSTMs
    try:
        with tempfile.TemporaryDirectory() as d:
            src, dst = Path(d) / "float.onnx", Path(d) / "int8.onnx"
            src.write_bytes(proto.SerializeToString())
            quantize_dynamic(src, dst, op_types_to_quantize=["LSTM"],
                             weight_type=QuantType.QInt8, per_channel=False)
            out = onnx.load(str(dst))
    finally:
        logging.getLogger().setLevel(quiet)
    left = [n.name for n in out.graph.node if n.op_type == "LSTM"]
    if left:
        raise ValueError(f"--int8: LSTM nodes left in float: {left}")
    return out
