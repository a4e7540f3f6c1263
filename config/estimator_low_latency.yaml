# The live estimator: config/estimator.yaml with the low-latency model (no future frames:
# a pose is out as soon as its own frame is in, instead of 200 ms later) and the output
# filter on (smooth: 2.1x the truth's jitter instead of 5.4x, for 30 ms). config/live.yaml
# (fusion-poser live, live.launch.py) uses it; the demo and eval take either (--model,
# --estimator-config). Only what differs is here.
extends: estimator.yaml
model: ../models/fusion_poser_low_latency.onnx
window_offsets: [-15, -10, -7, -4, -2, -1, 0]   # the model's (its metadata must agree)
output_filter:
  enabled: true
