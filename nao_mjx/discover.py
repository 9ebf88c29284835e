"""Height discovery (paper §IV) in MJX: the lowering motion of ``nao_mjx.motion`` as one jitted
rollout per scene, batched over scenes of one object (``discover_batch``), and its command
line. ``discover_c`` runs the same motion in plain MuJoCo C. Both raise
``DiscoveryError`` when nothing is touched or the robot falls: never a silent fallback to the
true height.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from nao_mjx import runtime, scene as scene_lib
from nao_mjx.config import DiscoveryConfig
from nao_mjx.motion import (Discovery, DiscoveryError, Static, height_from_contact,
                            motion_path, path_at, start_qpos)

# ---------------------------------------------------------------------------------------------
# Device side: one jitted MJX rollout per scene (batched over scenes of one object).
# ---------------------------------------------------------------------------------------------

def _stack_models(scenes):
    """One batched ``mjx.Model`` for scenes of one object type.

    Scenes of one object differ only in array fields (object size, its body's position and
    inertia, bounds) and in their name string, a static field of no physical meaning; the
    first scene's static fields serve all.
    """
    if len({s.object for s in scenes}) != 1:
        raise ValueError("discover_batch needs scenes of one object type")
    # Discovery reads MJX-JAX's contact list: it runs on the jax implementation whatever
    # physics.impl says (one rollout per scene; its speed does not matter).
    leaves0, treedef = jax.tree.flatten(scenes[0].mjx_model_of("jax"))
    others = [jax.tree.leaves(s.mjx_model_of("jax")) for s in scenes[1:]]
    if any(len(o) != len(leaves0) for o in others):
        raise ValueError("discover_batch needs scenes built with the same settings")
    return jax.tree.unflatten(treedef, [jnp.stack(xs) for xs in zip(leaves0, *others)])


def _mjx_rollout(static: Static, path: jax.Array):
    ids = static.ids
    obj_geom, floor_geom = ids.object_geom, ids.floor_geom

    def world(mx, qpos0):
        d = mjx.make_data(mx)
        ctrl0 = jnp.zeros(static.nu, jnp.float32).at[:static.nu_robot].set(
            path_at(path, 0.0, jnp)[ids.actuator_joint])
        d = mjx.forward(mx, d.replace(qpos=qpos0, ctrl=ctrl0))

        def step(carry, k):
            d, touched, phase, z, nz, t_c, fallen = carry
            t = k.astype(jnp.float32) * static.dt
            free_phase = 0.5 - 0.5 * jnp.cos(jnp.pi * jnp.clip(t / static.duration, 0.0, 1.0))
            phase = jnp.where(touched, phase, free_phase)
            target = path_at(path, phase, jnp)[ids.actuator_joint]
            d = mjx.step(mx, d.replace(ctrl=d.ctrl.at[:static.nu_robot].set(target)))
            c = d._impl.contact
            on_object = jnp.any(c.geom == obj_geom, axis=-1) & jnp.any(
                jnp.isin(c.geom, ids.seat_geoms), axis=-1) & (c.dist < 0)
            deepest = jnp.argmin(jnp.where(on_object, c.dist, jnp.inf))
            new = jnp.any(on_object) & ~touched
            z = jnp.where(new, c.pos[deepest, 2], z)
            nz = jnp.where(new, c.frame[deepest, 0, 2], nz)
            t_c = jnp.where(new, t, t_c)
            on_floor = jnp.any(c.geom == floor_geom, axis=-1) & jnp.any(
                jnp.isin(c.geom, static.non_sole), axis=-1) & (c.dist < 0)
            head = d.site_xpos[ids.sites["head"], 2]
            fallen = fallen | jnp.any(on_floor) | (head < static.head_min) | ~jnp.all(
                jnp.isfinite(d.qpos))
            return (d, touched | new, phase, z, nz, t_c, fallen), None

        nan = jnp.float32(jnp.nan)
        init = (d, jnp.bool_(False), jnp.float32(0.0), nan, nan, nan, jnp.bool_(False))
        (d, touched, phase, z, nz, t_c, fallen), _ = jax.lax.scan(
            step, init, jnp.arange(static.n_steps))
        return {"touched": touched, "phase": phase, "z": z, "normal_z": nz,
                "contact_time_s": t_c, "fallen": fallen, "qpos": d.qpos,
                "height_m": height_from_contact(static.object, z, nz, jnp),
                "joints": path_at(path, phase, jnp)}

    return world


# One executable per (object, motion, physics, scene settings, batching): scenes of one object
# differ only in array fields (object size, position), so they share it. Keyed by the settings
# themselves (frozen dataclasses compare by value), never by their hash alone.
_RUNNERS: dict = {}


def _batch_runner(scene, cfg: DiscoveryConfig, batching: str):
    if batching == "auto":
        batching = "map" if jax.default_backend() == "cpu" else "vmap"
    key = (scene.object, cfg, scene.physics, scene.config, batching)
    if key not in _RUNNERS:
        world = _mjx_rollout(Static(scene, cfg), jnp.asarray(motion_path(cfg), jnp.float32))
        if batching == "vmap":
            _RUNNERS[key] = jax.jit(jax.vmap(world))
        else:
            # lax.map on XLA:CPU: vmapped MJX steps can deadlock there (NOTES.md, "XLA:CPU
            # deadlock").
            _RUNNERS[key] = jax.jit(lambda mx, q: jax.lax.map(lambda a: world(*a), (mx, q)))
    return _RUNNERS[key]


def discover_batch(scenes, cfg: DiscoveryConfig | None = None, *,
                   batching: str = "auto", check: bool = True) -> list[Discovery]:
    """Discover the height in several scenes of one object type in one jitted MJX call.

    Args:
      scenes: ``Scene``s of one object (heights may differ; their models are stacked).
      cfg: the motion.
      batching: ``auto`` (vmap on accelerators, lax.map on the CPU), ``vmap`` or ``map``.
      check: raise ``DiscoveryError`` for the first scene where nothing was touched or the
        robot fell; with False the caller inspects ``Discovery.touched``/``fallen``.
    Returns:
      One ``Discovery`` per scene, in order.
    """
    cfg = DiscoveryConfig() if cfg is None else cfg
    scenes = list(scenes)
    models = _stack_models(scenes)
    run = _batch_runner(scenes[0], cfg, batching)
    qpos = jnp.asarray(np.stack([start_qpos(s, cfg) for s in scenes]), jnp.float32)
    out = jax.device_get(run(models, qpos))
    results = []
    for i, s in enumerate(scenes):
        touched = bool(out["touched"][i])
        results.append(Discovery(
            object=s.object, true_height_cm=s.height_cm,
            height_cm=float(out["height_m"][i]) * 100.0 if touched else float("nan"),
            touched=touched, fallen=bool(out["fallen"][i]),
            contact_time_s=float(out["contact_time_s"][i]), phase=float(out["phase"][i]),
            joints=np.asarray(out["joints"][i], np.float64),
            qpos=np.asarray(out["qpos"][i], np.float64), engine="mjx"))
    if check:
        for r in results:
            r.check()
    return results


def discover(scene, cfg: DiscoveryConfig | None = None, *, batching: str = "auto",
             check: bool = True) -> Discovery:
    """Discover the object's height in ``scene`` with one jitted MJX rollout."""
    return discover_batch([scene], cfg, batching=batching, check=check)[0]


# ---------------------------------------------------------------------------------------------
# Command line: python -m nao_mjx.discover --object box --height 15 [--frames DIR]
# ---------------------------------------------------------------------------------------------

def discover_c(scene, cfg=None, *, check: bool = True, frame_times_s=()):
    """The lowering motion (``nao_mjx.motion``) in plain MuJoCo, ``mj_step`` (float64): the
    twin of ``discover``. Returns (``Discovery``, qpos at the ``frame_times_s``); raises
    ``DiscoveryError`` as ``discover`` does."""
    from nao_mjx import motion

    cfg = DiscoveryConfig() if cfg is None else cfg
    static = motion.Static(scene, cfg)
    path = motion.motion_path(cfg)
    m, ids = scene.mj_model, scene.ids
    d = mujoco.MjData(m)
    d.qpos[:] = motion.start_qpos(scene, cfg)
    d.ctrl[:static.nu_robot] = path[0][ids.actuator_joint]
    mujoco.mj_forward(m, d)
    seat, non_sole = set(ids.seat_geoms.tolist()), set(static.non_sole.tolist())
    touched, fallen, phase = False, False, 0.0
    z = nz = t_c = float("nan")
    frames, wanted = [], sorted(frame_times_s)
    for k in range(static.n_steps):
        t = k * static.dt
        while wanted and t >= wanted[0] - 1e-9:
            frames.append(d.qpos.copy())
            wanted.pop(0)
        if not touched:
            phase = float(motion.ease(t, cfg.duration_s))
        d.ctrl[:static.nu_robot] = motion.path_at(path, phase)[ids.actuator_joint]
        mujoco.mj_step(m, d)
        best = None
        for c in d.contact[:d.ncon]:
            pair = {c.geom1, c.geom2}
            if c.dist < 0 and ids.object_geom in pair and pair & seat:
                if best is None or c.dist < best.dist:
                    best = c
            if c.dist < 0 and ids.floor_geom in pair and pair & non_sole:
                fallen = True
        if best is not None and not touched:
            touched, z, nz, t_c = True, float(best.pos[2]), float(best.frame[2]), t
        head = d.site_xpos[ids.sites["head"], 2]
        fallen = fallen or head < cfg.head_min_m or not np.all(np.isfinite(d.qpos))
    frames += [d.qpos.copy() for _ in wanted]
    result = motion.Discovery(
        object=scene.object, true_height_cm=scene.height_cm,
        height_cm=float(motion.height_from_contact(scene.object, z, nz)) * 100.0
        if touched else float("nan"),
        touched=touched, fallen=fallen, contact_time_s=t_c, phase=phase,
        joints=motion.path_at(path, phase), qpos=d.qpos.copy(), engine="mujoco")
    if check:
        result.check()
    return result, frames


def main(argv=None) -> int:
    import argparse
    import os
    import sys

    parser = argparse.ArgumentParser(
        prog="python -m nao_mjx.discover",
        description="Discover an object's height with NAO's lowering motion (MJX and MuJoCo C).")
    parser.add_argument("--object", required=True, help="box or ball")
    parser.add_argument("--height", required=True,
                        help="true object height [cm], %g..%g" % scene_lib.HEIGHT_RANGE_CM)
    parser.add_argument("--frames", default=None,
                        help="folder for PNG frames of the motion (MuJoCo C run)")
    args = parser.parse_args(argv)
    runtime.default_gl_backend()
    try:
        scene = scene_lib.build_scene(args.object, args.height)
    except scene_lib.SceneError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    cfg = DiscoveryConfig()
    try:
        r = discover(scene, cfg)
        times = frame_times(cfg, r.contact_time_s)
        c, frames = discover_c(scene, cfg, frame_times_s=times)
    except DiscoveryError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(f"{scene.object} true {scene.height_cm:.2f} cm | MJX {r.height_cm:.2f} cm "
          f"(error {10 * r.error_cm:+.2f} mm, contact at {r.contact_time_s:.2f} s) | MuJoCo C "
          f"{c.height_cm:.2f} cm (error {10 * c.error_cm:+.2f} mm)")
    if args.frames:
        from nao_mjx.render import render_png

        os.makedirs(args.frames, exist_ok=True)
        for i, (t, qpos) in enumerate(zip(times, frames)):
            path = os.path.join(args.frames, f"discover_{i}.png")
            render_png(scene, qpos, path, camera=side_camera(), width=400, height=440)
            print(f"wrote {path} (t = {t:.2f} s)")
    return 0


def frame_times(cfg: DiscoveryConfig, contact_time_s: float) -> list[float]:
    """Four moments worth a picture: standing, two stages of the crouch, the contact."""
    return [0.0, round(contact_time_s / 3, 2), round(2 * contact_time_s / 3, 2),
            round(contact_time_s + 0.3, 2)]


def side_camera():
    """A free camera from the robot's left, framing robot and object."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = (0.0, 0.0, 0.24)
    cam.distance, cam.azimuth, cam.elevation = 0.95, 90.0, -6.0
    return cam


if __name__ == "__main__":
    import sys

    sys.exit(main())
