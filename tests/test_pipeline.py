"""The whole chain as a user runs it: `reinead demo` and `reinead train` on the tiny preset."""

import json
import subprocess
import sys

import pytest

from reinead.config import apply_overrides
from reinead.errors import ConfigError
from reinead.pipeline import RunConfig, load_run_config, preset


def reinead(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "reinead", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


@pytest.mark.slow
def test_demo_on_the_tiny_preset_writes_the_promised_report(tmp_path):
    out = tmp_path / "demo"
    result = reinead("demo", "--preset", "tiny", "--out", str(out), "--set", "world.image_size=32")
    assert result.returncode == 0, result.stderr[-2000:]
    report = json.loads((out / "results.json").read_text())
    assert set(report["defenders"]) == {"undefended", "random_movement", "rein_ead_single_view", "rein_ead"}
    for figures in report["defenders"].values():
        assert 0 <= figures["clean_accuracy"] <= 1
        assert set(figures["asr"]) == {"mim", "eot", "usp"}
        assert all(0 <= value <= 1 for value in figures["asr"].values())
    for name in ("results.md", "accuracy_per_step.png", "episode.png", "contact_sheet.png", "metrics.jsonl"):
        assert (out / name).is_file(), name
    assert "| rein_ead |" in result.stdout


@pytest.mark.slow
def test_train_refuses_to_overwrite_and_resumes(tmp_path):
    out = tmp_path / "run"
    first = reinead("train", "--preset", "tiny", "--out", str(out), "--set", "online.iterations=2")
    assert first.returncode == 0, first.stderr[-2000:]
    assert (out / "checkpoints" / "defender_online.pt").is_file()
    again = reinead("train", "--preset", "tiny", "--out", str(out))
    assert again.returncode == 2 and "--resume" in again.stderr
    other = reinead("train", "--preset", "tiny", "--out", str(out), "--resume")  # another config
    assert other.returncode == 2 and "another config" in other.stderr
    resumed = reinead("train", "--preset", "tiny", "--out", str(out), "--resume", "--set", "online.iterations=2")
    assert resumed.returncode == 0, resumed.stderr[-2000:]


def test_config_file_and_overrides(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text("online:\n  iterations: 7\n  reward: entropy\ndynamics:\n  yaw_range: [-20, 20]\n")
    config = load_run_config("tiny", path, ["offline.lr=0.01"])
    assert config.online.iterations == 7 and config.online.reward == "entropy"
    assert config.dynamics.yaw_range == (-20, 20) and config.offline.lr == 0.01
    assert config.world == preset("tiny").world  # untouched sections keep the preset
    with pytest.raises(ConfigError, match="has no field iterationz"):
        apply_overrides(RunConfig, config, ["online.iterationz=3"])
    with pytest.raises(ConfigError, match="inverted"):
        apply_overrides(RunConfig, config, ["dynamics.pitch_range=[30, 0]"])
    path.write_text("online: [1, 2]\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_run_config("tiny", path, [])


def test_a_device_this_machine_lacks_is_refused_before_anything_is_written(tmp_path):
    result = reinead("demo", "--preset", "tiny", "--out", str(tmp_path / "d"), "--device", "cuda:7")
    assert result.returncode == 2 and "device" in result.stderr
    assert not (tmp_path / "d").exists()
    result = reinead("train", "--preset", "tiny", "--out", str(tmp_path / "t"), "--device", "tpu")
    assert result.returncode == 2 and "device" in result.stderr
