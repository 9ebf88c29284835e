"""Shared command-line plumbing of the benchmark scripts: argument parser, CSV, Markdown."""

from __future__ import annotations

import argparse
import csv


def scene_parser(doc: str, pops_default, jax_runtime: bool = True) -> argparse.ArgumentParser:
    """``--object --height --pops --csv``; prepares XLA and the compilation cache first."""
    if jax_runtime:
        from nao_mjx import runtime

        runtime.prepare_xla_env()
        runtime.enable_compilation_cache()
    ap = argparse.ArgumentParser(description=doc,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--object", default="box")
    ap.add_argument("--height", type=float, default=15.0)
    ap.add_argument("--pops", type=int, nargs="+", default=list(pops_default))
    ap.add_argument("--csv", default=None)
    return ap


def write_csv(rows: list[dict], path: str | None) -> None:
    if path:
        with open(path, "w", newline="") as f:
            names = list(dict.fromkeys(k for r in rows for k in r))  # union, first-seen order
            writer = csv.DictWriter(f, fieldnames=names)
            writer.writeheader()
            writer.writerows(rows)


def print_markdown(rows: list[dict], keys=None) -> None:
    keys = [k for k in (keys or list(rows[0])) if k in rows[0]]
    print("\n| " + " | ".join(keys) + " |\n|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(str(r.get(k, "")) for k in keys) + " |")
