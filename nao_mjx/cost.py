"""What a run will cost, from its resolved config alone: rollouts, steps and the largest arrays.

``estimate(config, engine, c_buffer_bytes)`` is host arithmetic (no JAX work), so the CLI can
state it in its header and refuse, before discovery, a run whose worlds cannot fit
(``check_fits``). The step counts are upper bounds: the MuJoCo C engine stops a world at its
first failure (early exit), MJX runs every step.
"""

from __future__ import annotations

from typing import NamedTuple

from nao_mjx import protocol

# Device memory a world of one MJX evaluation takes, its Data and the scan's temporaries:
# measured peak 5.7 GiB at 65,536 worlds (MJX-Warp, H100; NOTES.md, "Throughput"), ~91 KB,
# rounded up; MJX-JAX's Data of the NAO scene is 79 KB (jax.eval_shape of mjx.make_data).
MJX_WORLD_BYTES = 100 * 1024
# Host memory a world of the MuJoCo C engine takes besides its mjData buffer (the per-world
# model fields it varies, Python bookkeeping).
C_WORLD_EXTRA_BYTES = 64 * 1024
# Share of the machine's memory a run may plan to use (the rest: the OS, XLA, the check).
MEMORY_SHARE = 0.8


class Cost(NamedTuple):
    """A run's size. Rollouts are (pose, variation world) pairs, steps physics steps."""

    rollouts_per_evaluation: int  # the largest batch: max(samples, |G|, raced poses) x K
    steps_per_rollout: int  # settle, every level's drive and hold (protocol.Schedule)
    steps_per_generation: int  # samples x K x steps (+ racing), an upper bound
    check_rollouts: int  # a MuJoCo C check: the nominal world + verify.num_worlds
    steps_per_check: int  # check_rollouts x steps with the final hold
    world_bytes: int  # memory of one evaluation's worlds on its engine
    memory: str  # "host memory" (MuJoCo C) or "device memory" (MJX)

    def summary(self) -> str:
        """One line for the run's header."""
        return (f"a generation: up to {self.steps_per_generation / 1e6:,.2f} M physics steps "
                f"({self.rollouts_per_evaluation:,} rollouts of {self.steps_per_rollout:,}); "
                f"a check: {self.check_rollouts} rollouts of "
                f"{self.steps_per_check // self.check_rollouts:,}; worlds in "
                f"{self.memory}: about {_size(self.world_bytes)}")


def _size(n: float) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.0f} MiB"


def estimate(config, engine: str, c_buffer_bytes: int) -> Cost:
    """The cost of a run of ``config`` (a resolved ``Config``) on ``engine`` ("c" or "mjx");
    ``c_buffer_bytes``: ``mjModel.nbuffer`` of the scene (``Scene.c_model``)."""
    ga, k = config.ga, config.variation.num_worlds
    schedule = protocol.make_schedule(config.physics.timestep_s, config.fitness)
    check = protocol.make_schedule(config.physics.timestep_s, config.fitness,
                                   final_hold_s=config.verify.final_hold_s)
    raced = ga.race_top * ga.race_repeats if ga.race_top else 0
    poses = max(ga.num_children, ga.population_size, raced)
    rollouts = poses * k
    per_world = (c_buffer_bytes + C_WORLD_EXTRA_BYTES) if engine == "c" else MJX_WORLD_BYTES
    check_rollouts = 1 + config.verify.num_worlds
    return Cost(rollouts_per_evaluation=rollouts,
                steps_per_rollout=schedule.total_steps,
                steps_per_generation=(ga.num_children + raced) * k * schedule.total_steps,
                check_rollouts=check_rollouts,
                steps_per_check=check_rollouts * check.total_steps,
                world_bytes=rollouts * per_world,
                memory="host memory" if engine == "c" else "device memory")


def check_fits(cost: Cost, available_bytes: int) -> str | None:
    """None where the run's worlds fit ``MEMORY_SHARE`` of ``available_bytes``; else the one
    line that says why not."""
    need = cost.world_bytes
    if need <= MEMORY_SHARE * available_bytes:
        return None
    return (f"{cost.rollouts_per_evaluation:,} worlds an evaluation need about {_size(need)} "
            f"of {cost.memory}, more than {MEMORY_SHARE:.0%} of this machine's "
            f"{_size(available_bytes)}")
