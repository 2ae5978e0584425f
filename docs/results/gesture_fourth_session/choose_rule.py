"""Fourth-session rule choice: the procedures of gesture.md ("The event rule, re-chosen"), on recorded grids.

    .venv/bin/python docs/results/gesture_fourth_session/choose_rule.py \
        --fresh docs/results/gesture_fourth_session/fresh_shipped_grid.json \
        --teleop docs/results/gesture_fourth_session/teleop_shipped_grid.json
    .venv/bin/python docs/results/gesture_fourth_session/choose_rule.py --limit stop --fresh A.json,B.json --teleop C.json,D.json
    .venv/bin/python docs/results/gesture_fourth_session/choose_rule.py --show 0.9,3,1.5,1,0.0015 --fresh F --teleop T ...

Grids given as comma lists are pooled (fresh: mean accuracy of equal-sized sets; teleop: event counts).
--limit all keeps rules with no more events while operating than the shipped rule; --limit stop counts
only `stop` events (the one default-bound action that changes a running arm). Prints the chosen rule (or
the --show rules) with its figures on every grid given.
"""
import argparse
import json

KEY = ("threshold", "consecutive", "refractory_s", "settle_frames", "settle_motion")
SHIPPED = (0.98, 2, 1.5, 1, 0.0015)


def grids(paths: str) -> list[tuple[dict, float]]:
    out = []
    for path in paths.split(","):
        d = json.load(open(path))
        out.append(({tuple(r[k] for k in KEY): r for r in d["grid"]}, d["idle_min"]))
    return out


def events(gs: list[tuple[dict, float]], k: tuple, label: str = "") -> int:
    if label:
        return sum(g[k]["events_by_label"].get(label, 0) for g, _ in gs)
    return sum(round(g[k]["false_per_min"] * m) for g, m in gs)


def accuracy(gs: list[tuple[dict, float]], k: tuple) -> float:
    return sum(g[k]["accuracy"] for g, _ in gs) / len(gs)


ap = argparse.ArgumentParser()
ap.add_argument("--fresh", required=True, help="grids of fresh people (tuning, or test with --show)")
ap.add_argument("--teleop", required=True, help="grids of teleoperation seeds")
ap.add_argument("--idle", default="", help="grids whose idle must stay free of events (e.g. an idle soak)")
ap.add_argument("--limit", choices=("all", "stop"), default="all")
ap.add_argument("--also", action="append", default=[], help="more grids to report (held-out sets)")
ap.add_argument("--show", action="append", default=[], help="report this rule: threshold,consecutive,refractory,settle_frames,settle_motion")
args = ap.parse_args()
fresh, teleop = grids(args.fresh), grids(args.teleop)
idle = grids(args.idle) if args.idle else []
counted = "stop" if args.limit == "stop" else ""
if args.show:
    chosen = [tuple(float(x) if i in (0, 2, 4) else int(x) for i, x in enumerate(s.split(","))) for s in args.show]
else:
    limit = events(teleop, SHIPPED, counted)
    ok = [k for k in fresh[0][0] if events(fresh + idle, k) == 0 and events(teleop, k, counted) <= limit]
    best = max(accuracy(fresh, k) for k in ok)
    tied = [k for k in ok if accuracy(fresh, k) == best]
    tied.sort(key=lambda k: (events(teleop, k), -k[0], -k[1], k[2], (k[3], k[4]) != SHIPPED[3:]))
    print(f"{len(ok)} of {len(fresh[0][0])} rules pass the constraints ({counted or 'all'} events while operating "
          f"<= {limit}); {len(tied)} tie at {100 * best:.2f} %")
    chosen = [tied[0], SHIPPED]
per_label = all("events_by_label" in next(iter(g.values())) for g, _ in teleop)
for k in chosen:
    line = [f"rule {k}: fresh {100 * accuracy(fresh, k):.2f} % ({events(fresh, k)} idle events)",
            f"teleop {events(teleop, k)} events" + (f" ({events(teleop, k, 'stop')} stop)" if per_label else "")]
    if idle:
        line.append(f"idle {events(idle, k)} events")
    for path in args.also:
        other = grids(path)
        line.append(f"{path.split('/')[-1]} {100 * accuracy(other, k):.1f} % ({events(other, k)} idle events)")
    print("; ".join(line))
