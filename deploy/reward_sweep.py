#!/usr/bin/env python3
"""Re-scores the episodes of an rdar_eval run (episodes.jsonl) under a grid of reward weights and
prints, per weight set, each method's mean return next to its collision rate: a reward that pays
for hiding agents gives a filtered method that collides more a higher return than no filter.

The return of an episode under weights w is recomputed exactly from its record (sim.reward with
progress_cap 1, common/sim/README.md "Reward"):
  R = w.progress * limit_progress / n - w.comfort * steps * (1 - comfort_mean) / n
      - w.collision * collision - w.off_road * off_road - w.red_light * red_light - w.stop_line * stop_line
with n = the run's episode length in steps. Only records written with limit_progress are used.

  deploy/reward_sweep.py runs/eval/episodes.jsonl [--k 10] [--steps 50]
"""
import argparse
import json
import math
import sys


def load(path, k):
    eps = {}
    skipped = 0
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                skipped += 1  # a torn last line of a killed run
                continue
            if r["method"] == "log" or r["done_reason"].startswith("sim_error"):
                continue
            if r.get("limit_progress", -1) < 0:
                skipped += 1
                continue
            if r["k"] != k and r["method"] != "no_filter":
                continue
            eps.setdefault(r["method"], {})[(r["scenario"], r["seed"])] = r
    return eps, skipped


def episode_return(r, w, n):
    return (w["progress"] * r["limit_progress"] / n - w["comfort"] * r["steps"] * (1 - r["comfort_mean"]) / n
            - w["collision"] * r["collision"] - w["off_road"] * r["off_road"]
            - w["red_light"] * r["red_light"] - w["stop_line"] * r["stop_line"])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("episodes", help="episodes.jsonl of an rdar_eval run")
    ap.add_argument("--k", type=int, default=10, help="k of the filtered methods (default 10)")
    ap.add_argument("--steps", type=int, default=50, help="episode length n in steps (default 50)")
    a = ap.parse_args()
    try:
        eps, skipped = load(a.episodes, a.k)
    except OSError as e:
        sys.exit(f"reward_sweep: {a.episodes}: {e.strerror}")
    if "no_filter" not in eps:
        sys.exit(f"reward_sweep: {a.episodes}: no no_filter episodes with limit_progress (re-run rdar_eval with this build)")
    # Pairs every method ran (valid), so all means are over the same pairs.
    common = set.intersection(*(set(v) for v in eps.values()))
    methods = sorted(eps, key=lambda m: (m != "no_filter", m))
    print(f"{len(common)} pairs common to {len(methods)} methods ({', '.join(methods)}); {skipped} records skipped")
    coll = {m: sum(eps[m][p]["collision"] for p in common) / max(1, len(common)) for m in methods}
    prog = {m: sum(eps[m][p]["limit_progress"] for p in common) / max(1, len(common)) / a.steps for m in methods}
    print("collision rate: " + ", ".join(f"{m} {100 * coll[m]:.1f} %" for m in methods))
    print("progress (episodes at the limit): " + ", ".join(f"{m} {prog[m]:.3f}" for m in methods))
    print()
    grid = []
    for c in (0.2, 0.5, 1.0, 2.0, 5.0, 10.0):
        grid.append(dict(progress=1.0, comfort=0.2, collision=c, off_road=c / 2, red_light=c / 2, stop_line=c / 4))
    print("| collision | off_road, red_light | stop_line | " + " | ".join(f"R({m})" for m in methods) +
          " | methods that collide more than no filter yet score higher |")
    print("|" + "---|" * (4 + len(methods)))
    for w in grid:
        mean = {m: sum(episode_return(eps[m][p], w, a.steps) for p in common) / max(1, len(common)) for m in methods}
        paying = [m for m in methods if m != "no_filter" and coll[m] > coll["no_filter"] and mean[m] >= mean["no_filter"]]
        print(f"| {w['collision']:g} | {w['off_road']:g} | {w['stop_line']:g} | " +
              " | ".join(f"{mean[m]:.3f}" for m in methods) + f" | {', '.join(paying) or 'none'} |")


if __name__ == "__main__":
    main()
