"""The run's files: history rows by column name, the NAOqi command, TOML that loads back,
all-or-nothing writing, a failed picture noted instead of losing the run, the verification
line."""

import json
import tomllib

import numpy as np
import pytest

from nao_mjx import config as config_lib
from nao_mjx import nao
from nao_mjx import results as results_lib
from nao_mjx.types import HISTORY_COLUMNS

RESULT = {"object": "box", "true_height_cm": 15.0, "preset": "cpu", "seed": 0}


def _history(rows: int, generations: int = 5) -> np.ndarray:
    history = np.full((generations, len(HISTORY_COLUMNS)), np.nan, np.float32)
    for t in range(rows):
        row = {"generation": t + 1, "best": 0.2 * t, "mean": 0.1 * t, "min": 0.0,
               "diversity": 0.5, "evaluations": 48 * (t + 1), "best_ever": 0.2 * t}
        history[t] = [row[c] for c in HISTORY_COLUMNS]
    return history


def test_history_rows_stop_at_the_first_generation_not_run():
    rows = results_lib.history_rows(_history(3))
    assert [r["generation"] for r in rows] == [1, 2, 3]
    assert rows[2]["evaluations"] == 144 and isinstance(rows[2]["evaluations"], int)
    assert rows[2]["best_ever"] == pytest.approx(0.4)
    assert list(rows[0]) == list(HISTORY_COLUMNS)


def test_naoqi_pose_leaves_the_coupled_joint_to_its_motor():
    joints = np.linspace(-0.5, 0.5, len(nao.JOINT_NAMES))
    pose = results_lib.naoqi_pose(joints)
    assert nao.COUPLED_JOINT not in pose["names"]
    assert len(pose["names"]) == len(nao.JOINT_NAMES) - 1 == len(pose["angleLists"])
    i = nao.JOINT_NAMES.index(pose["names"][3])
    assert pose["angleLists"][3] == pytest.approx(joints[i])


def test_a_runs_config_toml_loads_back_as_the_same_config(tmp_path):
    """config.toml of a run is the resolved config: read back (``config.load_toml``), it is
    the config the run used, presets and overrides included."""
    cfg = config_lib.merge(config_lib.load_preset("cpu"),
                           {"ga": {"time_budget_min": 0.0}, "verify": {"final_hold_s": 12.5}})
    results_lib.write_results(tmp_path, dict(RESULT), [], config_lib.to_dict(cfg),
                              np.zeros(len(nao.JOINT_NAMES)))
    text = (tmp_path / "config.toml").read_text()
    assert tomllib.loads(text) == config_lib.to_dict(cfg)
    assert config_lib.load_toml(tmp_path / "config.toml") == cfg


def test_all_or_nothing_and_a_failed_picture_is_noted(tmp_path):
    rows = results_lib.history_rows(_history(2))
    cfg = config_lib.to_dict(config_lib.Config())
    joints = np.zeros(len(nao.JOINT_NAMES))

    def broken_gl(path):
        raise RuntimeError("no GL here")

    names = results_lib.write_results(tmp_path, dict(RESULT), rows, cfg, joints,
                                      render=broken_gl)
    assert "best_pose.png" not in names and "result.json" in names
    assert "not rendered: no GL here" in json.loads((tmp_path / "result.json").read_text())[
        "best_pose_png"]
    out = tmp_path / "second"

    def full_disk(path):
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError):
        results_lib.write_results(out, dict(RESULT), rows, cfg, joints, render=full_disk)
    assert list(out.iterdir()) == []  # nothing half-written, no temporary folder left


def test_a_result_names_the_object_and_seat_height_its_pose_was_found_at(tmp_path):
    """``--start`` (evolve, atlas): the checked pose of a result.json, and where it was found,
    so that a start from another height is carried to the run's."""
    from nao_mjx import genome as genome_lib
    from nao_mjx import start as start_lib

    genome = genome_lib.posture_genome("Crouch")
    table = results_lib.pose_table(np.asarray(genome_lib.genome_to_joints(genome)))
    path = tmp_path / "result.json"
    path.write_text(json.dumps({"object": "ball", "true_height_cm": 17.5,
                                "discovered_height_cm": 17.4539, "best_pose": table}))
    pose, obj, seat_cm, height_cm, ahead = results_lib.read_start_file(path)
    np.testing.assert_allclose(pose, genome, atol=1e-6)
    assert (obj, seat_cm, height_cm, ahead) == ("ball", 17.4539, 17.5, None)
    np.testing.assert_array_equal(results_lib.read_pose_file(path), pose)
    obj, start = start_lib.from_result(path, ["box", "ball"])
    assert obj == "ball" and (start.seat_height_cm, start.height_cm) == (17.4539, 17.5)
    assert start.source == f"{path} (17.5 cm)"
    with pytest.raises(ValueError, match="a pose for ball, not for box"):
        start_lib.from_result(path, ["box"])
    path.write_text(json.dumps({"best_pose": table, "discovered_height_cm": "17"}))
    assert results_lib.read_start_file(path)[1:] == (None, None, None, None)
