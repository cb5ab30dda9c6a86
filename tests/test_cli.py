"""The command line as a user runs it: files written, errors in one line, non-zero exits."""

import json
import subprocess
import sys

import pytest
from PIL import Image


def reinead(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "reinead", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


def test_render_writes_a_contact_sheet(tmp_path):
    out = tmp_path / "sheets" / "sheet.png"
    result = reinead("render", "--out", str(out), "--size", "32")
    assert result.returncode == 0, result.stderr
    assert str(out) in result.stdout
    sheet = Image.open(out)
    assert sheet.height > 12 * 32 and sheet.width > 10 * 32  # 12 classes x (5 views x 2)
    result = reinead("render", "--out", str(out), "--size", "32", "--shades", "2")
    assert result.returncode == 0 and Image.open(out).height > 24 * 32  # red and cyan of each


@pytest.mark.parametrize(("args", "message"), [
    (["--shape", "blob"], "unknown patch shape 'blob'"),
    (["--fraction", "0.7"], "patch fraction must lie in (0, 0.6]"),
    (["--fraction", "0"], "patch fraction must lie in (0, 0.6]"),
    (["--yaw-range", "10", "-10"], "yaw_range is inverted"),
    (["--pitch-range", "30", "0"], "pitch_range is inverted"),
    (["--size", "8"], "image size must be at least 16"),
    (["--source", "/no/such/folder"], "does not exist"),
    (["--shades", "5"], "shades must be one of 1, 2, 3, 4, 6, not 5"),
    (["--up-axis", "+z"], "up_axis and front_axis turn a mesh folder's files"),
    (["--instance", "-100"], "instance must be 0 or more (the instance-th object of each class), got -100"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, args, message):
    """In-process through `cli.main`, as the user's command runs it (tests/test_bad_input.py also
    runs a share of its cases as real subprocesses)."""
    from reinead.cli import main

    out = tmp_path / "sheet.png"
    assert main(["render", "--out", str(out), *args]) == 2
    error = capsys.readouterr().err
    assert message in error and len(error.strip().splitlines()) == 1
    assert "Traceback" not in error
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_unknown_class_folder_and_faceless_mesh(tmp_path, capsys):
    from reinead.cli import main  # in-process: the real command's refusals are tests/test_bad_input.py's

    (tmp_path / "empty").mkdir()
    assert main(["render", "--out", str(tmp_path / "a.png"), "--source", str(tmp_path / "empty")]) == 2
    assert "no class subfolder" in capsys.readouterr().err
    (tmp_path / "meshes" / "thing").mkdir(parents=True)
    (tmp_path / "meshes" / "thing" / "points.obj").write_text("v 0 0 0\nv 1 0 0\n")
    assert main(["render", "--out", str(tmp_path / "b.png"), "--source", str(tmp_path / "meshes")]) == 2
    assert "test split of the world holds no scene" in capsys.readouterr().err
    assert main(["render", "--out", str(tmp_path / "b.png"), "--source", str(tmp_path / "meshes"),
                 "--split", "train"]) == 2
    assert "no faces" in capsys.readouterr().err


def test_bench_render_prints_json_on_the_last_line():
    result = reinead("bench", "render", "--json", "--batch", "8", "--runs", "2")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    assert figures["batch"] == 8 and figures["seconds_per_batch"] > 0  # the figures agree with each other
    assert figures["observations_per_second"] == pytest.approx(8 / figures["seconds_per_batch"])
    assert figures["ratio_to_raycast"] == pytest.approx(figures["seconds_per_batch"]
                                                        / figures["raycast_seconds_per_batch"])
    assert figures["ratio_to_raycast_processes"] == pytest.approx(figures["seconds_per_batch"]
                                                                  / figures["raycast_processes_seconds_per_batch"])
    assert figures["camera_gradient_ratio"] == pytest.approx(figures["camera_gradient_seconds_per_batch"]
                                                             / figures["texture_gradient_seconds_per_batch"])
    # the render's CPU by thread (Linux): the pool's workers cast and interpolate, the main thread shades
    shares = [figures[f"cpu_{part}_seconds_per_batch"] for part in ("main", "workers", "other")]
    assert min(shares) >= 0 and shares[0] + shares[1] > 0
    assert "CPU per batch: main thread" in result.stdout


def test_bench_training_compares_a_ppo_round_with_an_ead_step():
    result = reinead("bench", "training", "--json", "--batch", "4", "--runs", "1")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    assert set(figures["seconds_per_step"]) == set(figures["peak_mib"]) == {"rein_ead", "ead"}
    assert all(seconds > 0 for seconds in figures["seconds_per_step"].values())
    assert figures["ead_to_rein_ead_seconds"] == pytest.approx(figures["seconds_per_step"]["ead"]
                                                               / figures["seconds_per_step"]["rein_ead"])
    assert "EAD step (through the camera)" in result.stdout


def test_bench_names_its_benchmarks_when_asked_for_another(capsys):
    from reinead.cli import main

    assert main(["bench", "speed"]) == 2
    error = capsys.readouterr().err
    assert "unknown benchmark 'speed'; choose from: render, defender, attacks, training, scale, memory" in error


def test_bench_defender_says_how_many_runs_its_medians_take():
    result = reinead("bench", "defender", "--json", "--runs", "2")
    assert result.returncode == 0, result.stderr
    assert "defender benchmark: median of 2 runs" in result.stdout
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    assert figures["runs"] == 2 and len(figures["step_ms_by_t"]) == 32
