"""Fourth-session rule choice: the procedure of gesture.md ("The event rule, re-chosen"), on recorded grids.

    .venv/bin/python docs/results/gesture_fourth_session/choose_rule.py \
        --fresh docs/results/gesture_fourth_session/fresh_shipped_grid.json \
        --teleop docs/results/gesture_fourth_session/teleop_shipped_grid.json
    .venv/bin/python docs/results/gesture_fourth_session/choose_rule.py --show 0.9,3,1.5,1,0.0015 --fresh F --teleop T ...

Prints the chosen rule (or, with --show, the given rules) with its figures on every grid given.
"""
import argparse
import json

KEY = ("threshold", "consecutive", "refractory_s", "settle_frames", "settle_motion")
SHIPPED = (0.98, 2, 1.5, 1, 0.0015)


def rows(path: str) -> tuple[dict, float]:
    d = json.load(open(path))
    return {tuple(r[k] for k in KEY): r for r in d["grid"]}, d["idle_min"]


def events(row: dict, idle_min: float) -> int:
    return round(row["false_per_min"] * idle_min)


ap = argparse.ArgumentParser()
ap.add_argument("--fresh", required=True, help="grid of fresh people (tuning, or test with --show)")
ap.add_argument("--teleop", required=True, help="grid of teleoperation seeds")
ap.add_argument("--also", action="append", default=[], help="more grids to report (held-out sets)")
ap.add_argument("--show", action="append", default=[], help="report this rule: threshold,consecutive,refractory,settle_frames,settle_motion")
args = ap.parse_args()
fresh, fresh_idle = rows(args.fresh)
teleop, teleop_min = rows(args.teleop)
if args.show:
    chosen = [tuple(float(x) if i in (0, 2, 4) else int(x) for i, x in enumerate(s.split(","))) for s in args.show]
else:
    limit = events(teleop[SHIPPED], teleop_min)
    ok = [k for k in fresh if fresh[k]["false_per_min"] == 0 and events(teleop[k], teleop_min) <= limit]
    best = max(fresh[k]["accuracy"] for k in ok)
    tied = [k for k in ok if fresh[k]["accuracy"] == best]
    tied.sort(key=lambda k: (events(teleop[k], teleop_min), -k[0], -k[1], k[2], (k[3], k[4]) != SHIPPED[3:]))
    print(f"{len(ok)} of {len(fresh)} rules pass the constraints (teleop events <= {limit}); "
          f"{len(tied)} tie at {100 * best:.1f} %")
    chosen = [tied[0], SHIPPED]
for k in chosen:
    line = [f"rule {k}: fresh {100 * fresh[k]['accuracy']:.1f} % ({events(fresh[k], fresh_idle)} idle events)",
            f"teleop {events(teleop[k], teleop_min)} events"]
    for path in args.also:
        other, other_idle = rows(path)
        line.append(f"{path.split('/')[-1]} {100 * other[k]['accuracy']:.1f} % ({events(other[k], other_idle)} idle events)")
    print("; ".join(line))
