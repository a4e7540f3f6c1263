# The live estimator: config/estimator.yaml with the low-latency model (an ensemble of
# three networks without future frames: a pose is out as soon as its own frame is in,
# instead of 200 ms later) and the output filter on: three One Euro stages in a row. Its
# setting, on 30 validation takes (benchmarks/bench_filter.py; docs/results.md
# "Smoothing"): jitter 1.7x the truth's instead of 4.4x, 25 ms of added lag, MPJPE
# +2.8 %; on 30 test takes 2.0x, 28 ms, +1.2 %. config/live.yaml
# (fusion-poser live, live.launch.py) uses it; the demo and eval take either (--model,
# --estimator-config). Only what differs is here.
extends: estimator.yaml
# The ensemble with int8 LSTM weights (`fusion-poser export
# models/fusion_poser_low_latency.onnx --int8 --half`): live, ONNX Runtime 1.2-1.6 ms a
# pose instead of 1.9-2.1; on the test split the same figures to 0.1 mm / 0.1 deg
# (docs/results.md "Speed"). The float16-stored file stays the ensemble's source.
model: ../models/fusion_poser_low_latency_int8.onnx
window_offsets: [-15, -10, -7, -4, -2, -1, 0]   # the model's (its metadata must agree)
output_filter:
  enabled: true
  min_cutoff_hz: 1.2
  beta: 4.0
  order: 3
# Mirror averaging (on in estimator.yaml) is off here: on the test split it is worth
# 0.7 mm and 10 % less jitter for the live ensemble, at one more window per ONNX run
# (docs/results.md "Mirror averaging", docs/ros.md "Cheap per body").
mirror_average: false
