"""The independent check: a pose re-tested in plain MuJoCo with none of the protocol's code.

The fitness, its verification and this module share only the robot-and-object model (the model
of ``nao_mjx.scene``, checked against the reference sheet). Placement, shakes and checks here
are written afresh and on purpose differently (none of ``nao_mjx.protocol`` is used): the
robot, its hips where the result says (over the object's centre, or ``seat_offset_x_m`` ahead
of it: ``nao_mjx.placement``), is lowered until nothing touches, dropped onto the seat and left
2 s to land; the box is
shaken sideways at 2 Hz for 2 s (0, 1, 2, 3, 4, 5 cm: twice the protocol's drive, a fifth
above its peak), the ball pushed towards the hips (0-25 N for 0.25 s); after each level 2 s
still, after the last 60 s (a slow creep off the seat shows within a minute). Every step:
torso tilt, head height, hips over the seat; at the end of each hold: the share of the
weight the object carries (contact forces) and the torso's speed; a simulation that goes
unstable (MuJoCo's warnings, a non-finite state) fails.

``check(read_result(path))`` gives one row per level; ``verdict(rows)`` the words the atlas and
``benchmarks/independent_check.py`` report ("seated at rest" or "fell at level N"). The atlas
keeps an F = 1 entry only once it is seated here too (``nao_mjx.atlas``).
"""


from __future__ import annotations

import json

import mujoco
import numpy as np

from nao_mjx import nao, placement
from nao_mjx.scene import HEIGHT_RANGE_CM, build_scene

DROP_M = 0.005  # clearance the robot is dropped from, above its first contact
LAND_S, DRIVE_S, HOLD_S, FINAL_HOLD_S = 2.0, 2.0, 2.0, 60.0
BOX_HZ, BOX_CM = 2.0, (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
BALL_PUSH_S, BALL_N = 0.25, (0.0, 5.0, 10.0, 15.0, 20.0, 25.0)
TILT_MAX_DEG, HEAD_MIN_M, SHARE_MIN, SPEED_MAX = 45.0, 0.25, 0.5, 0.05
RESULT_MAX_BYTES = 1 << 20
UNSTABLE = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
            mujoco.mjtWarning.mjWARN_BADQVEL)


class BadResult(ValueError):
    """A result this script cannot check (one line, exit 2)."""


def read_result(path: str) -> dict:
    """The object, height, 24 joint angles and placement (where its hips go) of a
    result.json, checked: never a guess."""
    import os
    import stat

    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise BadResult(f"{path} is not a regular file")
        with open(path, "rb") as f:
            raw = f.read(RESULT_MAX_BYTES + 1)
    except OSError as err:
        raise BadResult(f"cannot read {path}: {err.strerror or err}") from None
    if len(raw) > RESULT_MAX_BYTES:
        raise BadResult(f"{path} is larger than {RESULT_MAX_BYTES >> 10} KiB")
    try:
        result = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as err:
        raise BadResult(f"{path} is not JSON: {type(err).__name__}") from None
    return read_result_data(result)


def read_result_data(result) -> dict:
    """``read_result`` of a result already parsed (a JSON object): the object, height, 24
    joint angles and placement, checked."""
    import math

    if not isinstance(result, dict):
        raise BadResult("a result is a JSON object")
    obj, height, pose = result.get("object"), result.get("true_height_cm"), result.get(
        "best_pose")
    if obj not in ("box", "ball"):
        raise BadResult(f"object must be box or ball, got {obj!r}")
    lo, hi = HEIGHT_RANGE_CM
    if (isinstance(height, bool) or not isinstance(height, (int, float))
            or not math.isfinite(height) or not lo <= height <= hi):
        raise BadResult(f"true_height_cm must be a number in {lo:g}..{hi:g}, got {height!r}")
    if not isinstance(pose, dict):
        raise BadResult("best_pose must be an object of joint names")
    unknown = sorted(set(pose) - set(nao.JOINT_NAMES))
    missing = [n for n in nao.JOINT_NAMES if n not in pose]
    if unknown or missing:
        raise BadResult("best_pose: " + "; ".join(
            ([f"unknown joints {', '.join(map(repr, unknown[:3]))}"] if unknown else [])
            + ([f"missing joints {', '.join(missing[:3])}"] if missing else [])))
    joints = {}
    for name in nao.JOINT_NAMES:
        entry = pose[name]
        q = entry.get("rad") if isinstance(entry, dict) else None
        if isinstance(q, bool) or not isinstance(q, (int, float)) or not math.isfinite(q):
            raise BadResult(f"best_pose.{name}.rad must be a finite number, got {q!r}")
        lo_q, hi_q = nao.joint_limits_rad(name)
        if not lo_q - 1e-6 <= q <= hi_q + 1e-6:
            raise BadResult(f"best_pose.{name}.rad = {q:g} is outside the joint's limits "
                            f"{lo_q:.4f}..{hi_q:.4f}")
        joints[name] = float(q)
    try:
        offset = placement.of(result)
    except ValueError as err:
        raise BadResult(str(err)) from None
    return {"object": obj, "true_height_cm": float(height), "joints": joints,
            placement.KEY: offset}


class World:
    """The model and one simulation, with the ids the checks read."""

    def __init__(self, obj: str, height_cm: float):
        self.obj = obj
        self.m = build_scene(obj, height_cm).c_model
        self.d = mujoco.MjData(self.m)
        m = self.m

        self.torso = m.body("Torso").id
        self.object = m.body(obj).id
        self.hips, self.head = m.site("hips").id, m.site("head").id
        self.robot_body = m.body_rootid == self.torso
        self.robot_geom = self.robot_body[m.geom_bodyid]
        self.object_geom = m.geom_bodyid == self.object
        self.mass = float(m.body_mass[self.robot_body].sum())
        self.base, self.base_dof = m.joint("base").qposadr[0], m.joint("base").dofadr[0]
        self.size = m.geom_size[np.flatnonzero(self.object_geom)[0]]
        self.drive = m.nu - 1  # the object's actuator (box: lateral servo; unused for the ball)

    def pose(self, joints: dict) -> None:
        """Joint angles (rad, by joint name) into qpos and the servo targets."""
        m, d = self.m, self.d
        servos = {m.actuator(a).name for a in range(m.nu)}
        for joint, q in joints.items():
            d.qpos[m.joint(joint).qposadr[0]] = q
            if joint in servos:  # the slaved RHipYawPitch has none
                d.ctrl[m.actuator(joint).id] = q

    def touching(self) -> bool:
        mujoco.mj_forward(self.m, self.d)
        for c in self.d.contact[:self.d.ncon]:
            if (self.robot_geom[c.geom1] or self.robot_geom[c.geom2]) and c.dist < 0:
                return True
        return False

    def place(self, ahead_m: float = 0.0) -> None:
        """Torso upright, hips over the object's centre (``ahead_m`` ahead of it along the
        robot's forward axis), lowered from high up to just above the first contact, then
        dropped."""
        d, b = self.d, self.base
        d.qpos[b + 3:b + 7] = (1.0, 0.0, 0.0, 0.0)
        d.qpos[b + 2] = 1.0
        mujoco.mj_forward(self.m, d)
        d.qpos[b:b + 2] += d.xpos[self.object][:2] - d.site_xpos[self.hips][:2]
        d.qpos[b] += ahead_m
        while not self.touching():
            d.qpos[b + 2] -= 0.002
        d.qpos[b + 2] += 0.002 + DROP_M
        d.qvel[:] = 0.0
        mujoco.mj_forward(self.m, d)

    def state(self) -> dict:
        d = self.d
        up = d.xmat[self.torso].reshape(3, 3)[:, 2]
        tilt = float(np.degrees(np.arccos(np.clip(up[2], -1.0, 1.0))))
        rel = d.site_xpos[self.hips][:2] - d.xpos[self.object][:2]
        if self.obj == "box":
            frame = d.xmat[self.object].reshape(3, 3)[:2, :2]
            local = np.abs(frame.T @ rel)
            on_seat = bool(np.all(local < self.size[:2]))
        else:
            on_seat = bool(np.linalg.norm(rel) < 0.5 * self.size[0])
        return {"tilt_deg": tilt, "head_m": float(d.site_xpos[self.head][2]),
                "on_seat": on_seat}

    def share_and_speed(self) -> tuple[float, float]:
        """Share of the robot's weight on the object (vertical contact force on the robot /
        m g) and the torso's linear speed [m/s]."""
        m, d = self.m, self.d
        mujoco.mj_forward(m, d)
        force, frame = np.zeros(6), None
        up = 0.0
        for i, c in enumerate(d.contact[:d.ncon]):
            g1, g2 = c.geom1, c.geom2
            if not ((self.robot_geom[g1] and self.object_geom[g2])
                    or (self.robot_geom[g2] and self.object_geom[g1])):
                continue
            mujoco.mj_contactForce(m, d, i, force)
            frame = c.frame.reshape(3, 3)
            world = frame.T @ force[:3]  # on geom2, along the normal from geom1 to geom2
            up += world[2] if self.robot_geom[g2] else -world[2]
        speed = float(np.linalg.norm(d.qvel[self.base_dof:self.base_dof + 3]))
        return up / (self.mass * 9.81), speed

    def run(self, seconds: float, level: int, t0: float, worst: dict) -> None:
        m, d = self.m, self.d
        for _ in range(round(seconds / m.opt.timestep)):
            t = d.time - t0
            if self.obj == "box":
                amp = BOX_CM[level] / 100.0 if t < DRIVE_S else 0.0
                ramp = np.sin(np.pi * min(t, DRIVE_S) / DRIVE_S) ** 2  # smooth in and out
                d.ctrl[self.drive] = amp * ramp * np.sin(2 * np.pi * BOX_HZ * t)
            else:
                d.xfrc_applied[self.object] = 0.0
                if t < BALL_PUSH_S and BALL_N[level] > 0:
                    towards = d.site_xpos[self.hips][:2] - d.xpos[self.object][:2]
                    towards /= max(np.linalg.norm(towards), 1e-9)
                    d.xfrc_applied[self.object, :2] = BALL_N[level] * towards
            mujoco.mj_step(m, d)
            if (any(d.warning[w].number for w in UNSTABLE)
                    or not np.all(np.isfinite(d.qpos))):
                worst["unstable"] = True
                break
            s = self.state()
            worst["tilt_deg"] = max(worst["tilt_deg"], s["tilt_deg"])
            worst["head_m"] = min(worst["head_m"], s["head_m"])
            worst["on_seat"] = worst["on_seat"] and s["on_seat"]
        d.xfrc_applied[:] = 0.0


def check(result: dict) -> list[dict]:
    """One row per level: worst tilt, lowest head, hips always over the seat, then at the end
    of the hold the weight share and speed, and whether the robot is still seated."""
    world = World(result["object"], float(result["true_height_cm"]))
    world.pose(result["joints"])
    world.place(result.get(placement.KEY, 0.0))  # where the result says
    mujoco.mj_step(world.m, world.d, nstep=round(LAND_S / world.m.opt.timestep))
    rows = []
    levels = len(BOX_CM)
    for level in range(levels):
        worst = {"tilt_deg": 0.0, "head_m": np.inf, "on_seat": True, "unstable": False}
        hold = FINAL_HOLD_S if level == levels - 1 else HOLD_S
        world.run(DRIVE_S + hold, level, world.d.time, worst)
        share, speed = world.share_and_speed()
        seated = (worst["tilt_deg"] < TILT_MAX_DEG and worst["head_m"] > HEAD_MIN_M
                  and worst["on_seat"] and share >= SHARE_MIN and not worst["unstable"])
        rows.append({"level": level, "shake": (f"{BOX_CM[level]:g} cm" if world.obj == "box"
                                               else f"{BALL_N[level]:g} N"),
                     "worst_tilt_deg": round(worst["tilt_deg"], 1),
                     "lowest_head_m": round(float(worst["head_m"]), 3),
                     "hips_on_seat": worst["on_seat"], "weight_share": round(share, 3),
                     "speed_m_s": round(speed, 4), "unstable": worst["unstable"],
                     "seated": bool(seated),
                     "at_rest": bool(speed < SPEED_MAX)})
        if not seated:
            break
    return rows


def describe(obj: str) -> str:
    """The check in a few words, for summaries."""
    shakes = (f"{DRIVE_S:g} s shakes up to {BOX_CM[-1]:g} cm" if obj == "box"
              else f"pushes up to {BALL_N[-1]:g} N")
    return f"{shakes}, a {FINAL_HOLD_S:g} s hold; written apart from the protocol"


def seated_at_rest(rows: list[dict]) -> bool:
    """Through every level, and at rest after the final hold."""
    return len(rows) == len(BOX_CM) and rows[-1]["seated"] and rows[-1]["at_rest"]


def verdict(rows: list[dict]) -> str:
    """"seated at rest", or "fell at level N" (also: seated, not at rest, after the last)."""
    return "seated at rest" if seated_at_rest(rows) else f"fell at level {rows[-1]['level']}"


def check_pose(obj: str, height_cm: float, joints: dict, ahead_m: float = 0.0) -> str:
    """``verdict`` of a pose (24 joint angles by name, rad) on ``obj`` at ``height_cm``, its
    hips set down ``ahead_m`` ahead of the object's centre."""
    return verdict(check({"object": obj, "true_height_cm": float(height_cm),
                          "joints": dict(joints), placement.KEY: float(ahead_m)}))


def vouch(obj: str, height_cm: float, pose_table: dict, verified_fitness: float,
          ahead_m: float = 0.0) -> str | None:
    """What the atlas and the CLI record of a checked pose (``pose_table``: joint name ->
    {"rad": ...}, as result.json's ``best_pose``; ``ahead_m``: its placement): the verdict of
    an F = 1 pose (~2 s of MuJoCo C), None below F = 1 (nothing to vouch for)."""
    if verified_fitness < 1.0 - 1e-6:
        return None
    return check_pose(obj, height_cm, {name: row["rad"] for name, row in pose_table.items()},
                      ahead_m)
