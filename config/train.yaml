# Training the Fusion Poser network (fusion-poser train). Read by
# fusion_poser_ros.model.settings.load_settings (typed; unknown keys are refused).
# Units: metres, seconds. Paths are relative to the working directory; null = default.

data_dir: null          # shards from `fusion-poser synth` (null: out/shards)
out_dir: null           # checkpoints last.pt / best.pt (null: out/train/<variant>)

# One switch picks the network: fusion_poser (the paper's), its Table 1 ablations fc,
# conv_rnn, birnn, only_current, non_head, non_acc; the DIP-style peer dip; low_latency
# (window offsets <= 1 frame: no more than 33 ms lookahead at 30 Hz). See settings.VARIANTS.
variant: fusion_poser

train_parts: [train]    # never test (refused); takes are checked against config/split.tsv
val_parts: [val]        # model selection (best.pt) on these
sources: null           # e.g. [cmu] for a CMU-only model (null: every source in the shards)

epochs: 30
batch_size: 256
lr: 1.0e-3              # Adam; linear warm-up, then cosine decay to lr * lr_min_ratio
lr_min_ratio: 0.05
warmup_steps: 100
weight_decay: 0.0
grad_clip: 1.0          # max gradient norm (0: off)
ema_decay: 0.0          # > 0: validate, keep and export an exponential moving average of the
                        # weights (decay per step; warm-up (1 + t) / (10 + t)); 0: off
seed: 0
threads: 0              # torch threads per process (0: torch's default); 1 under torchrun on 2 cores
max_steps: 0            # stop after this many optimiser steps (0: no limit)
window_offsets: null    # the window frames read, a subset of the shards' (null: all they store);
                        # shards synthesised with a wider window serve narrower runs too
select_by: lab_mean     # best.pt by validation MPJPE averaged over labs (bandai, cmu, hdm05)
                        # unweighted; overall: over all windows (80 % Bandai, one body)

model:
  convlstm_channels: 16 # ConvLSTM hidden channels per IMU
  conv_kernel: 3        # over the IMU axis
  rnn_hidden: 96        # P1 bidirectional LSTM, per direction
  rnn_layers: 2
  p2_hidden: 64         # P2 LSTM (rotations)
  fc_hidden: 256        # only the fc variant
  head_hidden: 128      # MLP to the outputs
  dropout: 0.0
  # standing_height: head height enters as a fraction of the user's standing height (head
  # tracker height standing upright, a second model input) and positions come out as
  # fractions of it. none: metres in and out. Variants without head height use none.
  body_size: standing_height
  # body_input: P1 also reads the user's proportions (bones over the rest height, from a
  # bone file or the default skeleton): a third model input, `body` (body_proportions.py)
  body_input: false

loss:                   # weights of the three mean squared errors
  positions: 1.0        # joint distance^2 (m^2), 21 joints
  root_velocity: 0.05   # (m/s)^2
  rotations: 0.05       # squared Frobenius distance of rotation matrices
  distance: squared     # euclidean: each distance unsquared (the position term is MPJPE)

augment:
  mirror: 0.5           # probability of a left-right mirrored window
  standing_height_jitter: 0.02   # relative std of the standing-height measurement
  input_noise: 0.0      # std of noise on normalised inputs (the shards carry sensor noise)
  default_body: 0.3     # body_input: share of windows shown the default skeleton's body

sampling:               # which windows an epoch draws (defaults: each once, shuffled)
  source_power: 1.0     # a lab's share ~ windows^p: 1 as the data is, 0 every lab alike
  low_pose_weight: 1.0  # low-pose windows drawn this many times as often
