"""An ensemble of trained ``PoseNet`` members as one network with the members side by side
in its tensors, for export: the same function as ``export.Ensemble`` (a test holds the two
equal), in about a third of the graph's operations.

Why: ONNX Runtime spends most of an ensemble's time on its ~190 small operations per member
(the ConvLSTM's gates are unrolled over the window), a few microseconds each, and little on
the arithmetic. Here the ConvLSTM of every member is one grouped convolution per frame
(``groups`` = members), the heads are batched matrix products over a leading member axis,
and the normalisation, 6D decoding and averaging run once; only the LSTMs stay one
operation per member (ONNX's LSTM has no group axis).
"""

from __future__ import annotations

import torch
from torch import nn

from .networks import (
    NUM_IMUS,
    NUM_JOINTS,
    PER_IMU,
    ConvLSTM,
    PoseNet,
    lstm_cell,
    rotation_6d_to_matrix,
    scale_head_height,
)


def _stack_mlp(mlps: list[nn.Sequential]) -> nn.ParameterList:
    """The members' Linear-ReLU-(Dropout)-Linear heads as (M, in, out) weights and (M, 1,
    out) biases: [w1, b1, w2, b2]."""
    first, last = [s[0] for s in mlps], [s[-1] for s in mlps]
    return nn.ParameterList([
        nn.Parameter(torch.stack([lin.weight.detach().t() for lin in first]), False),
        nn.Parameter(torch.stack([lin.bias.detach()[None] for lin in first]), False),
        nn.Parameter(torch.stack([lin.weight.detach().t() for lin in last]), False),
        nn.Parameter(torch.stack([lin.bias.detach()[None] for lin in last]), False)])


def _mlp(p: nn.ParameterList, x: torch.Tensor) -> torch.Tensor:
    """(M, B, in) through the stacked heads (eval: dropout is the identity)."""
    return torch.relu(torch.matmul(x, p[0]) + p[1]) @ p[2] + p[3]


def _grouped_conv(convs: list[nn.Conv1d]) -> nn.Conv1d:
    first = convs[0]
    m = len(convs)
    g = nn.Conv1d(first.in_channels * m, first.out_channels * m, first.kernel_size[0],
                  padding=first.padding[0], groups=m, bias=first.bias is not None)
    with torch.no_grad():
        g.weight.copy_(torch.cat([c.weight for c in convs]))
        if first.bias is not None:
            g.bias.copy_(torch.cat([c.bias for c in convs]))
    g.requires_grad_(False)
    return g


def groupable(members: list[PoseNet]) -> str:
    """Empty when ``members`` can be grouped, else why not."""
    first = members[0]
    if not isinstance(first.encoder, ConvLSTM) or first.rnn is None:
        return f"variant {first.variant!r} has no ConvLSTM + LSTM P1"
    if any(m.uses_body for m in members):
        return "its members read the body input (not grouped)"
    shapes = {k: v.shape for k, v in first.state_dict().items()}
    for m in members[1:]:
        if (m.spec != first.spec or m.window_offsets != first.window_offsets
                or m.p2_reads_p1 != first.p2_reads_p1
                or m.uses_standing_height != first.uses_standing_height
                or {k: v.shape for k, v in m.state_dict().items()} != shapes):
            return "members differ in variant, window or layer sizes"
    return ""


class GroupedEnsemble(nn.Module):
    """``export.Ensemble(members)`` computed with the members side by side (eval only)."""

    def __init__(self, members: list[PoseNet]):
        super().__init__()
        why = groupable(members)
        if why:
            raise ValueError(f"cannot group these ensemble members: {why}")
        first = members[0]
        self.members = len(members)
        self.spec = first.spec
        self.window_offsets = first.window_offsets
        self.window = first.window
        self.centre = first.centre
        self.uses_standing_height = first.uses_standing_height
        self.uses_body = False          # body-input members are not grouped (groupable)
        self.p2_reads_p1 = first.p2_reads_p1
        self.hidden = first.encoder.hidden
        # (M, 1, 1, F): used as they are, so the graph keeps them under these names
        # (onnx_members reads them back).
        self.register_buffer("in_mean", torch.stack([m.in_mean for m in members])[:, None, None])
        self.register_buffer("in_std", torch.stack([m.in_std for m in members])[:, None, None])
        self.register_buffer("embed_joints", first.embed_joints.clone())
        self.x2g = _grouped_conv([m.encoder.x2g for m in members])
        self.h2g = _grouped_conv([m.encoder.h2g for m in members])
        self.rnns = nn.ModuleList([m.rnn for m in members])
        self.p1_head = _stack_mlp([m.p1_head for m in members])
        if first.spec.p2:
            self.p2_rnns = nn.ModuleList([m.p2_rnn for m in members])
            self.p2_head = _stack_mlp([m.p2_head for m in members])
        self.eval()

    def small_per_member(self, elements: int) -> frozenset[str]:
        """Graph names of the stacked tensors of which one member holds fewer than
        ``elements`` (its biases, normalisation): ``export.store_half`` keeps such small
        tensors float32 in a single network, so the grouped file keeps them too and
        computes what the members' own files do."""
        named = list(self.named_parameters()) + list(self.named_buffers())
        return frozenset(f"model.{name}" for name, t in named
                         if not name.startswith(("rnns.", "p2_rnns.", "embed_joints"))
                         and t.numel() // self.members < elements)

    def _convlstm(self, imu: torch.Tensor) -> torch.Tensor:
        """(M, B, W, N, C) -> (M, B, W, H * N): every member's ConvLSTM at once."""
        m, w, n, c = imu.shape[0], imu.shape[2], imu.shape[3], imu.shape[4]
        h_dim = self.hidden
        gx = self.x2g(imu.permute(1, 2, 0, 4, 3).reshape(-1, m * c, n))
        gx = gx.reshape(-1, w, m, 4, h_dim, n)
        h = c_state = None
        outs = []
        for t in range(w):
            g = gx[:, t]
            if h is not None:
                g = g + self.h2g(h.reshape(-1, m * h_dim, n)).reshape(-1, m, 4, h_dim, n)
            h, c_state = lstm_cell(*g.unbind(2), c_state)
            outs.append(h.reshape(-1, m, h_dim * n))
        return torch.stack(outs, dim=2).transpose(0, 1)

    def forward(self, inputs: torch.Tensor, standing_height: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        spec, w, m = self.spec, self.window, self.members
        if self.uses_standing_height:
            if standing_height is None:
                raise ValueError("this model needs standing_height (B, 1)")
            inputs = scale_head_height(inputs, standing_height)
        x = (inputs.unsqueeze(0) - self.in_mean) / self.in_std
        head = x[..., 0:1]                                         # (M, B, W, 1)
        per = x[..., 1:].reshape(m, -1, w, NUM_IMUS, PER_IMU)
        quats = per[..., :4]
        imu = per if spec.use_acc else quats
        imu_flat = imu.flatten(3)
        frame = torch.cat([head, imu_flat], dim=-1) if spec.use_head else imu_flat
        parts = [self._convlstm(imu)]
        if spec.use_head:
            parts.append(head)
        if spec.current_frame:
            parts.append(frame[:, :, self.centre:self.centre + 1].expand(-1, -1, w, -1))
        seq = torch.cat(parts, dim=-1)
        out = torch.stack([rnn(seq[k])[0] for k, rnn in enumerate(self.rnns)])
        p1 = _mlp(self.p1_head, out[:, :, self.centre])           # (M, B, n)
        n_pos = (NUM_JOINTS - 1) * 3
        pos_unit = p1[..., :n_pos]
        velocity = p1[..., n_pos:n_pos + 2]
        if spec.p2:
            parts = [pos_unit.unsqueeze(2).expand(-1, -1, w, -1), quats.flatten(3)]
            if spec.use_head:
                parts.append(head)
            if self.p2_reads_p1:
                parts.append(out)
            seq2 = torch.cat(parts, dim=-1)
            last = torch.stack([rnn(seq2[k])[0][:, -1] for k, rnn in enumerate(self.p2_rnns)])
            r6 = _mlp(self.p2_head, last)
        else:
            r6 = p1[..., n_pos + 2:]
        pos = pos_unit.reshape(m, -1, NUM_JOINTS - 1, 3)
        if self.uses_standing_height:
            pos = pos * standing_height.reshape(1, -1, 1, 1)
        positions = torch.matmul(self.embed_joints, pos.mean(0))
        rot = rotation_6d_to_matrix(r6.reshape(m, -1, NUM_JOINTS, 6)).mean(0)
        rot = rotation_6d_to_matrix(torch.cat([rot[..., :, 0], rot[..., :, 1]], -1))
        return positions, velocity.mean(0), rot
