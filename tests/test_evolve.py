"""The command line end to end: outputs, resume, bad input, --help."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nao_mjx import config as config_lib
from nao_mjx import nao
from nao_mjx import video

from conftest import CACHE_DIR

TINY = Path(__file__).resolve().parent / "data" / "tiny.toml"
OUTPUTS = {"result.json", "history.csv", "fitness.png", "best_pose.png", "config.toml",
           "naoqi_pose.json"}
VIDEOS = {"best_pose.mp4", "best_pose.gif"}
# The exit status of a finished run whose result holds less than the target: every tiny run
# (its target, 1.1, is never reached).
BELOW = 3


def evolve(*args, cwd=None, video=False):
    """The CLI in a subprocess; it films its result (``--video``) only with ``video`` (the
    end-to-end run does: the rest of these tests check other things) and starts from random
    poses unless ``--init`` is given (the shipped atlas's start is tested on its own)."""
    env = {**os.environ, "NAO_MJX_JAX_CACHE": str(CACHE_DIR), "MUJOCO_GL": "egl"}
    flags = ("--video",) if video else ()
    if "--help" not in args and "--init" not in args:
        flags += ("--init", "random")
    return subprocess.run([sys.executable, "-m", "nao_mjx.evolve", *map(str, args), *flags],
                          capture_output=True, text=True, env=env, cwd=cwd, timeout=1800)


def _history(out):
    with open(out / "history.csv") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "run"
    proc = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", out,
                  video=True)
    assert proc.returncode == BELOW, proc.stderr[-3000:]
    return out, proc


@pytest.mark.slow
def test_end_to_end_writes_every_output_consistently(full_run):
    out, proc = full_run
    assert OUTPUTS <= {p.name for p in out.iterdir()}
    result = json.loads((out / "result.json").read_text())
    rows = _history(out)
    cfg = config_lib.load_toml(out / "config.toml")  # the resolved config reads back
    assert cfg == config_lib.merge(config_lib.load_toml(TINY, config_lib.load_preset("cpu")), {})
    assert len(rows) == result["generations"] == cfg.ga.generations == 3
    assert [int(r["generation"]) for r in rows] == [1, 2, 3]
    assert int(rows[-1]["evaluations"]) == result["evaluations"] == 4 + 2 * 4  # cmaes: 4 a batch
    assert float(rows[-1]["best_ever"]) == result["search_best_fitness"]
    assert len(result["levels_survived"]) == 6
    passed = 0
    for ok in result["levels_survived"]:
        if not ok:
            break
        passed += 1
    assert result["best_fitness"] == pytest.approx(0.2 * (passed - 1) if passed else 0.0)
    assert result["object"] == "box" and result["true_height_cm"] == 15.0
    assert abs(result["discovered_height_cm"] - 15.0) < 0.5
    from nao_mjx import discover
    from nao_mjx import scene as scene_lib

    scene = scene_lib.build_scene("box", 15.0, physics=cfg.physics, config=cfg.scene)
    # The seat its checks ran at, unrounded: a world at a pose's edge can turn on 1e-6 cm.
    assert result["discovered_height_cm"] == discover.discover_c(scene, cfg.discovery)[0].height_cm
    from nao_mjx import c_placement
    from nao_mjx import results as results_lib

    # How deep its limbs lie inside each other, measured on the pose it writes (0: apart).
    genome = results_lib.genome_of_pose_table(result["best_pose"])
    assert result["limb_overlap_mm"] == c_placement.limb_overlap_mm(
        scene, genome, cfg.fitness, result["discovered_height_cm"]) >= 0.0
    assert result["preset"] == "cpu" and result["seed"] == 0
    assert result["device"].startswith("cpu") and result["versions"]["mujoco"] == "3.17.0"
    assert result["engine"] == "c" and result["worlds_per_pose"] == 2  # auto on a CPU
    v = result["verification"]
    assert v["engine"] == "mujoco-c float64" and v["held_out_worlds"] == 2
    assert len(v["held_out_fitness"]) == 2 and "picture_qpos" not in v
    # Verified: what holds everywhere (the still test included) reaches the search's claim;
    # then every world survived the claimed levels' pushes.
    assert v["verified"] == (v["verified_fitness"] >= result["best_fitness"] - 1e-6)
    assert not v["verified"] or (v["nominal"]["fitness"] >= result["best_fitness"]
                                 and v["held_out_survived"] == 2)
    # The result is the best checked pose; what it holds: the levels every world survived,
    # lowered where a world did not then sit still (the still test).
    lowest = min([v["nominal"]["fitness"]] + v["held_out_fitness"])
    assert v["verified_fitness"] <= lowest
    assert (v["verified_fitness"] == lowest) == (v["verified_levels"] == v["pushed_levels"])
    assert result["holds"].startswith("holds") and "verified F =" in proc.stdout
    assert result["stop_reason"] == "generations" and result["checks"] >= 1
    assert set(result["timings_s"]) == {"start_and_discovery", "start_pose_check",
                                        "initial_set_and_checkpoint", "search"}
    assert not result["result_is_start_pose"]
    pose = result["best_pose"]
    assert list(pose) == list(nao.JOINT_NAMES)
    for name, q in pose.items():
        lo, hi = nao.joint_limits_rad(name)
        assert lo - 1e-6 <= q["rad"] <= hi + 1e-6
        assert q["deg"] == pytest.approx(np.rad2deg(q["rad"]), abs=1e-3)
    naoqi = json.loads((out / "naoqi_pose.json").read_text())
    assert len(naoqi["names"]) == len(naoqi["angleLists"]) == len(naoqi["timeLists"]) == 23
    # Where it was set down (nao_mjx.placement): in the result, its NAOqi file and the summary.
    assert result["seat_offset_x_m"] == 0.0 and naoqi["placement"] == result["placement"]
    assert result["placement"] == "hips over the box's top face's centre"
    assert "placement" in proc.stdout
    assert "RHipYawPitch" not in naoqi["names"]
    for name, angle in zip(naoqi["names"], naoqi["angleLists"]):
        assert angle == pytest.approx(pose[name]["rad"])
    for png in ("fitness.png", "best_pose.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The check of the result, filmed: a frame every 1/25 s of its ladder (tiny: 0.2 s
    # landing, 6 levels of 0.5 s drive + 0.2 s hold, a 0.4 s final hold whose last 0.2 s
    # run 6 times faster), 640 x 480.
    import imageio.v2 as imageio

    assert VIDEOS <= {p.name for p in out.iterdir()}, result.get("best_pose_mp4")
    reader = imageio.get_reader(str(out / "best_pose.mp4"))
    frames = sum(1 for _ in reader)
    assert reader.get_meta_data()["size"] == (640, 480) and reader.get_meta_data()["fps"] == 25
    seconds = 0.2 + 6 * (0.5 + 0.2) + (0.4 - 0.2) / video.FINAL_HOLD_SPEEDUP
    assert abs(frames - (round(seconds * 25) + 1)) <= 2, frames
    assert (out / "best_pose.gif").read_bytes()[:6] == b"GIF89a"
    assert "discovered height" in proc.stderr and "verified F =" in proc.stdout
    assert "MuJoCo C check" in proc.stdout and "fitness: MuJoCo C, float64" in proc.stderr


@pytest.mark.slow
def test_resume_after_interrupt_equals_uninterrupted_run(full_run, tmp_path):
    out_a, _ = full_run
    out = tmp_path / "run"
    first = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", out,
                   "--interrupt-after", "1")
    assert first.returncode == 130, first.stderr[-3000:]
    assert "continue with --resume" in first.stderr
    assert not (out / "result.json").exists()  # an interrupted run writes no results
    second = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", out,
                    "--resume")
    assert second.returncode == BELOW, second.stderr[-3000:]
    assert "resumed at generation 2" in second.stderr
    assert _history(out) == _history(out_a)  # bit-identical: CSV holds float32 reprs
    a = json.loads((out_a / "result.json").read_text())
    b = json.loads((out / "result.json").read_text())
    assert a["best_pose"] == b["best_pose"] and a["best_fitness"] == b["best_fitness"]
    assert b["resumed"] and not a["resumed"]


@pytest.mark.slow
def test_checkpoint_of_another_run_or_damaged_is_refused(full_run, tmp_path):
    out_a, _ = full_run
    other = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", out_a,
                   "--resume", "--seed", "7")
    assert other.returncode == 2 and "another run" in other.stderr and "seed" in other.stderr
    # one line, and before the minutes of discovery and compiles
    assert other.stderr.strip().count("\n") == 0 and "discovering" not in other.stderr
    # A damaged copy: every file of the checkpoints truncated.
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(out_a, broken)
    (broken / "result.json").unlink()
    for path in (broken / "checkpoints").rglob("*"):
        if path.is_file():
            path.write_bytes(b"")
    damaged = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", broken,
                     "--resume")
    assert damaged.returncode == 2 and "damaged" in damaged.stderr, damaged.stderr[-2000:]
    assert damaged.stderr.strip().count("\n") == 0 and "discovering" not in damaged.stderr
    assert not (broken / "result.json").exists()


@pytest.mark.parametrize("args,message", [
    (["--object", "chair", "--height", "15"], "unknown object 'chair'"),
    (["--object", "box", "--height", "tall"], "height must be a number"),
    (["--object", "box", "--height", "40"], "outside the accepted range"),
    (["--object", "box", "--height", "15", "--population", "-3"], "--population must be >= 1"),
    (["--object", "box", "--height", "15", "--generations", "x"], "must be an integer"),
    (["--object", "box", "--height", "15", "--preset", "huge"], "unknown preset"),
    (["--object", "box", "--height", "15", "--bogus"], "unrecognized arguments: --bogus"),
    (["--object", "box"], "the following arguments are required: --height"),
    (["--object", "box", "--height", "15", "--engine", "warp"], "--engine must be one of"),
    (["--object", "box", "--height", "15", "--seed", "4294967296"], "must be <= 4294967295"),
    (["--object", "box", "--height", "15", "--seed", "1_5"], "must be an integer"),
    (["--object", "box", "--height", "1_5"], "height must be a number"),
    (["--object", "box", "--height", "\uff11\uff15"], "height must be a number"),
    (["--object", "box", "--height", "15", "--population", "65536"], "GiB"),
    (["--object", "box", "--height", "99", "--coordinator", "127.0.0.1:9",
      "--num-processes", "2", "--process-id", "0"], "outside the accepted range"),
    (["--object", "box", "--height", "15", "--coordinator", "127.0.0.1:99999",
      "--num-processes", "2", "--process-id", "0"], "a port in 1..65535"),
    (["--object", "box", "--height", "15", "--time-budget", "-1"], "--time-budget must be"),
    (["--object", "box", "--height", "15", "--time-budget", "soon"], "--time-budget must be"),
    (["--object", "box", "--height", "15", "--generations", "2147483647"],
     "ga.generations = 2147483647 is outside"),
    (["--object", "box", "--height", "15", "--preset", ""], "unknown preset ''"),
    (["--object", "box", "--height", "15", "--config", ""], "an empty path names no file"),
    (["--object", "box", "--height", "15", "--init", "atlas2"], "--init must be atlas or random"),
])
def test_bad_input_exit_2_one_line_nothing_written(tmp_path, args, message):
    out = tmp_path / "out"
    proc = evolve(*args, "--out", out)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and proc.stderr.startswith("error: ")
    assert not out.exists()


@pytest.mark.parametrize("env,message", [
    ({"JAX_PLATFORMS": "bogus"}, "JAX could not start a backend"),
    ({"JAX_PLATFORMS": "tpu"}, "JAX could not start a backend"),
    ({"MUJOCO_GL": "bogus"}, "MUJOCO_GL='bogus' is not one of"),
])
def test_a_bad_environment_is_one_line_exit_2(tmp_path, env, message):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "nao_mjx.evolve", "--object", "box",
                           "--height", "15", "--out", str(out)], capture_output=True, text=True,
                          env={**os.environ, "NAO_MJX_JAX_CACHE": str(CACHE_DIR), **env},
                          timeout=300)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr[-2000:]
    assert proc.stderr.strip().count("\n") == 0 and not out.exists()


@pytest.mark.slow
def test_bad_config_files_exit_2(tmp_path):
    malformed = tmp_path / "bad.toml"
    malformed.write_text("[ga\npopulation_size = 3\n")
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[ga]\npopulation = 3\n")
    infinite = tmp_path / "inf.toml"
    infinite.write_text("[fitness]\nsettle_s = inf\n")
    huge = tmp_path / "huge.toml"
    huge.write_text("[ga]\npopulation_size = 1180591620717411303424\n")
    one_step = tmp_path / "dt.toml"
    one_step.write_text("[physics]\ntimestep_s = 1.0\n")
    warp = tmp_path / "warp.toml"
    warp.write_text('[physics]\nimpl = "warp"\n')
    latin = tmp_path / "latin.toml"
    latin.write_bytes("[ga]\n# caf\xe9\n".encode("latin-1"))
    cases = ((malformed, "malformed TOML"), (unknown, "unknown config key ga.population"),
             (tmp_path / "missing.toml", "config file not found"),
             (infinite, "must be a finite number"), (huge, "out of range"),
             (one_step, "timestep_s = 1.0 is outside"), (tmp_path, "not a regular file"),
             (latin, "not UTF-8"), ("/dev/zero", "not a regular file"))
    for path, message in cases:
        proc = evolve("--object", "ball", "--height", "15", "--config", path,
                      "--out", tmp_path / "o")
        assert proc.returncode == 2 and message in proc.stderr, proc.stderr
        assert proc.stderr.strip().count("\n") == 0
    assert not (tmp_path / "o").exists()
    proc = evolve("--object", "ball", "--height", "15", "--config", warp, "--engine", "mjx",
                  "--out", tmp_path / "o")  # no warp-lang here, or no GPU
    assert proc.returncode == 2 and "physics.impl" in proc.stderr, proc.stderr
    assert not (tmp_path / "o").exists()


def test_an_out_that_is_not_utf8_is_one_line(tmp_path):
    out = os.fsdecode(os.fsencode(str(tmp_path)) + b"/bad\xff")
    proc = evolve("--object", "box", "--height", "15", "--out", out)
    assert proc.returncode == 2 and "is not UTF-8 text" in proc.stderr, proc.stderr[-2000:]
    assert proc.stderr.strip().count("\n") == 0 and not os.path.lexists(out)


def test_unwritable_out_exit_2(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    proc = evolve("--object", "box", "--height", "15", "--out", blocker / "sub")
    assert proc.returncode == 2 and "cannot write to --out" in proc.stderr, proc.stderr
    assert proc.stderr.strip().count("\n") == 0


def test_help_lists_values_and_units():
    proc = evolve("--help")
    assert proc.returncode == 0
    for text in ("{box,ball}", "centimetres", "12 to 20", "{paper,cpu,gpu}", "--resume",
                 "--population", "--generations", "--seed", "--out", "--config",
                 "{auto,mjx,c}", "--time-budget", "--start", "--video",
                 "Exit status: 0", "3 the run ended", "130/143", "~/.cache/nao_mjx/jax"):
        assert text in proc.stdout, text


@pytest.mark.slow
def test_sigterm_saves_a_checkpoint_and_exits_143(full_run, tmp_path):
    """A real SIGTERM while a generation runs: it finishes, is checkpointed, exit 128 + 15."""
    import signal

    out = tmp_path / "run"
    env = {**os.environ, "NAO_MJX_JAX_CACHE": str(CACHE_DIR), "MUJOCO_GL": "egl"}
    proc = subprocess.Popen([sys.executable, "-m", "nao_mjx.evolve", "--object", "box",
                             "--height", "15", "--config", str(TINY), "--out", str(out),
                             "--init", "random"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    lines = []
    for line in proc.stderr:  # wait for G1's line: the loop then starts generation 2
        lines.append(line)
        if line.startswith("generation 1/"):
            proc.send_signal(signal.SIGTERM)
            break
    rest = proc.stderr.read()
    assert proc.wait(timeout=900) == 143, "".join(lines) + rest
    assert "continue with --resume" in rest
    assert (out / "checkpoints").is_dir() and not (out / "result.json").exists()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _evolve_processes(n, *args):
    """``n`` processes of one run over jax.distributed on the loopback address."""
    env = {**os.environ, "NAO_MJX_JAX_CACHE": str(CACHE_DIR), "MUJOCO_GL": "egl"}
    env.pop("XLA_FLAGS", None)  # one CPU device per process: 2 processes = 2 devices
    port = _free_port()
    procs = [subprocess.Popen(
        [sys.executable, "-m", "nao_mjx.evolve", *map(str, args), "--coordinator",
         f"127.0.0.1:{port}", "--num-processes", str(n), "--process-id", str(i),
         "--init", "random"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        for i in range(n)]
    outs = [p.communicate(timeout=1800) for p in procs]
    return [(p.returncode, o, e) for p, (o, e) in zip(procs, outs)]


@pytest.fixture(scope="module")
def full_run_mjx(tmp_path_factory):
    """The tiny run on MJX in one process (the engine several processes use)."""
    out = tmp_path_factory.mktemp("full_mjx") / "run"
    proc = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", out,
                  "--engine", "mjx")
    assert proc.returncode == BELOW, proc.stderr[-3000:]
    return out


@pytest.mark.slow
def test_two_processes_on_loopback_equal_one_process(full_run_mjx, tmp_path):
    """jax.distributed with 2 local processes (one CPU device each, a 2-device global mesh,
    MJX): the same history and best pose as the single-process MJX run; process 0 alone
    writes. Then a checkpoint the 2 processes wrote is resumed by one process to the same
    end."""
    out_a = full_run_mjx
    a = json.loads((out_a / "result.json").read_text())
    out = tmp_path / "two"
    # --engine mjx as in the one-process run: under auto, discovery would run its C twin.
    runs = _evolve_processes(2, "--object", "box", "--height", "15", "--config", TINY,
                             "--out", out, "--engine", "mjx")
    for rc, _, err in runs:
        assert rc == BELOW, err[-3000:]
    assert "over 2 processes" in runs[0][2]
    # Process 1 stays quiet (gloo itself prints a "[Gloo] ... connected" line).
    assert "verified F" not in runs[1][1] and "generation" not in runs[1][2]
    assert _history(out) == _history(out_a)
    b = json.loads((out / "result.json").read_text())
    assert b["best_pose"] == a["best_pose"] and b["best_fitness"] == a["best_fitness"]
    assert b["process_count"] == 2 and b["device_count"] == 2

    out = tmp_path / "handover"
    runs = _evolve_processes(2, "--object", "box", "--height", "15", "--config", TINY,
                             "--out", out, "--interrupt-after", "1", "--engine", "mjx")
    assert [rc for rc, _, _ in runs] == [130, 130], runs[0][2][-3000:]
    one = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", out,
                 "--resume", "--engine", "mjx")
    assert one.returncode == BELOW, one.stderr[-3000:]
    assert _history(out) == _history(out_a)


def _marker_and_files(path):
    return sorted(p.name for p in path.iterdir())


def test_never_destroys_a_users_files(tmp_path):
    """--out without the nao_mjx marker is refused, with or without --overwrite, untouched."""
    mine = tmp_path / "mine"
    (mine / "checkpoints").mkdir(parents=True)
    (mine / "checkpoints" / "model_epoch90.pt").write_text("weights")
    (mine / "config.toml").write_text("my own")
    for extra in ((), ("--overwrite",)):
        proc = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", mine,
                      *extra)
        assert proc.returncode == 2 and "holds no nao_mjx run" in proc.stderr, proc.stderr
        assert proc.stderr.strip().count("\n") == 0
    assert (mine / "checkpoints" / "model_epoch90.pt").read_text() == "weights"
    assert (mine / "config.toml").read_text() == "my own"
    assert _marker_and_files(mine) == ["checkpoints", "config.toml"]


@pytest.mark.slow
def test_a_second_run_on_the_same_out_is_refused(tmp_path):
    out = tmp_path / "run"
    env = {**os.environ, "NAO_MJX_JAX_CACHE": str(CACHE_DIR), "MUJOCO_GL": "egl"}
    first = subprocess.Popen([sys.executable, "-m", "nao_mjx.evolve", "--object", "box",
                              "--height", "15", "--config", str(TINY), "--out", str(out),
                              "--init", "random"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env=env)
    try:
        import time

        for _ in range(600):
            if (out / ".nao_mjx_run").exists():
                break
            time.sleep(0.1)
        second = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", out,
                        "--overwrite")
        assert second.returncode == 2 and "another nao_mjx run is using" in second.stderr, \
            second.stderr
    finally:
        _, err = first.communicate(timeout=900)
    assert first.returncode == BELOW, err[-2000:]
    assert (out / "result.json").exists()


@pytest.mark.slow
def test_overwrite_clears_the_old_results_before_the_new_checkpoints(full_run, tmp_path):
    import shutil

    out_a, _ = full_run
    out = tmp_path / "again"
    shutil.copytree(out_a, out)
    (out / ".nao_mjx.lock").unlink(missing_ok=True)
    (out / "notes.txt").write_text("mine")  # not ours: kept
    proc = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", out,
                  "--overwrite", "--seed", "5", "--interrupt-after", "1")
    assert proc.returncode == 130, proc.stderr[-2000:]
    names = set(_marker_and_files(out))
    assert not names & OUTPUTS  # no result of the old run beside the new checkpoints
    assert {"checkpoints", "notes.txt", ".nao_mjx_run"} <= names
    resumed = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", out,
                     "--resume", "--seed", "5")
    assert resumed.returncode == BELOW, resumed.stderr[-2000:]


def test_a_missing_coordinator_ends_with_one_line(tmp_path):
    port = _free_port()
    proc = evolve("--object", "box", "--height", "15", "--config", TINY, "--out",
                  tmp_path / "o", "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2",
                  "--process-id", "1", "--startup-timeout", "3")
    assert proc.returncode == 1, proc.stderr[-2000:]
    lines = [x for x in proc.stderr.strip().splitlines() if not x.startswith("[Gloo]")]
    assert len(lines) == 1 and f"coordinator 127.0.0.1:{port}" in lines[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_ctrl_c_before_the_first_checkpoint_one_line_and_no_leftovers(tmp_path):
    import signal

    out = tmp_path / "run"
    env = {**os.environ, "NAO_MJX_JAX_CACHE": str(CACHE_DIR), "MUJOCO_GL": "egl"}
    proc = subprocess.Popen([sys.executable, "-m", "nao_mjx.evolve", "--object", "box",
                             "--height", "15", "--config", str(TINY), "--out", str(out),
                             "--init", "random"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    for line in proc.stderr:  # interrupt during the height discovery
        if line.startswith("discovering"):
            proc.send_signal(signal.SIGINT)
            break
    rest = proc.stderr.read()
    assert proc.wait(timeout=600) == 130
    assert "Traceback" not in rest and rest.strip().splitlines()[-1].startswith("interrupted")
    assert not out.exists()


@pytest.mark.slow
def test_a_full_disk_ends_with_one_line_and_stays_resumable(tmp_path):
    import resource
    import signal

    def small_files():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes fail with EFBIG instead
        resource.setrlimit(resource.RLIMIT_FSIZE, (300, 300))

    out = tmp_path / "run"
    env = {**os.environ, "NAO_MJX_JAX_CACHE": str(CACHE_DIR), "MUJOCO_GL": "egl"}
    proc = subprocess.run([sys.executable, "-m", "nao_mjx.evolve", "--object", "box",
                           "--height", "15", "--config", str(TINY), "--out", str(out),
                           "--init", "random"],
                          capture_output=True, text=True, env=env, preexec_fn=small_files,
                          timeout=900)
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("error: cannot write checkpoint 1")
    assert not list((out / "checkpoints").glob("*tmp*"))  # no unfinished save left
    again = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", out)
    assert again.returncode == BELOW, again.stderr[-2000:]  # nothing finished: start afresh


@pytest.mark.slow
def test_the_library_loop_gives_the_clis_result(full_run, box_scene):
    """``nao_mjx.loop.run`` with the CLI's settings, seed and discovered height: the same
    best pose, F and verification as the CLI's run (the CLI only orchestrates)."""
    from nao_mjx import discover as discover_lib
    from nao_mjx import loop

    out, _ = full_run
    result = json.loads((out / "result.json").read_text())
    cfg = config_lib.load_toml(TINY, config_lib.load_preset("cpu"))
    found, _ = discover_lib.discover_c(box_scene, cfg.discovery)
    outcome = loop.run(box_scene, cfg, seed=0, engine="c", seat_height_cm=found.height_cm)
    best = outcome.record.best
    from nao_mjx import results as results_lib

    joints = results_lib.best_pose_result(np.asarray(best["genome"], np.float32), (0.0, 0.0))
    assert results_lib.pose_table(joints) == result["best_pose"]
    assert best["fitness"] == result["best_fitness"]
    v = {k: x for k, x in best["verification"].items() if k != "picture_qpos"}
    assert v == result["verification"] and outcome.reason == result["stop_reason"]


@pytest.mark.slow
def test_a_time_budget_stops_cleanly_and_resumes_bit_identically(full_run, tmp_path):
    """``--time-budget`` too short for a second generation: the run stops after one more,
    writes its results (stopped at the time budget) and a checkpoint; ``--resume`` runs on to
    the history of the uninterrupted run."""
    out_a, _ = full_run
    out = tmp_path / "run"
    first = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", out,
                   "--time-budget", "0.0001")
    assert first.returncode == BELOW, first.stderr[-3000:]
    result = json.loads((out / "result.json").read_text())
    assert result["stop_reason"] == "time" and result["generations"] == 2
    assert "the time budget ran out" in first.stderr
    second = evolve("--object", "box", "--height", "15", "--config", TINY, "--out", out,
                    "--resume")
    assert second.returncode == BELOW, second.stderr[-3000:]
    assert _history(out) == _history(out_a)
    b = json.loads((out / "result.json").read_text())
    a = json.loads((out_a / "result.json").read_text())
    assert a["best_pose"] == b["best_pose"] and a["verification"] == b["verification"]


@pytest.mark.slow
def test_the_search_starts_at_the_shipped_atlas_pose(tmp_path):
    """``--init atlas`` (the default): a height between entries begins at its neighbours'
    poses (the nearest below and above, then the next pair), their legs carried to the
    discovered height, each checked at step 0; result.json and the lines say so."""
    from nao_mjx import atlas

    assert [s.height_cm for s in atlas.starts_for("box", 15.2)] == [15.0, 15.5, 14.5, 16.0]
    out = tmp_path / "atlas"
    proc = evolve("--object", "box", "--height", "15.2", "--config", TINY, "--out", out,
                  "--init", "atlas")
    assert proc.returncode in (0, BELOW), proc.stderr[-3000:]
    assert "search from atlas: box 15 cm (verified F 1.0) or atlas: box 15.5 cm" in proc.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["started_from"].startswith(("atlas: box 15 cm (verified F ",
                                              "atlas: box 15.5 cm (verified F "))
    assert "legs carried from " in result["started_from"]
    assert result["started_from"].endswith(f"to {result['discovered_height_cm']:.2f} cm")
    # Step 0: the starting poses are checked in that order before G1 is drawn (TINY's
    # target, 1.1, is never held: the search then runs). The 15.5 cm entry is the 15 cm
    # pose: carried to this height it is the same pose, checked once.
    checked = [proc.stderr.index(f"checking the starting pose (atlas: box {h} cm")
               for h in (15, 14.5, 16)]
    assert checked == sorted(checked)
    assert "checking the starting pose (atlas: box 15.5 cm" not in proc.stderr
    assert "not checked again: the starting pose (atlas: box 15.5 cm" in proc.stderr
    assert "is the pose (atlas: box 15 cm" in proc.stderr  # the run says why
    assert "generation 1" not in proc.stderr[:checked[-1]] and "generation 1" in proc.stderr
    assert result["checks"] >= 3
    assert result["generations"] == 3 and not result["reached_target"]


@pytest.mark.slow
def test_a_starting_pose_that_holds_ends_the_run_with_no_search(tmp_path):
    """Where the atlas's pose holds the target in the run's check, no generation is drawn:
    0 evaluations, the history empty, the result that pose, said in words."""
    config = tmp_path / "full_ladder_short_check.toml"  # the protocol's own ladder
    config.write_text("[verify]\nnum_worlds = 2\nfinal_hold_s = 2.0\n\n"
                      "[ga]\npopulation_size = 4\nsample_factor = 1\ngenerations = 3\n")
    out = tmp_path / "held"
    proc = evolve("--object", "box", "--height", "15", "--config", config, "--out", out,
                  "--init", "atlas")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "no search needed" in proc.stderr and "generation 1" not in proc.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["result_is_start_pose"] and result["reached_target"]
    assert result["generations"] == 0 and result["evaluations"] == 0 and result["checks"] == 1
    assert result["search_best_fitness"] is None and result["stop_reason"] == "verified"
    assert (out / "history.csv").read_text().count("\n") == 1  # the header alone
    assert "the starting pose itself" in proc.stdout
