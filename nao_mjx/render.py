"""Offscreen pictures of a scene (PNG), and videos of a run's pose being shaken (MP4, GIF).

``MUJOCO_GL`` picks the GL back end and must be set before mujoco is imported; ``main`` picks
EGL, then OSMesa, when it is unset and no display is set (``runtime.default_gl_backend``).

Usage:
  python -m nao_mjx.render --object box --height 15 --pose stand --out stand.png
  python -m nao_mjx.render --result RUN/result.json --video out.mp4 [--gif out.gif] [--world K]

A video replays the run's MuJoCo C check of its result (world 0: the nominal world; K: the
K-th held-out world, to watch a failure), with the level, drive, time and pass/fail drawn in.
"""

from __future__ import annotations

import argparse
import json
import sys


def render_png(scene, qpos, path, *, camera="side", width=640, height=480, settle_s=0.0,
               ctrl=None) -> None:
    """Render ``qpos`` of ``scene`` to ``path`` (PNG), optionally after settling physics.

    Args:
      scene: a ``nao_mjx.scene.Scene``.
      qpos: ``[nq]`` generalized positions.
      camera: camera name in the scene, or a ``mujoco.MjvCamera``.
      settle_s: seconds of physics (servos holding ``ctrl``) before the picture.
      ctrl: ``[nu]`` servo targets; the joints of ``qpos`` when None.
    """
    import mujoco
    from PIL import Image

    from nao_mjx.scene import posture_ctrl

    m = scene.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    d.ctrl[:] = posture_ctrl(scene, qpos) if ctrl is None else ctrl
    mujoco.mj_forward(m, d)
    for _ in range(int(round(settle_s / m.opt.timestep))):
        mujoco.mj_step(m, d)
    renderer = mujoco.Renderer(m, height, width)
    try:
        renderer.update_scene(d, camera=camera)
        pixels = renderer.render()
    finally:
        renderer.close()
    Image.fromarray(pixels).save(path)


def _pose_state(scene, pose: str):
    """(qpos, ctrl or None): NAOqi Stand in front of the object, or the hand-made demo pose
    placed seated (and landed) by the MuJoCo C engine."""
    from nao_mjx import genome as genome_lib
    from nao_mjx import verification
    from nao_mjx import scene as scene_lib
    from nao_mjx.config import Config

    if pose == "stand":
        return scene_lib.standing_qpos(scene, "Stand", xy=(-0.25, 0.0)), None
    demo = genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG)
    return verification.seated_state(scene, Config(), demo)


def video_of_result(result_path, video, gif=None, world: int = 0, width: int = 640,
                    height: int = 480) -> list[str]:
    """Film the check of a run's result (``video.record`` + ``video.write_video``): the pose,
    seed, check number, discovered height and config come from the run folder."""
    from pathlib import Path

    from nao_mjx import config as config_lib
    from nao_mjx import verification
    from nao_mjx import results as results_lib
    from nao_mjx import scene as scene_lib
    from nao_mjx import video as video_lib

    result_path = Path(result_path)
    genome = results_lib.read_pose_file(result_path)
    result = json.loads(result_path.read_text())
    config_path = result_path.parent / "config.toml"
    config = config_lib.load_toml(config_path) if config_path.is_file() else config_lib.Config()
    scene = scene_lib.build_scene(result["object"], result["true_height_cm"],
                                  physics=config.physics, config=config.scene)
    check = int(result.get("verification", {}).get("check", 0))
    key = verification.verification_key(int(result["seed"]), check)
    trace = video_lib.record(scene, config, genome, key, world,
                             seat_height_cm=result.get("discovered_height_cm"))
    return video_lib.write_video(scene, trace, video, gif=gif, width=width, height=height)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m nao_mjx.render", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--object", help="box or ball (pictures)")
    parser.add_argument("--height", help="object top above the floor [cm] (pictures)")
    parser.add_argument("--pose", choices=("stand", "seated"), default="stand",
                        help="stand: NAOqi Stand in front of the object; seated: demo pose")
    parser.add_argument("--settle", type=float, default=1.0, help="physics seconds first")
    parser.add_argument("--out", help="PNG path (pictures)")
    parser.add_argument("--result", help="a run's result.json (videos)")
    parser.add_argument("--video", help="MP4 path: the result's check, filmed")
    parser.add_argument("--gif", help="also a small GIF here")
    parser.add_argument("--world", default="0",
                        help="0: the nominal world; K: the K-th held-out world of the check")
    parser.add_argument("--size", default="640x480", help="WIDTHxHEIGHT pixels")
    args = parser.parse_args(argv)
    from nao_mjx import runtime

    backend = runtime.default_gl_backend()
    from nao_mjx import scene as scene_lib

    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
        if not (16 <= width <= 4096 and 16 <= height <= 4096):
            raise ValueError(f"--size {args.size}: 16..4096 pixels a side")
        if args.result:
            if not args.video:
                raise ValueError("--result needs --video PATH.mp4")
            world = int(args.world) if args.world.isdigit() else -1
            written = video_of_result(args.result, args.video, args.gif, world, width,
                                      height)
            print("wrote " + ", ".join(written))
            return 0
        if not (args.object and args.height and args.out):
            raise ValueError("pictures need --object, --height and --out (videos: --result "
                             "and --video)")
        scene = scene_lib.build_scene(args.object, args.height)
    except (scene_lib.SceneError, ValueError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except Exception as err:  # noqa: BLE001 - no GL: one line, never a traceback
        if "gl" in str(err).lower() or "display" in str(err).lower():
            print(f"error: cannot render ({backend or 'no headless GL back end found'}): "
                  f"{str(err).splitlines()[0]}", file=sys.stderr)
            return 1
        raise
    qpos, ctrl = _pose_state(scene, args.pose)
    render_png(scene, qpos, args.out, width=width, height=height, settle_s=args.settle,
               ctrl=ctrl)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
