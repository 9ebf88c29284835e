"""Videos of a pose being shaken: its MuJoCo C check, one world, frame by frame.

``record`` re-runs the check of one pose in one of its worlds (the nominal world 0, or held-out
world k of the same verification key: the very simulation the check ran, to the step) with the
C engine's own ladder (``mujoco_c.CEngine.evaluate``), recording the robot's state every few
steps (the final hold past its first ``hold_s`` sped up ``FINAL_HOLD_SPEEDUP`` times) and
running on past a failure so that the fall shows. ``write_video`` draws the frames
(a side camera that follows the seat) with an overlay of the level, its drive, the time and
whether the robot still passes, and encodes them with imageio (MP4 through imageio-ffmpeg's
bundled ffmpeg; GIF through Pillow).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from nao_mjx import protocol
from nao_mjx import variation as variation_lib


# The final hold past its first ``hold_s`` is filmed this many times faster (a minute still
# would otherwise be most of the video, and of its rendering time).
FINAL_HOLD_SPEEDUP = 6


class Trace(NamedTuple):
    """One world of a check, recorded."""

    obj: str
    time_s: np.ndarray  # f64[T] time after placement of each frame
    qpos: np.ndarray  # f64[T, nq]
    schedule: protocol.Schedule
    amplitudes: np.ndarray  # f32[L] each level's drive (box: m, ball: N)
    level_code: np.ndarray  # i32[L] the world's failure code in each level (0 passed)
    fail_step: int  # first failing step (-1 none)
    world: int  # 0 nominal, k: held-out world k


def record(scene, config, genome, key, world: int = 0, seat_height_cm: float | None = None,
           fps: float = 25.0) -> Trace:
    """The check of ``genome`` in world ``world`` of the verification worlds of ``key``
    (``verification.verification_key``), recorded at ``fps`` frames per simulated second."""
    from nao_mjx import mujoco_c, verification

    cfg = config.fitness
    if not 0 <= world <= config.verify.num_worlds:
        raise ValueError(f"world must be 0 (nominal) .. {config.verify.num_worlds} "
                         f"(held-out), got {world}")
    engine = mujoco_c.CEngine(scene, cfg, nthread=1)
    try:
        schedule = protocol.make_schedule(engine.model.opt.timestep, cfg,
                                          final_hold_s=config.verify.final_hold_s)
        seat = scene.height_cm if seat_height_cm is None else float(seat_height_cm)
        params = protocol.params_from_config(scene.object, cfg, seat / 100.0)
        worlds = verification.verification_worlds(scene, config, key)
        one = variation_lib.Variation(*(v[world:world + 1] for v in worlds))
        every = max(1, int(round(1.0 / (fps * schedule.dt))))
        _, metrics = engine.evaluate(np.asarray(genome, np.float64)[None], one, params,
                                     schedule, required=1, early_exit=False,
                                     world_detail=True, trace_every=every)
    finally:
        engine.close()
    codes = np.asarray(metrics["world_code"][0, 0])
    steps = np.asarray(metrics["world_step"][0, 0])
    failing = [i for i, c in enumerate(codes) if c not in (protocol.OK, protocol.NOT_REACHED)]
    fail_step = int(steps[failing[0]]) if failing else -1
    if "trace_qpos" not in metrics or len(metrics["trace_qpos"]) == 0:
        raise ValueError("the pose cannot be placed on the seat: nothing to film "
                         f"({protocol.FAIL_NAMES[int(metrics['fail_code'][0])]})")
    steps, qpos = np.asarray(metrics["trace_step"]), np.asarray(metrics["trace_qpos"])
    fast = steps >= _fast_from(schedule)
    keep = ~fast | ((np.cumsum(fast) - 1) % FINAL_HOLD_SPEEDUP == 0)
    return Trace(scene.object, steps[keep] * schedule.dt, qpos[keep], schedule,
                 np.asarray(params.amplitudes), codes, fail_step, world)


def _fast_from(s: protocol.Schedule) -> int:
    """The step from which frames are thinned: the final hold after its first ``n_hold``."""
    return s.level_start(s.num_levels - 1) + s.n_drive + s.n_hold


def _caption(trace: Trace, t: float) -> tuple[list[str], bool | None]:
    """The overlay's lines at time ``t`` and the state: True passing, False failed, None
    all passed (the end)."""
    s = trace.schedule
    step = int(round(t / s.dt))
    lines = [f"t = {t:5.2f} s"]
    if step < s.n_settle:
        lines.insert(0, "landing on the seat")
    else:
        level = max(lv for lv in range(s.num_levels) if s.level_start(lv) <= step)
        into = step - s.level_start(level)
        amp = float(trace.amplitudes[level])
        drive = ("no drive" if level == 0 else
                 f"shake {100 * amp:.1f} cm" if trace.obj == "box" else f"push {amp:.0f} N")
        phase = "drive" if into < s.n_drive else (
            "final hold" if level == s.num_levels - 1 else "hold")
        if step >= _fast_from(s) and s.n_final_hold > s.n_hold:
            phase += f", {FINAL_HOLD_SPEEDUP}x speed"
        lines.insert(0, f"level {level} of {s.num_levels - 1}: {drive} ({phase})")
    if trace.fail_step >= 0 and step > trace.fail_step:
        code = next(int(c) for c in trace.level_code
                    if c not in (protocol.OK, protocol.NOT_REACHED))
        lines.append(f"FAILED at {(trace.fail_step + 1) * s.dt:.2f} s: "
                     f"{protocol.FAIL_NAMES[code]}")
        return lines, False
    if step >= s.total_steps:
        lines.append("PASSED: seated at rest after every level")
        return lines, None
    lines.append("seated")
    return lines, True


def frames(scene, trace: Trace, width: int = 640, height: int = 480):
    """RGB frames ``uint8[T, height, width, 3]`` with the overlay, a side camera following
    the object (the box slides with its shake table, the ball rolls)."""
    import mujoco
    from PIL import Image, ImageDraw, ImageFont

    size = max(10, height // 28)
    try:
        font = ImageFont.load_default(size=size)  # Pillow's own TrueType font
    except TypeError:  # an older Pillow: its bitmap font
        font = ImageFont.load_default()
    m = scene.mj_model
    d = mujoco.MjData(m)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = 1.0, 90.0, -8.0
    body = scene.ids.object_body
    colour = {True: (40, 160, 60), False: (200, 40, 40), None: (40, 110, 200)}
    out = np.empty((len(trace.time_s), height, width, 3), np.uint8)
    renderer = mujoco.Renderer(m, height, width)
    try:
        for i, (t, q) in enumerate(zip(trace.time_s, trace.qpos)):
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
            cam.lookat[:] = (d.xpos[body][0], d.xpos[body][1], 0.24)
            renderer.update_scene(d, camera=cam)
            image = Image.fromarray(renderer.render())
            lines, state = _caption(trace, float(t))
            draw = ImageDraw.Draw(image)
            pitch = int(size * 1.3)
            draw.rectangle((0, 0, width, pitch * len(lines) + 8), fill=(255, 255, 255))
            for k, text in enumerate(lines):
                draw.text((8, 4 + pitch * k), text, font=font,
                          fill=colour[state] if k == len(lines) - 1 else (20, 20, 20))
            out[i] = np.asarray(image)
    finally:
        renderer.close()
    return out


def write_video(scene, trace: Trace, path, *, gif=None, fps: float = 25.0,
                width: int = 640, height: int = 480, gif_width: int = 320,
                gif_fps: float = 10.0) -> list[str]:
    """Encode ``trace`` to ``path`` (MP4, H.264) and, with ``gif``, a small GIF. Returns the
    paths written."""
    import imageio.v2 as imageio

    pictures = frames(scene, trace, width, height)
    written = []
    with imageio.get_writer(str(path), fps=fps, codec="libx264", quality=7,
                            macro_block_size=8, ffmpeg_log_level="error") as writer:
        for frame in pictures:
            writer.append_data(frame)
    written.append(str(path))
    if gif is not None:
        from PIL import Image

        step = max(1, int(round(fps / gif_fps)))
        size = (gif_width, int(round(gif_width * height / width)))
        small = [Image.fromarray(f).resize(size, Image.BILINEAR) for f in pictures[::step]]
        small[0].save(str(gif), save_all=True, append_images=small[1:], loop=0,
                      duration=int(round(1000 * step / fps)), optimize=True)
        written.append(str(gif))
    return written
