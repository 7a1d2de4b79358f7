#!/usr/bin/env python3
"""failure_features.py - read the plans and placement reports a site stored,
and split its depositions by two things the planner's map shows at the
chosen pose, to see which of them tell the failed ones apart:

- the perch: how high the stone's predicted centre of mass rests above the
  lowest cell of the structure within --radius of it (on the structure the
  plan was made on);
- a repeat: an earlier deposition failed within --radius of the same
  predicted rest, and the structure there has not changed since by more
  than --unchanged (the same spot, tried again).

For each it prints the depositions and failures on either side of --bound
(perch) or with and without (repeat), the mean level-5 success probability
of each side, and the area under the ROC curve of the perch and of the
success probability as predictors of a failure (0.5: no better than a coin).
A deposition is failed when its report says FAILED_DEPOSITION (the robot's
verdict; the simulated robot's is a rest more than 2 cm from the plan's
prediction, or off the map); failed pickups are left out.

Usage (from a checkout, in a Python environment with the package's
requirements and its stubs generated in place, `make -C python stubs`, as
python/run_tests.sh does in .venv):

    sqlite3 target/experiments/experiments.db ".backup /tmp/copy.db"
    .venv/bin/python docs/tools/failure_features.py /tmp/copy.db \
        [--site NAME ...] [--radius 0.05] [--bound 0.06] [--unchanged 0.01]

Without --site every site of the database is read, each on its own and all
together. docs/ALGORITHMS.md ("Perched poses") has what it found.
"""

import argparse
import math
import os
import sqlite3
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "python"))
from cairn.v1 import geometry_pb2, placement_pb2, plan_pb2  # noqa: E402


class Map:
    """A stored height map; cell (ix, iy) has its centre at the origin plus
    (ix, iy) cells, as `cairn_core::geom::HeightMap`."""

    def __init__(self, blob):
        m = geometry_pb2.HeightMap()
        m.ParseFromString(blob)
        self.nx, self.ny, self.cell = m.nx, m.ny, m.cell
        self.ox, self.oy = m.origin_x, m.origin_y
        self.h = list(m.heights)

    def within(self, x, y, r):
        """The flat indices of the cells whose centres lie within r of (x, y)."""
        x0 = max(0, math.ceil((x - r - self.ox) / self.cell))
        x1 = min(self.nx - 1, math.floor((x + r - self.ox) / self.cell))
        y0 = max(0, math.ceil((y - r - self.oy) / self.cell))
        y1 = min(self.ny - 1, math.floor((y + r - self.oy) / self.cell))
        return [iy * self.nx + ix for iy in range(y0, y1 + 1) for ix in range(x0, x1 + 1)
                if math.hypot(self.ox + ix * self.cell - x, self.oy + iy * self.cell - y) <= r]


def auc(scores, failed):
    """P(score of a failed deposition > score of a placed one), ties half."""
    pos = [s for s, f in zip(scores, failed) if f]
    neg = [s for s, f in zip(scores, failed) if not f]
    if not pos or not neg:
        return float("nan")
    wins = sum(1.0 if a > b else 0.5 if a == b else 0.0 for a in pos for b in neg)
    return wins / (len(pos) * len(neg))


def depositions(db, site_id, radius, unchanged):
    """One dict per deposition of the site with a stored plan, in order."""
    maps = {v: Map(b) for v, b in db.execute("SELECT version, height_map FROM structures WHERE site_id = ?", (site_id,))}
    plans = {}
    for pid, version, blob in db.execute("SELECT id, structure_version, plan FROM plans WHERE site_id = ?", (site_id,)):
        p = plan_pb2.DepositionPlan()
        p.ParseFromString(blob)
        if p.poses:
            plans[pid] = (version, p.poses[0])
    out = []
    for (blob,) in db.execute("SELECT report FROM placements WHERE site_id = ? ORDER BY sequence", (site_id,)):
        r = placement_pb2.PlacementReport()
        r.ParseFromString(blob)
        if r.outcome not in (placement_pb2.PLACEMENT_OUTCOME_PLACED, placement_pb2.PLACEMENT_OUTCOME_FAILED_DEPOSITION):
            continue
        if r.plan_id not in plans:
            continue
        version, pose = plans[r.plan_id]
        m = maps[version]
        c = pose.rest_pose.position
        cells = m.within(c.x, c.y, radius)
        if not cells:
            continue
        d = {"failed": r.outcome == placement_pb2.PLACEMENT_OUTCOME_FAILED_DEPOSITION, "p": pose.success_probability,
             "perch": c.z - min(m.h[i] for i in cells), "x": c.x, "y": c.y, "version": version, "repeat": False}
        for e in out:
            if not e["failed"] or math.hypot(e["x"] - c.x, e["y"] - c.y) > radius:
                continue
            then = maps[e["version"]]
            if (then.nx, then.ny) == (m.nx, m.ny) and max(abs(m.h[i] - then.h[i]) for i in m.within(e["x"], e["y"], radius)) < unchanged:
                d["repeat"] = True
                break
        out.append(d)
    return out


def report(name, ds, bound):
    if not ds:
        print(f"{name}: no depositions with a stored plan")
        return

    def side(sel):
        n, f = len(sel), sum(d["failed"] for d in sel)
        mean_p = sum(d["p"] for d in sel) / n if n else float("nan")
        return f"{f} of {n} failed ({100 * f / n if n else float('nan'):.0f} %), mean success probability {mean_p:.2f}"

    failed = [d["failed"] for d in ds]
    print(f"{name}: {len(ds)} depositions, {sum(failed)} failed")
    print(f"  perch under {bound * 100:.0f} cm: {side([d for d in ds if d['perch'] < bound])}")
    print(f"  perch {bound * 100:.0f} cm or more: {side([d for d in ds if d['perch'] >= bound])}")
    print(f"  a failure at the same unchanged spot before: {side([d for d in ds if d['repeat']])}")
    print(f"  none: {side([d for d in ds if not d['repeat']])}")
    print(f"  AUC of the perch {auc([d['perch'] for d in ds], failed):.3f}, of 1 - success probability {auc([-d['p'] for d in ds], failed):.3f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("database")
    ap.add_argument("--site", action="append", default=[], help="site name (repeat); default every site")
    ap.add_argument("--radius", type=float, default=0.05, help="m, around the predicted rest")
    ap.add_argument("--bound", type=float, default=0.06, help="m, the perch the split is at")
    ap.add_argument("--unchanged", type=float, default=0.01, help="m, the most the structure may change for a repeat")
    a = ap.parse_args()
    db = sqlite3.connect(f"file:{a.database}?mode=ro", uri=True)
    sites = db.execute("SELECT id, name FROM sites ORDER BY name").fetchall()
    if a.site:
        sites = [s for s in sites if s[1] in a.site]
        missing = set(a.site) - {s[1] for s in sites}
        if missing:
            sys.exit(f"no such site: {', '.join(sorted(missing))}")
    every = []
    for site_id, name in sites:
        ds = depositions(db, site_id, a.radius, a.unchanged)
        report(name, ds, a.bound)
        every += ds
    if len(sites) > 1:
        report("all", every, a.bound)


if __name__ == "__main__":
    main()
