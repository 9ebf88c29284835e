"""The atlas's files: ``atlas.json`` and ``atlas.csv`` (each written whole, then moved into
place), a ``naoqi/<object><height>cm.json`` a pose, ``atlas.png`` (the verified level against
the height, per object) and ``atlas_grid.png`` (a picture per entry)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

ATLAS_FILE = "atlas.json"
# The atlas that ships with the package (nao_mjx/data/atlas.json).
SHIPPED = Path(__file__).resolve().parent / "data" / ATLAS_FILE


def load_atlas(path=SHIPPED) -> list[dict]:
    """The entries of an ``atlas.json`` ([] when there is none)."""
    path = Path(path)
    if not path.is_file():
        return []
    data = json.loads(path.read_text())
    return list(data.get("entries", []))


def resumed_meta(path: Path, meta: dict) -> tuple[dict, dict]:
    """(meta, settings) of a run resuming the atlas at ``path`` with ``meta`` (its own:
    ``preset``, ``seed``, ``config``): the meta the atlas's build wrote, where it records a
    config, and the settings of ``meta`` that differ from it by dotted name (``preset``,
    ``seed``, ``fitness.final_hold_s``, ...: ``config.changed``); else ``meta`` and {}."""
    from nao_mjx import config as config_lib

    path = Path(path)
    built = json.loads(path.read_text()) if path.is_file() else {}
    if "config" not in built:
        return meta, {}
    built = {k: v for k, v in built.items() if k != "entries"}
    settings = {k: meta[k] for k in ("preset", "seed") if built.get(k) != meta.get(k)}
    settings.update(config_lib.changed(built["config"], meta["config"]))
    return built, settings


def write_atlas(out: Path, entries: list[dict], meta: dict) -> None:
    """atlas.json and atlas.csv (each written whole, then moved into place)."""
    import csv

    entries = sorted(entries, key=lambda e: (e["object"], e["height_cm"]))
    write_json(out / ATLAS_FILE, entries, meta)
    keys = ["object", "height_cm", "verified_fitness", "verified_levels", "worlds_holding",
            "search_fitness", "servo_load_max", "symmetric", "margin_nominal",
            "margin_held_out_min", "evaluations", "checks", "seconds", "started_from_cm", "holds"]
    tmp = out / "atlas.csv.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        # The world share as "k/n" (single worlds holding the entry's level, of n).
        w.writerows({**e, "worlds_holding": "/".join(map(str, e.get("worlds_holding") or []))}
                    for e in entries)
    os.replace(tmp, out / "atlas.csv")
    (out / "naoqi").mkdir(exist_ok=True)  # one naoqi_pose.json a pose, as evolve writes it
    for e in entries:
        path = out / "naoqi" / f"{e['object']}{e['height_cm']:g}cm.json"
        path.write_text(json.dumps(naoqi_of(e), indent=2) + "\n")


def write_json(path: Path, entries: list[dict], meta: dict) -> None:
    """An ``atlas.json`` alone: ``meta`` and the ``entries``, each list of entries in it
    (``entries``, ``alternates``) in (object, height) order; written whole, then moved into
    place."""
    def ordered(es):
        return sorted(es, key=lambda e: (e["object"], e["height_cm"]))

    body = {**{k: ordered(v) if k == "alternates" else v for k, v in meta.items()},
            "entries": ordered(entries)}
    tmp = Path(str(path) + ".tmp")
    tmp.write_text(json.dumps(body, indent=1) + "\n")
    os.replace(tmp, path)


def naoqi_of(entry: dict) -> dict:
    """The entry's pose as ``ALMotion.angleInterpolation`` arguments (``naoqi_pose.json``)."""
    from nao_mjx import nao
    from nao_mjx import results as results_lib

    from nao_mjx import placement

    joints = np.array([entry["pose"][name]["rad"] for name in nao.JOINT_NAMES])
    return results_lib.naoqi_pose(
        joints, placement=placement.words(entry["object"], placement.of(entry)))


def plot_atlas(entries: list[dict], path: Path) -> None:
    """The verified F against the height, one line per object."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.4), dpi=100)
    for obj, style in (("box", "s-"), ("ball", "o-")):
        rows = sorted((e for e in entries if e["object"] == obj), key=lambda e: e["height_cm"])
        if rows:
            ax.plot([e["height_cm"] for e in rows], [e["verified_fitness"] for e in rows],
                    style, label=obj)
    ax.set_xlabel("object height [cm]")
    ax.set_ylabel("verified F (both checks)")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# Pictures a row of the grid: an atlas at every quarter centimetre stays a page wide.
GRID_COLUMNS = 9


def _grid_places(entries: list[dict], columns: int) -> dict[int, tuple[int, int]]:
    """index into ``entries`` -> (row, column): each object's entries in height order, from a
    new row, ``columns`` to a row."""
    places, row = {}, 0
    for obj in sorted({e["object"] for e in entries}):
        mine = sorted((i for i, e in enumerate(entries) if e["object"] == obj),
                      key=lambda i: entries[i]["height_cm"])
        for k, i in enumerate(mine):
            places[i] = (row + k // columns, k % columns)
        row += -(-len(mine) // columns)
    return places


def picture_grid(entries: list[dict], path: Path, config, size=(240, 180),
                 columns: int = GRID_COLUMNS) -> None:
    """One picture per entry (the pose at the end of its check's strongest level, nominal
    world; re-simulated): each object's entries in height order, ``columns`` a row."""
    from PIL import Image, ImageDraw

    from nao_mjx import discover as discover_lib
    from nao_mjx import results as results_lib
    from nao_mjx import scene as scene_lib
    from nao_mjx import verification
    from nao_mjx.atlas_entry import config_for
    from nao_mjx.render import render_png

    places = _grid_places(entries, columns)
    rows = 1 + max((r for r, _ in places.values()), default=0)
    grid = Image.new("RGB", (size[0] * min(columns, max(len(entries), 1)), size[1] * rows),
                     "white")
    for i, e in enumerate(entries):
        scene = scene_lib.build_scene(e["object"], e["height_cm"], physics=config.physics,
                                      config=config.scene)
        genome = results_lib.genome_of_pose_table(e["pose"])
        qpos, ctrl = verification.seated_state(scene, config_for(e, config), genome,
                                               e.get("discovered_height_cm"))
        tile = path.with_suffix(".tile.png")
        render_png(scene, qpos, tile, camera=discover_lib.side_camera(), width=size[0],
                   height=size[1], ctrl=ctrl)
        image = Image.open(tile).convert("RGB")
        ImageDraw.Draw(image).text((6, 4), f"{e['object']} {e['height_cm']:g} cm: "
                                           f"F {e['verified_fitness']:.1f}", fill=(0, 0, 0))
        row, column = places[i]
        grid.paste(image, (size[0] * column, size[1] * row))
        tile.unlink(missing_ok=True)
    grid.save(path)
