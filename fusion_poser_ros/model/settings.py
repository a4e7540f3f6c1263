"""Typed training settings (``config/train.yaml``) and the model variants. No torch here.

Read with ``config.load`` (unknown keys are refused, file and key named). ``VARIANTS`` maps
each variant name (one config switch: ``variant:``) to what it changes, so the networks,
the trainer, the exporter and the benchmark all read one table:

| variant        | P1 encoder                  | head height | acc | window          | P2  |
|----------------|-----------------------------|-------------|-----|-----------------|-----|
| fusion_poser   | ConvLSTM over IMUs x frames | yes         | yes | all offsets     | yes |
| fc             | fully connected on window   | yes         | yes | all offsets     | yes |
| conv_rnn       | per-frame conv, no recurrence | yes       | yes | all offsets     | yes |
| birnn          | none (features straight in) | yes         | yes | all offsets     | yes |
| only_current   | ConvLSTM                    | yes         | yes | offset 0 only   | yes |
| non_head       | ConvLSTM                    | no          | yes | all offsets     | yes |
| non_acc        | ConvLSTM                    | yes         | no  | all offsets     | yes |
| dip            | none, biLSTM on 6 IMUs only | no          | yes | all offsets     | no  |
| low_latency    | ConvLSTM                    | yes         | yes | offsets <= 1    | yes |

The first seven follow the paper's Table 1 ablations (Kim & Lee 2022, sec. 4; the
paper's names: FC, Conv+RNN, biRNN without conv, only current frame, non-head, non-acc,
full model). ``dip`` is a DIP-style peer (Huang et al. 2018: a bidirectional LSTM on the
IMU orientations and accelerations alone, no head tracker); it has no P2 (one biLSTM,
three output heads). ``low_latency`` keeps only the stored window frames with offset <= 1,
so its lookahead is at most 1 frame (33 ms at 30 Hz).

Variants without head height (``non_head``, ``dip``) also take no standing height: the
standing height is measured by the head tracker, and the ablation asks what the head
tracker's information is worth, so none of it may leak in.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .. import config

DEFAULT_PATH = config.CONFIG_DIR / "train.yaml"
CHECKPOINT_FORMAT = 1


@dataclass(frozen=True)
class VariantSpec:
    encoder: str              # convlstm | conv | none | fc
    use_head: bool = True     # head-height feature (and the standing height) in
    use_acc: bool = True      # accelerations in
    window: str = "all"       # all | current | causal (offsets <= max_offset)
    max_offset: int = 1       # for window == causal: largest offset kept (frames)
    p2: bool = True           # separate rotation network P2 (else: heads on P1's features)
    current_frame: bool = True  # P1's RNN also sees the current frame at every step


VARIANTS: dict[str, VariantSpec] = {
    "fusion_poser": VariantSpec(encoder="convlstm"),
    "fc": VariantSpec(encoder="fc"),
    "conv_rnn": VariantSpec(encoder="conv"),
    "birnn": VariantSpec(encoder="none"),
    "only_current": VariantSpec(encoder="convlstm", window="current"),
    "non_head": VariantSpec(encoder="convlstm", use_head=False),
    "non_acc": VariantSpec(encoder="convlstm", use_acc=False),
    "dip": VariantSpec(encoder="none", use_head=False, p2=False, current_frame=False),
    "low_latency": VariantSpec(encoder="convlstm", window="causal", max_offset=1),
}
DEFAULT_VARIANT = "fusion_poser"


def variant_spec(name: str) -> VariantSpec:
    if name not in VARIANTS:
        raise config.ConfigError(f"unknown variant {name!r} (known: {', '.join(VARIANTS)})")
    return VARIANTS[name]


def used_offsets(stored: list[int], spec: VariantSpec,
                 chosen: list[int] | None = None) -> list[int]:
    """The subset of the shards' window offsets a variant uses (always contains 0).

    ``chosen`` (``window_offsets`` of the settings): the run reads only these of the stored
    frames, so one set of shards with a wide window serves runs with narrower ones; the
    variant's rule (e.g. causal) then applies to them.
    """
    stored = [int(f) for f in stored]
    if 0 not in stored:
        raise ValueError(f"window offsets {stored} lack the current frame (offset 0)")
    if chosen is not None:
        missing = [int(f) for f in chosen if int(f) not in stored]
        if missing:
            raise ValueError(f"window_offsets {list(chosen)}: the shards store {stored}, "
                             f"not {missing}")
        stored = [int(f) for f in chosen]
    if spec.window == "all":
        return stored
    if spec.window == "current":
        return [0]
    if spec.window == "causal":
        return [f for f in stored if f <= spec.max_offset]
    raise ValueError(f"unknown window kind {spec.window!r}")


@dataclass
class ModelSettings:
    """Network sizes (all variants read the ones that apply to them)."""

    convlstm_channels: int = 16   # hidden channels per IMU of the ConvLSTM (and the conv)
    conv_kernel: int = 3          # kernel over the IMU axis (head, pelvis, wrists, legs)
    rnn_hidden: int = 96          # P1's bidirectional LSTM, per direction
    rnn_layers: int = 2
    p2_hidden: int = 64           # P2's LSTM
    fc_hidden: int = 256          # the fc variant's hidden width
    head_hidden: int = 128        # MLP between the recurrent features and the outputs
    dropout: float = 0.0
    # "standing_height": head height enters as a fraction of the user's standing height and
    # positions come out as fractions of it, scaled back to metres inside the model (a
    # second model input). "none": raw metres in and out (forced for variants without head).
    body_size: str = "standing_height"
    # P2 also reads P1's recurrent features at every window frame (its biLSTM output, which
    # has seen every IMU's acceleration too), not only P1's positions and the orientations
    # as in the paper. A lever for the joint angles (the DIP-style peer, whose rotations come
    # from such features, has the better angles: docs/results.md).
    p2_reads_p1_features: bool = False
    # P1's biLSTM also reads the user's proportions (``body_proportions``: the bones over
    # the rest height) at every window frame, a third model input ``body``. The sensors
    # alone carry a body's size only through the standing height (docs/results.md).
    body_input: bool = False

    def check(self, where: str) -> None:
        if self.body_size not in ("standing_height", "none"):
            raise config.ConfigError(f"{where}.body_size: 'standing_height' or 'none', "
                                     f"got {self.body_size!r}")
        for name in ("convlstm_channels", "conv_kernel", "rnn_hidden", "rnn_layers",
                     "p2_hidden", "fc_hidden", "head_hidden"):
            if getattr(self, name) < 1:
                raise config.ConfigError(f"{where}.{name}: must be >= 1")
        if self.conv_kernel % 2 == 0:
            raise config.ConfigError(f"{where}.conv_kernel: must be odd (same padding)")
        if not 0.0 <= self.dropout < 1.0:
            raise config.ConfigError(f"{where}.dropout: must be in [0, 1)")


LOSS_DISTANCES = ("squared", "euclidean")


@dataclass
class LossWeights:
    """loss = positions * mean squared joint distance (m^2, 21 joints)
    + root_velocity * mean squared velocity error ((m/s)^2)
    + rotations * mean squared Frobenius distance of the rotation matrices (21 joints).

    ``distance: euclidean`` takes each distance unsquared (m, m/s, Frobenius): the position
    term is then the MPJPE the evaluation reports, and a large error pulls no harder than a
    small one."""

    positions: float = 1.0
    root_velocity: float = 0.05
    rotations: float = 0.05
    distance: str = "squared"         # squared | euclidean

    def check(self, where: str) -> None:
        if self.distance not in LOSS_DISTANCES:
            raise config.ConfigError(f"{where}.distance: one of {LOSS_DISTANCES}, got "
                                     f"{self.distance!r}")


@dataclass
class AugmentSettings:
    # Probability of mirroring a window left <-> right (swap sides, reflect y). The
    # canonical T-pose bone frames are all identity, so a mirrored orientation is M R M.
    mirror: float = 0.5
    # Relative std of the error in the user's standing height (from a calibration pose).
    standing_height_jitter: float = 0.01
    # Std of Gaussian noise added to the normalised inputs (0: off; shards carry sensor noise).
    input_noise: float = 0.0
    # With model.body_input: probability that a window's body input is the default
    # skeleton's (``body_proportions.DEFAULT``) instead of its own: what a user without a
    # bone file gives the estimator.
    default_body: float = 0.3


@dataclass
class SamplingSettings:
    """Which training windows an epoch draws. Defaults draw each window once, shuffled.

    Otherwise windows are drawn with replacement, a lab's share of an epoch proportional to
    (its windows)^source_power (1: as the data is, 0: every lab alike; Bandai 1 and 2 are
    one lab and one skeleton), and low-pose windows ``low_pose_weight`` times as often.
    """

    source_power: float = 1.0
    low_pose_weight: float = 1.0

    @property
    def uniform(self) -> bool:
        return self.source_power == 1.0 and self.low_pose_weight == 1.0

    def check(self, where: str) -> None:
        if not 0.0 <= self.source_power <= 1.0:
            raise config.ConfigError(f"{where}.source_power: expected 0 to 1")
        if not self.low_pose_weight > 0:
            raise config.ConfigError(f"{where}.low_pose_weight: must be > 0")


@dataclass
class TrainSettings:
    data_dir: str | None = None         # shards (manifest.json); null: <out>/shards
    out_dir: str | None = None          # checkpoints; null: <out>/train/<variant>
    variant: str = DEFAULT_VARIANT
    train_parts: list[str] = field(default_factory=lambda: ["train"])
    val_parts: list[str] = field(default_factory=lambda: ["val"])
    sources: list[str] | None = None    # only these sources (null: all in the manifest)
    epochs: int = 30
    batch_size: int = 256
    lr: float = 1.0e-3
    lr_min_ratio: float = 0.05          # cosine decay to lr * lr_min_ratio
    warmup_steps: int = 100
    weight_decay: float = 0.0
    grad_clip: float = 1.0              # max gradient norm (0: off)
    # > 0: the weights validated, kept (best.pt) and exported are an exponential moving
    # average of the trained ones, updated every step with this decay; 0: the trained ones
    ema_decay: float = 0.0
    seed: int = 0
    threads: int = 0                    # torch intra-op threads per process (0: torch default)
    max_steps: int = 0                  # stop after this many optimiser steps (0: no limit)
    # The window frames this run reads: a subset of the shards' stored offsets (with 0),
    # strictly increasing; null: all of them (the variant's rule applies either way).
    window_offsets: list[int] | None = None
    # best.pt: lowest validation MPJPE as the unweighted mean over labs (lab_mean), or
    # over all windows (overall: mostly Bandai's one body)
    select_by: str = "lab_mean"
    model: ModelSettings = field(default_factory=ModelSettings)
    loss: LossWeights = field(default_factory=LossWeights)
    augment: AugmentSettings = field(default_factory=AugmentSettings)
    sampling: SamplingSettings = field(default_factory=SamplingSettings)

    def check(self, where: str) -> None:
        variant_spec(self.variant)
        self.model.check(f"{where}.model")
        if self.epochs < 1 or self.batch_size < 1:
            raise config.ConfigError(f"{where}: epochs and batch_size must be >= 1")
        if self.lr <= 0:
            raise config.ConfigError(f"{where}.lr: must be > 0")
        if not 0.0 <= self.ema_decay < 1.0:
            raise config.ConfigError(f"{where}.ema_decay: must be in [0, 1) (0: off)")
        if "test" in self.train_parts or "test" in self.val_parts:
            raise config.ConfigError(f"{where}: the test split is never used for training, "
                                     f"normalisation or model selection")
        if not 0.0 <= self.augment.mirror <= 1.0:
            raise config.ConfigError(f"{where}.augment.mirror: a probability in [0, 1]")
        if not 0.0 <= self.augment.default_body <= 1.0:
            raise config.ConfigError(f"{where}.augment.default_body: a probability in [0, 1]")
        if self.model.body_input and (not self.uses_standing_height
                                      or self.spec.encoder == "fc"):
            raise config.ConfigError(f"{where}.model.body_input: needs a recurrent variant "
                                     f"with the standing-height input ({self.variant!r} is not)")
        self.sampling.check(f"{where}.sampling")
        self.loss.check(f"{where}.loss")
        offs = self.window_offsets
        if offs is not None and (0 not in offs or sorted(set(offs)) != list(offs)):
            raise config.ConfigError(f"{where}.window_offsets: strictly increasing frame "
                                     f"offsets including 0, got {offs}")
        if self.select_by not in ("lab_mean", "overall"):
            raise config.ConfigError(f"{where}.select_by: lab_mean or overall, got "
                                     f"{self.select_by!r}")

    @property
    def spec(self) -> VariantSpec:
        return variant_spec(self.variant)

    @property
    def uses_standing_height(self) -> bool:
        return self.spec.use_head and self.model.body_size == "standing_height"


def apply_overrides(data: dict, overrides: dict | None) -> dict:
    """Set dotted keys (``model.rnn_hidden``) in a plain config dict; unknown ones fail later."""
    for key, value in (overrides or {}).items():
        node = data
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise config.ConfigError(f"override {key!r}: {p!r} is not a section")
        node[parts[-1]] = value
    return data


def load_settings(path: str | Path | None = None, overrides: dict | None = None
                  ) -> TrainSettings:
    """Read and check ``config/train.yaml`` (or ``path``) with dotted-key overrides."""
    import yaml

    path = Path(path) if path is not None else DEFAULT_PATH
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise config.ConfigError(f"{path}: not valid YAML: {e}") from None
    except OSError as e:
        raise config.ConfigError(f"{path}: {e.strerror}") from None
    data = apply_overrides(data, overrides)
    settings = config.from_dict(TrainSettings, data, str(path))
    settings.check(str(path))
    return settings


def from_plain(data: dict, where: str = "checkpoint") -> TrainSettings:
    """Settings back from the plain dict a checkpoint carries."""
    settings = config.from_dict(TrainSettings, data, where)
    settings.check(where)
    return settings
