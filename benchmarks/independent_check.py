"""Re-check a result's pose in plain MuJoCo with none of the project's protocol code.

The command line of ``nao_mjx.independent`` (its docstring says what it simulates and why it
is written apart from the protocol). Exit 0 when the robot sits at rest on the seat after the
last hold, 1 when it does not, 2 (one line) for a result it cannot check: not a JSON object, an
object other than box or ball, a height outside the accepted range, a pose that does not give
every hinge a finite angle inside its joint limits.

  python benchmarks/independent_check.py runs/box15cm-cpu-seed0/result.json
"""

from __future__ import annotations

import argparse
import json
import sys

from nao_mjx.independent import (BOX_CM, FINAL_HOLD_S, BadResult, check,  # noqa: F401
                                 read_result, seated_at_rest)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("result", help="a run's result.json")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args(argv)
    try:
        result = read_result(args.result)
        if args.json:  # a --json that cannot be written is said now, not after the minute
            open(args.json, "a").close()
    except BadResult as err:
        print(f"error: cannot check {args.result}: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"error: cannot write --json {args.json}: {err.strerror or err}",
              file=sys.stderr)
        return 2
    rows = check(result)
    print("| " + " | ".join(rows[0]) + " |\n|" + "---|" * len(rows[0]))
    for r in rows:
        print("| " + " | ".join(str(v) for v in r.values()) + " |")
    last = rows[-1]
    ok = seated_at_rest(rows)
    print(f"{'seated at rest' if ok else 'NOT seated at rest'} after the strongest level and a "
          f"{FINAL_HOLD_S:g} s hold" if ok or len(rows) == len(BOX_CM) else
          f"NOT seated: fell at level {last['level']} ({last['shake']})")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
