"""atomic.py (a reader sees the old file or the new one) and config.source_field (the file
settings were read from, declared, never a key of the file, never in to_dict)."""

from __future__ import annotations

import pytest

from fusion_poser_ros import config
from fusion_poser_ros.atomic import atomic_path, write_atomic
from fusion_poser_ros.runtime.settings import load_estimator_settings


def test_write_atomic_replaces_whole_files_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "sub" / "report.json"
    write_atomic(path, "old")
    write_atomic(path, b"new")
    assert path.read_text() == "new"
    assert sorted(p.name for p in path.parent.iterdir()) == ["report.json"]


def test_a_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "picture.png"
    write_atomic(path, "old")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        assert tmp.suffix == ".png" and tmp.parent == path.parent   # the writer sees .png
        tmp.write_text("half of a new fi")
        raise RuntimeError("the writer died")
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["picture.png"]


def test_settings_record_their_file_in_a_declared_field(tmp_path):
    src = config.CONFIG_DIR / "estimator.yaml"
    settings = load_estimator_settings(src)
    assert settings.source == str(src)
    assert settings.replaced(rate_hz=60.0).source == str(src)        # kept by replace
    assert "source" not in config.to_dict(settings)                  # a machine's path
    # The model path is relative to the file's folder.
    assert settings.model_path() == src.parent / settings.model
    # Not a key a file can set.
    bad = tmp_path / "estimator.yaml"
    bad.write_text(src.read_text() + "\nsource: elsewhere.yaml\n")
    with pytest.raises(config.ConfigError, match="unknown key 'source'"):
        load_estimator_settings(bad)


def test_a_settings_file_extends_another_naming_only_what_differs(tmp_path):
    """config/estimator_low_latency.yaml is estimator.yaml with another model and window;
    mappings merge key by key, a loop or a non-mapping base is refused naming the files."""
    from fusion_poser_ros.config import ConfigError
    from fusion_poser_ros.runtime.settings import DEFAULT_PATH, load_estimator_settings

    low = load_estimator_settings(DEFAULT_PATH.parent / "estimator_low_latency.yaml")
    base = load_estimator_settings()
    assert low.window_offsets == [-15, -10, -7, -4, -2, -1, 0]
    assert low.model_path().name == "fusion_poser_low_latency_int8.onnx"
    assert low.sites == base.sites and low.skeleton == base.skeleton
    assert low.output_filter.enabled and not base.output_filter.enabled
    assert low.output_filter.d_cutoff_hz == base.output_filter.d_cutoff_hz   # merged key by key
    many = load_estimator_settings(DEFAULT_PATH.parent / "estimator_many_bodies.yaml")
    assert many.model_path().name == "fusion_poser_low_latency_single.onnx"   # two levels
    assert many.window_offsets == low.window_offsets and many.output_filter.enabled
    (tmp_path / "a.yaml").write_text(f"extends: {DEFAULT_PATH}\noutput_filter:\n  beta: 7.0\n")
    a = load_estimator_settings(tmp_path / "a.yaml")
    assert a.output_filter.beta == 7.0
    assert a.output_filter.min_cutoff_hz == base.output_filter.min_cutoff_hz   # merged
    (tmp_path / "b.yaml").write_text("extends: c.yaml\n")
    (tmp_path / "c.yaml").write_text("extends: b.yaml\n")
    with pytest.raises(ConfigError, match="extends itself"):
        load_estimator_settings(tmp_path / "b.yaml")
    (tmp_path / "d.yaml").write_text("extends: e.yaml\n")
    (tmp_path / "e.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match=r"e\.yaml: expected a mapping \(extended by"):
        load_estimator_settings(tmp_path / "d.yaml")
