import os
import secrets
import sys

import pytest

from fusion_poser_ros.paths import data_dir


@pytest.fixture(scope="module")
def ros_env(tmp_path_factory):
    """Environment for ROS 2 processes of one test module: discovery on loopback only, a
    random ROS_DOMAIN_ID (concurrent runs cannot hear each other), logs in a temporary
    folder. Also set in this process, for listeners the tests run in it."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(1 + secrets.randbelow(232))
    env["ROS_LOG_DIR"] = str(tmp_path_factory.mktemp("ros_log"))
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID",
                                           "ROS_LOG_DIR", "AMENT_PREFIX_PATH")})
    return env


@pytest.fixture(scope="session")
def data():
    d = data_dir()
    if not (d / "README.md").exists():
        pytest.fail(f"shared mocap data not found at {d} (set FUSION_POSER_DATA)")
    return d


def make_bandai_shards(data, root, names, config_path=None):
    """Shards of a few real Bandai-1 takes (copied into ``root``); returns the manifest
    and the shard folder. Shared by the training and export tests. config_path: a synth
    config (default: config/synth.yaml)."""
    import shutil

    from fusion_poser_ros.synth.shards import synthesize_shards

    src = root / "bandai1" / "data"
    src.mkdir(parents=True)
    for name in names:
        shutil.copy(data / "bandai1" / "data" / f"{name}.bvh", src / f"{name}.bvh")
    out = root / "shards"
    return synthesize_shards([src.parent], out, config_path, jobs=1), out


# A network small enough to train a few steps in a test (the export and body-input tests).
TINY_NET = {"model.convlstm_channels": 8, "model.rnn_hidden": 32, "model.rnn_layers": 2,
            "model.p2_hidden": 24, "model.head_hidden": 64, "batch_size": 64, "threads": 1,
            "max_steps": 3}


def train_tiny(shards, out, overrides=None):
    """One epoch (three steps) of ``TINY_NET`` on ``shards`` into ``out``; its last.pt."""
    from fusion_poser_ros.model import settings as S
    from fusion_poser_ros.model import train as T

    T.run(S.DEFAULT_PATH, dict(TINY_NET, data_dir=str(shards), out_dir=str(out), epochs=1,
                               **(overrides or {})), quiet=True)
    return out / "last.pt"
