#!/usr/bin/env python3
"""replay_plan.py - send a stored PlanDeposition request again, to a server
running on a copy of the database it was stored in, and print the search
counts of the new plan beside the stored plan's.

Usage (from a checkout, in a Python environment with the package's
requirements and its stubs generated in place, `make -C python stubs`, as
python/run_tests.sh does in .venv):

    sqlite3 target/experiments/experiments.db ".backup /tmp/copy.db"
    target/release/cairn-server --database /tmp/copy.db --listen 127.0.0.1:50999 &
    .venv/bin/python docs/tools/replay_plan.py /tmp/copy.db 127.0.0.1:50999 \
        [--site N] [--back K] [--time-step S]

--site N picks the N-th site by creation (default 0, the first); --back K the
K-th plan from that site's last (default 0, the last). The request is sent
as it was stored, without its expected structure version, so it plans on
the site's latest structure (the same as the stored plan's when the site
ended there). --time-step S overrides search.sim_time_step and scales
sim_iters and settle_steps to the same simulated time.

Use a copy: the server appends the new plan to the database it runs on.
"""

import argparse
import os
import sqlite3
import sys

import grpc

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "python"))
from cairn.v1 import plan_pb2, planner_pb2_grpc  # noqa: E402

COUNTS = ("candidates", "valid", "rejected_above_mars", "rejected_outside_corridor", "rejected_fell_through",
          "rejected_left_patch", "rejected_off_map", "physics_steps")
FILTER = ("kinematics_reachable_poses", "input", "kinematics_no_approach", "kinematics_unreachable", "kinematics_drive_over_stone",
          "kinematics_out_of_reach", "kinematics_cut", "after_kinematics", "after_mars", "dyn_simulations", "dyn_raced_out", "after_dynamics",
          "cut_off_reach")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("database")
    ap.add_argument("address")
    ap.add_argument("--site", type=int, default=0)
    ap.add_argument("--back", type=int, default=0)
    ap.add_argument("--time-step", type=float)
    a = ap.parse_args()
    db = sqlite3.connect(f"file:{a.database}?mode=ro", uri=True)
    site = db.execute("select id from sites order by created_at_ms limit 1 offset ?", (a.site,)).fetchone()
    if site is None:
        sys.exit(f"no site {a.site} in {a.database}")
    row = db.execute("select request, plan from plans where site_id = ? order by created_at_ms desc limit 1 offset ?",
                     (site[0], a.back)).fetchone()
    if row is None:
        sys.exit(f"site {site[0]} has no plan {a.back} from its last")
    req = plan_pb2.PlanDepositionRequest.FromString(row[0])
    stored = plan_pb2.DepositionPlan.FromString(row[1])
    req.ClearField("expected_structure_version")
    if a.time_step:
        search = req.overrides.search
        search.sim_time_step = a.time_step
        search.sim_iters = max(1, round(300 * 0.09 / a.time_step))
        search.settle_steps = max(1, round(0.18 / a.time_step))
    stub = planner_pb2_grpc.PlannerStub(grpc.insecure_channel(a.address))
    new = stub.PlanDeposition(req, timeout=1800)
    print(f"site {site[0]}, {len(req.stone_ids)} stone(s)")
    print(f"{'':28} {'stored':>8} {'replayed':>8}")
    for k in COUNTS:
        print(f"{k:28} {getattr(stored.search, k):>8} {getattr(new.search, k):>8}")
    for k in FILTER:
        print(f"{k:28} {getattr(stored.filter, k):>8} {getattr(new.filter, k):>8}")
    print(f"{'poses':28} {len(stored.poses):>8} {len(new.poses):>8}")


if __name__ == "__main__":
    main()
