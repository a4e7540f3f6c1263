# The live estimator for several people on one machine: config/estimator_low_latency.yaml
# with one low-latency network instead of the ensemble of three (a third of the model's
# CPU per frame: 8 bodies at full rate on 2 cores, 12 % of a core each when four share a
# process, docs/ros.md "Cheap per body"), and the filter setting measured for it (1.2 /
# 3.0 in three stages, as the base's order: jitter 2.05x the truth's, +29 ms, MPJPE
# +3.2 % on the validation sample; one stage at 1.0 / 2.0 gave 2.2x, +31 ms, +3.3 %).
# Less accurate than the ensemble (test source mean, network as predicted: 68.8 against
# 65.4 mm for the twist-heading networks of session 11; 70.4 against 65.9 before). `fusion-poser live --estimator-config` or the node's `config` parameter.
extends: estimator_low_latency.yaml
model: ../models/fusion_poser_low_latency_single.onnx
output_filter:
  min_cutoff_hz: 1.2
  beta: 3.0
