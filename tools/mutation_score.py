"""Mutation score per module from the last ``mutmut run`` (README, development notes).

Reads ``mutmut results --all true`` and prints, per mutated module, the mutants, how many
the tests killed, survived, had no test or timed out, and the score killed / mutants.
Mutants a run did not check (outside a filtered ``mutmut run "MODULE*"``) are left out.
Exit code 1 when a module scores below ``--target`` (default 90 %).
"""

from __future__ import annotations

import argparse
import collections
import subprocess
import sys


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target", type=float, default=90.0, help="per-module %% (default: 90)")
    parser.add_argument("--list", action="store_true", help="also list the surviving mutants")
    args = parser.parse_args()
    out = subprocess.run(
        ["mutmut", "results", "--all", "true"], capture_output=True, text=True, check=True
    ).stdout
    counts: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    survivors: list[str] = []
    for line in out.splitlines():
        if ": " not in line:
            continue
        name, status = line.strip().rsplit(": ", 1)
        if status == "not checked":  # outside a filtered run (mutmut run "MODULE*")
            continue
        module = name.split(".x")[0].rsplit(".x_", 1)[0]
        counts[module][status] += 1
        if status != "killed":
            survivors.append(f"{status:>10}  {name}")
    print(
        f"{'module':40} {'mutants':>8} {'killed':>7} {'survived':>9} {'no tests':>9} {'score':>7}"
    )
    worst = 100.0
    total = collections.Counter[str]()
    for module in sorted(counts):
        c = counts[module]
        total.update(c)
        n = sum(c.values())
        score = 100.0 * c["killed"] / n
        worst = min(worst, score)
        print(
            f"{module:40} {n:8d} {c['killed']:7d} {c['survived']:9d} {c['no tests']:9d} "
            f"{score:6.1f}%"
        )
    n = sum(total.values())
    if n:
        print(
            f"{'all':40} {n:8d} {total['killed']:7d} {total['survived']:9d} "
            f"{total['no tests']:9d} {100.0 * total['killed'] / n:6.1f}%"
        )
    if args.list:
        print("\n".join(survivors))
    return 0 if worst >= args.target else 1


if __name__ == "__main__":
    sys.exit(main())
