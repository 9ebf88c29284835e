"""Offscreen pictures of a scene (PNG).

``MUJOCO_GL`` picks the GL back end and must be set before mujoco is imported; ``main`` sets
``egl`` when it is unset (EGL through Mesa works without a GPU; ``osmesa`` also works).

Usage: ``python -m nao_mjx.render --object box --height 15 --pose stand --out stand.png``
"""

from __future__ import annotations

import argparse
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
    from nao_mjx import mujoco_c
    from nao_mjx import scene as scene_lib
    from nao_mjx.config import Config

    if pose == "stand":
        return scene_lib.standing_qpos(scene, "Stand", xy=(-0.25, 0.0)), None
    demo = genome_lib.genome_from_degrees(genome_lib.SEATED_DEMO_DEG)
    return mujoco_c.seated_state(scene, Config(), demo)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m nao_mjx.render", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--object", required=True, help="box or ball")
    parser.add_argument("--height", required=True, help="object top above the floor [cm]")
    parser.add_argument("--pose", choices=("stand", "seated"), default="stand",
                        help="stand: NAOqi Stand in front of the object; seated: demo pose")
    parser.add_argument("--settle", type=float, default=1.0, help="physics seconds first")
    parser.add_argument("--out", required=True, help="PNG path")
    parser.add_argument("--size", default="640x480", help="WIDTHxHEIGHT pixels")
    args = parser.parse_args(argv)
    from nao_mjx import runtime

    runtime.default_gl_backend()
    from nao_mjx import scene as scene_lib

    try:
        scene = scene_lib.build_scene(args.object, args.height)
        width, height = (int(v) for v in args.size.lower().split("x"))
    except (scene_lib.SceneError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    qpos, ctrl = _pose_state(scene, args.pose)
    render_png(scene, qpos, args.out, width=width, height=height, settle_s=args.settle,
               ctrl=ctrl)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
