"""The fitness protocol's math, shared by the MJX rollout and the MuJoCo C reference.

Every function takes ``xp`` (``numpy`` or ``jax.numpy``) so that both engines run the identical
drive signals and survival measurements.
"""

from __future__ import annotations

import numpy as np


def level_amplitudes(peak: float, num_levels: int) -> np.ndarray:
    """Level l gets l / (L - 1) of the peak (level 0: none). ``f32[L]``."""
    return (peak * np.arange(num_levels) / (num_levels - 1)).astype(np.float32)


def box_target(tau, amplitude, frequency_hz, ramp_s, kv_over_kp, xp=np):
    """Shake-table target [m] at shake time ``tau`` [s] (< 0: before the shake).

    Lateral sinusoid ``A sin(2 pi f tau)`` under a smoothstep ramp of ``ramp_s``; the returned
    target adds the velocity feed-forward ``(kv/kp) dy/dt`` so the PD table tracks without lag.
    """
    w = 2.0 * np.pi * frequency_hz
    tau = xp.maximum(tau, 0.0)
    ramp_s = xp.maximum(ramp_s, 1e-6)  # branch-free under jit; 0 means an (almost) hard start
    u = xp.clip(tau / ramp_s, 0.0, 1.0)
    ramp = u * u * (3.0 - 2.0 * u)
    dramp = 6.0 * u * (1.0 - u) / ramp_s
    y = amplitude * xp.sin(w * tau) * ramp
    dy = amplitude * (w * xp.cos(w * tau) * ramp + xp.sin(w * tau) * dramp)
    return y + kv_over_kp * dy


def ball_push(tau, peak_n, push_s, xp=np):
    """Push force [N] along -x (toward the hips) at shake time ``tau``: a half-sine pulse."""
    inside = (tau >= 0.0) & (tau <= push_s)
    return xp.where(inside, peak_n * xp.sin(np.pi * xp.clip(tau, 0.0, push_s) / push_s), 0.0)


def point_box_distance(point, centre, half_size, xp=np):
    """Distance [m] from ``point [...,3]`` to an axis-aligned box (0 inside)."""
    d = xp.maximum(xp.abs(point - centre) - half_size, 0.0)
    return xp.sqrt(xp.sum(d * d, axis=-1))


def point_sphere_distance(point, centre, radius, xp=np):
    """Distance [m] from ``point [...,3]`` to a sphere's surface (0 inside)."""
    return xp.maximum(xp.sqrt(xp.sum((point - centre) ** 2, axis=-1)) - radius, 0.0)


def lowest_point_z(geom_xpos, geom_xmat, radius, half_length, is_capsule, xp=np):
    """Lowest z [m] of spheres/capsules: ``geom_xpos [k,3]``, ``geom_xmat [k,3,3]``, sizes [k]."""
    axis_z = xp.abs(geom_xmat[..., 2, 2])  # capsule axis = local z
    return xp.min(geom_xpos[..., 2] - radius - xp.where(is_capsule, axis_z * half_length, 0.0),
                  axis=-1)


def fitness_from_levels(survived, valid, xp=np):
    """F = 1/(L-1) x the highest level l with levels 0..l all survived; 0 if level 0 fails.

    Args:
      survived: ``bool[..., L]`` per-level survival.
      valid: ``bool[...]`` sitting pose, placeable, finite.
    Returns:
      (fitness ``f32[...]``, levels passed in a row from 0 ``i32[...]``).
    """
    num_levels = survived.shape[-1]
    run = xp.cumprod(survived.astype(xp.int32), axis=-1).sum(axis=-1)
    run = xp.where(valid, run, 0)
    fitness = xp.where(run > 0, (run - 1) / (num_levels - 1), 0.0).astype(xp.float32)
    return fitness, run.astype(xp.int32)
