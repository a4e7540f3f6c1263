"""The Fusion Poser networks (Kim & Lee 2022, sec. 3.2, fig. 2) and their variants.

One module, ``PoseNet``, configured by a variant (``settings.VARIANTS``), maps a window of
RAW features to the body-frame pose at the window's current frame:

    inputs (B, W, 43)            head height, then per IMU (head, pelvis, left/right wrist,
                                 left/right leg) qw qx qy qz ax ay az, all in T(t), for the
                                 W window offsets the model uses (``window_offsets``)
    standing_height (B, 1)       only when ``uses_standing_height``: the head tracker's height
                                 above the floor (m) with the user standing upright
    body (B, 32)                 only when ``uses_body`` (``model.body_input``): the user's
                                 proportions (``body_proportions.descriptor``)
    -> positions (B, 21, 3)      joint positions in T(t), m (the root is 0 by construction)
       root_velocity (B, 2)      the root's horizontal velocity in T(t), m/s
       rotations (B, 21, 3, 3)   joint orientations in T(t) as rotation matrices

Everything that turns raw features into network inputs lives here, inside the graph that
is exported (standing-height scaling, the per-feature mean/std of the training shards as
buffers), so no runtime code repeats it.

Structure of the default variant:
- P1: a ConvLSTM runs over the window's frames; its "image" is the row of six IMUs with 7
  channels (quaternion + acceleration), its gates are 1-D convolutions over that row, so
  neighbouring sensors share filters. Its hidden state at every frame, concatenated with
  the current frame's features and the head-height sequence, feeds a bidirectional LSTM;
  its output at the current frame goes through an MLP to 20 x 3 positions (the root is the
  origin of T(t)) and v_xz.
- P2: an LSTM runs over the window with, per frame, P1's positions of the current frame,
  that frame's six IMU quaternions and head height; its last output gives 21 rotations.
  With ``model.p2_reads_p1_features`` P2 also reads P1's biLSTM output at each frame.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from .. import body_proportions, bodyframe, skeleton
from .settings import TrainSettings, VariantSpec, used_offsets

NUM_FEATURES = bodyframe.NUM_INPUTS            # 43
NUM_IMUS = bodyframe.NUM_IMUS                  # 6
PER_IMU = bodyframe.FEATURES_PER_IMU           # 7
NUM_JOINTS = skeleton.NUM_JOINTS               # 21
NUM_BODY = body_proportions.NUM_FEATURES       # 32


def rotation_6d_to_matrix(r6: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3): Gram-Schmidt on the first two columns (Zhou et al. 2019).

    Why 6D and not quaternions or axis-angle: every representation of SO(3) in 4 or fewer
    numbers is discontinuous somewhere (quaternions also cover each rotation twice, q and
    -q), so a network regressing them must learn a jump; the 6D form (two matrix columns,
    orthonormalised) is continuous, cheap, exports as plain arithmetic, and always yields
    a proper rotation matrix. Same layout as ``rotations.to_6d``: [column 0, column 1].
    """
    a1, a2 = r6[..., 0:3], r6[..., 3:6]
    b1 = F.normalize(a1, dim=-1, eps=1e-6)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1, eps=1e-6)
    # b3 = b1 x b2, written out (exports everywhere as elementwise ops).
    x1, y1, z1 = b1[..., 0], b1[..., 1], b1[..., 2]
    x2, y2, z2 = b2[..., 0], b2[..., 1], b2[..., 2]
    b3 = torch.stack([y1 * z2 - z1 * y2, z1 * x2 - x1 * z2, x1 * y2 - y1 * x2], dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def lstm_cell(i: torch.Tensor, f: torch.Tensor, o: torch.Tensor, u: torch.Tensor,
              c_prev: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    """One LSTM step from its gates' pre-activations: (h, c). c_prev None is the first
    step (c_0 = 0, so no zero tensors are needed and the batch stays dynamic)."""
    i, o, u = torch.sigmoid(i), torch.sigmoid(o), torch.tanh(u)
    c = i * u if c_prev is None else torch.sigmoid(f) * c_prev + i * u
    return o * torch.tanh(c), c


def scale_head_height(inputs: torch.Tensor, standing_height: torch.Tensor) -> torch.Tensor:
    """Raw features with head height as a fraction of the standing height (B, 1)."""
    return torch.cat([inputs[..., :1] / standing_height.reshape(-1, 1, 1), inputs[..., 1:]],
                     dim=-1)


class ConvLSTM(nn.Module):
    """ConvLSTM (Shi et al. 2015) over time, with 1-D convolutions across the IMU axis.

    x (B, W, N, C) -> hidden states (B, W, H * N). The input part of the gates is computed
    for all frames at once; only the recurrent part runs per frame.
    """

    def __init__(self, in_channels: int, hidden: int, kernel: int):
        super().__init__()
        self.hidden = hidden
        self.x2g = nn.Conv1d(in_channels, 4 * hidden, kernel, padding=kernel // 2)
        self.h2g = nn.Conv1d(hidden, 4 * hidden, kernel, padding=kernel // 2, bias=False)
        with torch.no_grad():  # forget-gate bias 1: remember by default at the start
            self.x2g.bias[hidden:2 * hidden].fill_(1.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w, n, c = x.shape[1], x.shape[2], x.shape[3]
        gx = self.x2g(x.reshape(-1, n, c).transpose(1, 2))        # (B*W, 4H, N)
        gx = gx.reshape(-1, w, 4 * self.hidden, n)
        h = c_state = None
        outs = []
        for t in range(w):  # W is the window length: a constant, unrolled on export
            g = gx[:, t] if h is None else gx[:, t] + self.h2g(h)
            h, c_state = lstm_cell(*g.chunk(4, dim=1), c_state)
            outs.append(h.flatten(1))
        return torch.stack(outs, dim=1)


class FrameConv(nn.Module):
    """Per-frame convolution across the IMU axis, no recurrence (the conv_rnn ablation)."""

    def __init__(self, in_channels: int, hidden: int, kernel: int):
        super().__init__()
        self.c1 = nn.Conv1d(in_channels, hidden, kernel, padding=kernel // 2)
        self.c2 = nn.Conv1d(hidden, hidden, kernel, padding=kernel // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w, n, c = x.shape[1], x.shape[2], x.shape[3]
        y = x.reshape(-1, n, c).transpose(1, 2)
        y = F.relu(self.c2(F.relu(self.c1(y))))
        return y.flatten(1).reshape(-1, w, y.shape[1] * n)


def _mlp(n_in: int, hidden: int, n_out: int, dropout: float) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Dropout(dropout),
                         nn.Linear(hidden, n_out))


def _identity_rotation_head(layer: nn.Linear) -> None:
    """Start every joint at the identity (the canonical T-pose): bias = 6D of I."""
    with torch.no_grad():
        layer.weight.mul_(0.1)
        layer.bias.copy_(torch.tensor([1.0, 0, 0, 0, 1.0, 0]).repeat(NUM_JOINTS))


class PoseNet(nn.Module):
    """P1 (+ P2) for one variant; see the module docstring for inputs and outputs."""

    def __init__(self, settings: TrainSettings, window_offsets: list[int]):
        super().__init__()
        spec: VariantSpec = settings.spec
        m = settings.model
        self.variant = settings.variant
        self.spec = spec
        self.window_offsets = [int(f) for f in window_offsets]
        if 0 not in self.window_offsets:
            raise ValueError(f"window offsets {self.window_offsets} lack offset 0")
        self.centre = self.window_offsets.index(0)
        self.window = len(self.window_offsets)
        self.uses_standing_height = settings.uses_standing_height
        self.register_buffer("in_mean", torch.zeros(NUM_FEATURES))
        self.register_buffer("in_std", torch.ones(NUM_FEATURES))
        # The body input's normalisation only exists in a model that reads it, so the
        # checkpoints of every other model load as they are.
        self.uses_body = bool(m.body_input)
        if self.uses_body:
            self.register_buffer("body_mean", torch.zeros(NUM_BODY))
            self.register_buffer("body_std", torch.ones(NUM_BODY))
        self.register_buffer("embed_joints", torch.eye(NUM_JOINTS)[:, 1:].contiguous(),
                             persistent=False)

        c_imu = PER_IMU if spec.use_acc else 4
        n_head = 1 if spec.use_head else 0
        frame_dim = n_head + NUM_IMUS * c_imu
        n_pos = (NUM_JOINTS - 1) * 3

        self.encoder: nn.Module | None = None
        if spec.encoder == "convlstm":
            self.encoder = ConvLSTM(c_imu, m.convlstm_channels, m.conv_kernel)
            enc_dim = m.convlstm_channels * NUM_IMUS
        elif spec.encoder == "conv":
            self.encoder = FrameConv(c_imu, m.convlstm_channels, m.conv_kernel)
            enc_dim = m.convlstm_channels * NUM_IMUS
        elif spec.encoder in ("none", "fc"):
            enc_dim = NUM_IMUS * c_imu
        else:
            raise ValueError(f"unknown encoder {spec.encoder!r}")

        n_p1_out = n_pos + 2 + (0 if spec.p2 else NUM_JOINTS * 6)
        if spec.encoder == "fc":
            self.rnn = None
            self.p1_head = nn.Sequential(
                nn.Linear(self.window * frame_dim, m.fc_hidden), nn.ReLU(), nn.Dropout(m.dropout),
                nn.Linear(m.fc_hidden, m.fc_hidden), nn.ReLU(), nn.Dropout(m.dropout),
                nn.Linear(m.fc_hidden, n_p1_out))
        else:
            rnn_in = (enc_dim + n_head + (frame_dim if spec.current_frame else 0)
                      + (NUM_BODY if self.uses_body else 0))
            self.rnn = nn.LSTM(rnn_in, m.rnn_hidden, num_layers=m.rnn_layers,
                               batch_first=True, bidirectional=True,
                               dropout=m.dropout if m.rnn_layers > 1 else 0.0)
            self.p1_head = _mlp(2 * m.rnn_hidden, m.head_hidden, n_p1_out, m.dropout)

        # P1's features reach P2 only from a recurrent P1 (the fc variant has none).
        self.p2_reads_p1 = bool(m.p2_reads_p1_features and spec.p2 and spec.encoder != "fc")
        if spec.p2:
            n_p2_in = n_pos + NUM_IMUS * 4 + n_head + (2 * m.rnn_hidden if self.p2_reads_p1 else 0)
            self.p2_rnn = nn.LSTM(n_p2_in, m.p2_hidden, batch_first=True)
            self.p2_head = _mlp(m.p2_hidden, m.head_hidden, NUM_JOINTS * 6, m.dropout)
            _identity_rotation_head(self.p2_head[-1])
        else:
            self.p2_rnn = None
            self.p2_head = None
            with torch.no_grad():
                last = self.p1_head[-1]
                last.weight[n_pos + 2:].mul_(0.1)
                last.bias[n_pos + 2:].copy_(torch.tensor([1.0, 0, 0, 0, 1.0, 0]).repeat(NUM_JOINTS))

    # ----------------------------------------------------------------------------------
    def features(self, inputs: torch.Tensor, standing_height: torch.Tensor | None = None
                 ) -> torch.Tensor:
        """Raw features -> un-normalised network features (head height / standing height)."""
        if not self.uses_standing_height:
            return inputs
        if standing_height is None:
            raise ValueError("this model needs standing_height (B, 1)")
        return scale_head_height(inputs, standing_height)

    def set_normalization(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.in_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.in_std.copy_(torch.as_tensor(std, dtype=torch.float32))

    def set_body_normalization(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.body_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.body_std.copy_(torch.as_tensor(std, dtype=torch.float32))

    def forward(self, inputs: torch.Tensor, standing_height: torch.Tensor | None = None,
                body: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        spec = self.spec
        x = (self.features(inputs, standing_height) - self.in_mean) / self.in_std
        w = self.window
        head = x[..., 0:1]                                         # (B, W, 1)
        per = x[..., 1:].reshape(-1, w, NUM_IMUS, PER_IMU)         # (B, W, 6, 7)
        quats = per[..., :4]
        imu = per if spec.use_acc else quats
        imu_flat = imu.flatten(2)
        frame = torch.cat([head, imu_flat], dim=-1) if spec.use_head else imu_flat

        out = None
        if spec.encoder == "fc":
            p1 = self.p1_head(frame.flatten(1))
        else:
            if spec.encoder == "none":
                seq = imu_flat
            else:
                assert self.encoder is not None
                seq = self.encoder(imu)
            parts = [seq]
            if spec.use_head:
                parts.append(head)
            if spec.current_frame:
                parts.append(frame[:, self.centre:self.centre + 1].expand(-1, w, -1))
            if self.uses_body:
                if body is None:
                    raise ValueError("this model needs body (B, 32)")
                b = (body - self.body_mean) / self.body_std
                parts.append(b.unsqueeze(1).expand(-1, w, -1))
            out, _ = self.rnn(torch.cat(parts, dim=-1))
            p1 = self.p1_head(out[:, self.centre])

        n_pos = (NUM_JOINTS - 1) * 3
        pos_unit = p1[:, :n_pos]
        velocity = p1[:, n_pos:n_pos + 2]
        if spec.p2:
            parts = [pos_unit.unsqueeze(1).expand(-1, w, -1), quats.flatten(2)]
            if spec.use_head:
                parts.append(head)
            if self.p2_reads_p1:
                assert out is not None
                parts.append(out)
            out2, _ = self.p2_rnn(torch.cat(parts, dim=-1))
            r6 = self.p2_head(out2[:, -1])
        else:
            r6 = p1[:, n_pos + 2:]

        pos = pos_unit.reshape(-1, NUM_JOINTS - 1, 3)
        if self.uses_standing_height:
            pos = pos * standing_height.reshape(-1, 1, 1)
        # Root row = 0: a fixed (21, 20) embedding keeps the joint axis static in the graph.
        positions = torch.matmul(self.embed_joints, pos)
        rotations = rotation_6d_to_matrix(r6.reshape(-1, NUM_JOINTS, 6))
        return positions, velocity, rotations


def build_model(settings: TrainSettings, stored_offsets: list[int]) -> PoseNet:
    """The network for ``settings.variant`` on the shards' window (it picks its subset)."""
    return PoseNet(settings, used_offsets(list(stored_offsets), settings.spec,
                                         settings.window_offsets))


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
