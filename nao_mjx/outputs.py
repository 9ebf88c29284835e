"""A finished run's files and its summary on the terminal: result.json and the rest
(``results.write_results``, all or nothing), the best pose's picture and film, and the notes
a user needs when the result holds less than the target or an independent check saw it fall."""

from __future__ import annotations

def _renderer(scene, cfg, best, picture, seat_height_cm: float):
    """``render(path)``: the best pose's picture (the check's last state, ``picture`` qpos,
    where it has one; else the pose seated)."""
    def render(path):
        import numpy as np

        from nao_mjx import discover as discover_lib
        from nao_mjx import verification
        from nao_mjx.render import render_png

        if picture is None:
            qpos, ctrl = verification.seated_state(scene, cfg, best, seat_height_cm,
                                                   settle=False)
        else:
            qpos, ctrl = np.asarray(picture), None
        render_png(scene, qpos, path, camera=discover_lib.side_camera(), width=640,
                   height=480, ctrl=ctrl)
    return render


def _filmer(spec, scene, cfg, best, record, seat_height_cm: float, console):
    """``film(mp4, gif)``: the check of the result filmed (its worlds, level by level)."""
    def film(mp4, gif):
        from nao_mjx import verification, video

        console.print("filming the check of the result (best_pose.mp4, best_pose.gif)...",
                      highlight=False)
        key = verification.verification_key(spec.seed, record.best["verification"]["check"])
        trace = video.record(scene, cfg, best, key, 0, seat_height_cm=seat_height_cm)
        video.write_video(scene, trace, mp4, gif=gif)
    return film


def write_outputs(spec, scene, found, state, record, result: dict, console,
                  no_video: bool = False) -> bool:
    """The run's files (all or nothing) and the summary table: the result is the best
    checked pose (``record.best``). False when the files could not be written (one line)."""
    import numpy as np
    from rich.console import Console

    from nao_mjx import config as config_lib
    from nao_mjx import results as results_lib
    from nao_mjx import summary
    from nao_mjx.types import HISTORY_COLUMNS

    cfg = spec.config
    best = np.asarray(record.best["genome"], np.float32)
    joints = results_lib.best_pose_result(best, (cfg.fitness.head_yaw_rad,
                                                 cfg.fitness.head_pitch_rad))
    picture = record.best["verification"]["picture_qpos"]

    render = _renderer(scene, cfg, best, picture, found.height_cm)
    film = _filmer(spec, scene, cfg, best, record, found.height_cm, console)
    rows = results_lib.history_rows(np.asarray(record.history, np.float64).reshape(
        -1, len(HISTORY_COLUMNS)))
    try:
        names = results_lib.write_results(spec.out, result, rows, config_lib.to_dict(cfg),
                                          joints, render=render, checks=record.log,
                                          film=None if no_video else film)
    except OSError as err:
        console.print(f"error: cannot write the results to {spec.out}: "
                      f"{err.strerror or err}; the checkpoints stay (--resume writes them "
                      "again)", style="bold red", highlight=False, soft_wrap=True)
        return False
    if result["verification"]["verified_fitness"] < cfg.ga.target_fitness - 1e-6:
        console.print(f"note: {summary.short_of_target_line(result, cfg)}",
                      style="bold yellow", highlight=False, soft_wrap=True)
    if str(result.get("independent_check") or "").startswith("fell"):
        console.print(f"note: the pose holds the protocol's levels, but the independent check "
                      f"(a harsher test written apart from it) says: it "
                      f"{result['independent_check']}; another --seed or a longer "
                      "--time-budget may find a sturdier pose",
                      style="bold yellow", highlight=False, soft_wrap=True)
    Console().print(summary.summary_table(result, names, spec.out))
    return True
