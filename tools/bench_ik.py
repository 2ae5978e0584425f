"""IK benchmark: teleopd's solver, a plain tuned damped least squares and pink, same targets, same run.

    .venv/bin/python tools/bench_ik.py [--frames 3000] [--cold 300] [--robots default,ur5,panda,z1]
                                       [--solver-seeds 0,1,2] [--out table.md] [--update-benchmarks]

Warm paths (30 Hz, each solve warm-started from the solver's own previous solution; targets are the forward
kinematics of a joint-space path, so every target is reachable):
- neutral: every joint a sinusoid of amplitude <= 0.6 rad about the neutral posture, peak speed 0.8 rad/s;
- wide: every joint a sinusoid about the middle of its range spanning 87.5 % of the range, peak speed
  0.42-0.6 rad/s, so the path crosses singularities and comes close to the limits.
Cold: forward kinematics of uniform random configurations, solved without a warm start.
A frame succeeds within 1 mm (and 1 degree for 6D goals). jump = per-frame joint change / (velocity limit
x 1/30 s): above 1 the arm cannot make the move in one frame.

The main table runs one teleopd Solver (and one random stream) through all paths of an arm and goal type in turn,
so a change in how many random draws one path takes gives every later path other draws. --solver-seeds adds a
table of teleopd alone with a fresh Solver(seed=s) per path and seed: each path's figure then depends on that path
and seed only, and the spread over seeds shows how much of a difference between runs is the random draws.

Solvers, called in turn on every frame in an order that alternates frame by frame, so that load from other
processes falls on all of them alike:
- teleopd: `Solver.solve(p, q_prev, R, dt=1/30)`, cold `Solver.solve(p, None, R)`;
- DLS: damped least squares, damping tuned per robot and goal in this run (best success, then speed, over
  1e-5..1e-2 on a separate wide path), the same tolerance, iteration budget, orientation weight and LAPACK
  call as teleopd, joints clipped to their limits; cold from the neutral posture, one seed;
- pink: pin-pink's differential IK (daqp) iterated to the same tolerance and budget, the neutral posture as
  a low-weight task; cold from the neutral posture, one seed, 100 iterations.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv

from teleopd.config import IKConfig
from teleopd.ik import Robot, Solver
from teleopd.robots import example_robot

ROBOTS = ["default", "ur5", "panda", "z1"]
DT = 1 / 30
POS_TOL_M = 1e-3
ROT_TOL_RAD = math.radians(1.0)
WIDE_SPAN = 0.875  # fraction of each joint's range the wide path covers
WIDE_SPEED = 0.6  # rad/s, the fastest joint's peak speed on the wide path
DLS_DAMPING = (1e-5, 1e-4, 1e-3, 1e-2)


def load(name: str) -> Robot:
    """The shipped arm or an example-robot-data arm, loaded exactly as the daemon loads it."""
    if name == "default":
        return Robot.load(None, "tool0")
    return Robot.load(*example_robot(name))


def neutral_path(robot: Robot, frames: int, speed: float = 0.8, seed: int = 1) -> np.ndarray:
    """Sinusoids about the neutral posture, amplitude <= 0.6 rad, peak speed `speed` rad/s per joint."""
    a = np.minimum(0.6, 0.45 * (robot.upper - robot.lower))
    c = np.clip(robot.neutral, robot.lower + a + 0.02, robot.upper - a - 0.02)
    phase = np.random.default_rng(seed).uniform(0, 2 * np.pi, robot.nq)
    t = np.arange(frames)[:, None] * DT
    return c + a * np.sin(speed / a * t + phase)


def wide_path(robot: Robot, frames: int, span: float = WIDE_SPAN, speed: float = WIDE_SPEED, seed: int = 1):
    """Sinusoids about mid-range spanning `span` of each joint's range, peak speeds 0.7-1.0 x `speed` rad/s."""
    rng = np.random.default_rng(seed)
    mid, a = 0.5 * (robot.lower + robot.upper), 0.5 * span * (robot.upper - robot.lower)
    omega = rng.uniform(0.7, 1.0, robot.nq) * speed / a
    phase = rng.uniform(0, 2 * np.pi, robot.nq)
    t = np.arange(frames)[:, None] * DT
    return mid + a * np.sin(omega * t + phase)


class PlainDLS:
    """Textbook damped least squares: dq = J^T (J J^T + damping I)^-1 e, iterated, joints clipped."""

    def __init__(self, robot: Robot, cfg: IKConfig, damping: float):
        self.model, self.data, self.fid = robot.model, robot.model.createData(), robot.frame_id
        self.lower, self.upper, self.neutral = robot.lower, robot.upper, robot.neutral
        self.cfg, self.damping = cfg, damping
        self.w = np.array([1.0, 1.0, 1.0, *(3 * [cfg.orientation_weight])])[:, None]
        self.eye3, self.eye6 = np.eye(3), np.eye(6)

    def solve(self, p: np.ndarray, q: np.ndarray | None, r: np.ndarray | None) -> np.ndarray:
        model, data, fid, cfg = self.model, self.data, self.fid, self.cfg
        q = self.neutral if q is None else q
        tol_m2, tol_r2 = cfg.tolerance_m**2, cfg.tolerance_rad**2
        # (ndarray.dot rather than @, as in teleopd: about half the cost on arrays this small)
        for it in range(cfg.max_iterations + 1):
            J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
            placement = data.oMf[fid]
            e = p - placement.translation
            if r is None:
                if e.dot(e) <= tol_m2 or it == cfg.max_iterations:
                    break
                A, eye = J[:3], self.eye3
            else:
                e_rot = pin.log3(r.dot(placement.rotation.T))
                if (e.dot(e) <= tol_m2 and e_rot.dot(e_rot) <= tol_r2) or it == cfg.max_iterations:
                    break
                A, eye = J * self.w, self.eye6
                e = np.concatenate((e, cfg.orientation_weight * e_rot))
            _, x, _ = dposv(A.dot(A.T) + self.damping * eye, e)
            q = np.minimum(np.maximum(q + A.T.dot(x), self.lower), self.upper)
        return q


class PinkSolver:
    """pink's differential IK iterated to convergence, with the same budget and tolerance as teleopd."""

    def __init__(self, robot: Robot, cfg: IKConfig, max_iterations: int):
        import pink
        from pink.tasks import FrameTask, PostureTask

        self.pink, self.robot, self.cfg, self.max_iterations = pink, robot, cfg, max_iterations
        self.model, self.data = robot.model, robot.model.createData()
        self.frame = robot.model.frames[robot.frame_id].name
        self.pos_task = FrameTask(self.frame, position_cost=1.0, orientation_cost=0.0)
        self.pose_task = FrameTask(self.frame, position_cost=1.0, orientation_cost=cfg.orientation_weight)
        self.posture = PostureTask(cost=1e-3)
        self.posture.set_target(robot.neutral)

    def solve(self, p: np.ndarray, q0: np.ndarray | None, r: np.ndarray | None) -> np.ndarray:
        pink = self.pink
        config = pink.Configuration(self.model, self.data, (self.robot.neutral if q0 is None else q0).copy())
        task = self.pose_task if r is not None else self.pos_task
        task.set_target(pin.SE3(r if r is not None else np.eye(3), p))
        for it in range(self.max_iterations + 1):
            placement = config.get_transform_frame_to_world(self.frame)
            err_m = np.linalg.norm(placement.translation - p)
            err_rad = np.linalg.norm(pin.log3(r @ placement.rotation.T)) if r is not None else 0.0
            if (err_m <= self.cfg.tolerance_m and err_rad <= self.cfg.tolerance_rad) or it == self.max_iterations:
                break
            v = pink.solve_ik(config, [task, self.posture], 1.0, solver="daqp", safety_break=False)
            config.integrate_inplace(v, 1.0)
        return config.q.copy()


def errors(robot: Robot, q: np.ndarray, p: np.ndarray, r: np.ndarray | None) -> tuple[float, float]:
    pos, rot = robot.fk(q)
    return float(np.linalg.norm(pos - p)), (float(np.linalg.norm(pin.log3(r @ rot.T))) if r is not None else 0.0)


def run_warm(robot: Robot, solvers: dict, path: np.ndarray, six_d: bool) -> dict:
    """Every solver tracks `path`, interleaved frame by frame; per solver: times (us), ok %, jumps, and the
    frames it missed as (previous q, target position, target rotation)."""
    names = list(solvers)
    q = {n: path[0].copy() for n in names}
    wall = {n: [] for n in names}
    cpu = {n: [] for n in names}
    ok = dict.fromkeys(names, 0)
    jumps = {n: [] for n in names}
    missed = {n: [] for n in names}
    limit = robot.velocity * DT
    for k, q_ref in enumerate(path):
        p, r = robot.fk(q_ref)
        r = r if six_d else None
        for n in names if k % 2 == 0 else names[::-1]:
            c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
            q_new = solvers[n](p, q[n], r)
            wall[n].append(time.perf_counter_ns() - t0)
            cpu[n].append(time.thread_time_ns() - c0)
            err_m, err_rad = errors(robot, q_new, p, r)
            if err_m < POS_TOL_M and err_rad < ROT_TOL_RAD:
                ok[n] += 1
            else:
                missed[n].append((q[n], p, r))
            jumps[n].append(float(np.max(np.abs(q_new - q[n]) / limit)))
            q[n] = q_new
    return {
        n: {
            "wall": np.array(wall[n]) / 1e3,
            "cpu": np.array(cpu[n]) / 1e3,
            "ok": 100.0 * ok[n] / len(path),
            "jump": max(jumps[n]),
            "jumps": int(np.sum(np.array(jumps[n]) > 1.0 + 1e-9)),
            "missed": missed[n],
        }
        for n in names
    }


def run_cold(robot: Robot, solvers: dict, targets: list, six_d: bool) -> dict:
    """Every solver on every random target without a warm start, interleaved; per solver: times, ok %."""
    names = list(solvers)
    wall = {n: [] for n in names}
    ok = dict.fromkeys(names, 0)
    for k, (p, r) in enumerate(targets):
        r = r if six_d else None
        for n in names if k % 2 == 0 else names[::-1]:
            t0 = time.perf_counter_ns()
            q = solvers[n](p, None, r)
            wall[n].append(time.perf_counter_ns() - t0)
            err_m, err_rad = errors(robot, q, p, r)
            ok[n] += err_m < POS_TOL_M and err_rad < ROT_TOL_RAD
    return {n: {"wall": np.array(wall[n]) / 1e3, "ok": 100.0 * ok[n] / len(targets)} for n in names}


def solvable_within_a_frame(robot: Robot, missed: list) -> int:
    """How many missed frames have a solution within one frame's velocity reach of the previous posture, found
    by a patient search (100 iterations from the previous posture, then 20 random seeds in the reach box)."""
    deep = Solver(robot, IKConfig(max_iterations=100, posture_gain=0.0, branch_switch=False))
    deep._patience = 20
    reach = robot.velocity * DT
    rng = np.random.default_rng(3)
    count = 0
    for q_prev, p, r in missed:
        lower, upper = np.maximum(robot.lower, q_prev - reach), np.minimum(robot.upper, q_prev + reach)
        for seed in [q_prev, *rng.uniform(lower, upper, size=(20, robot.nq))]:
            q = deep.solve(p, seed.copy(), r, dt=None).q
            if np.all(q >= lower - 1e-12) and np.all(q <= upper + 1e-12):
                err_m, err_rad = errors(robot, q, p, r)
                if err_m < POS_TOL_M and err_rad < ROT_TOL_RAD:
                    count += 1
                    break
    return count


def seeded_row(robot: Robot, cfg: IKConfig, path: np.ndarray, six_d: bool, seeds: list[int], head: str) -> str:
    """teleopd alone on `path`, a fresh solver per seed: the table row of ok % per seed, mean, misses, switches."""
    ok, missed, switches = [], 0, 0
    for seed in seeds:
        solver = Solver(robot, cfg, seed=seed)
        res = run_warm(robot, {"teleopd": lambda p, q, r, s=solver: s.solve(p, q, r, dt=DT).q}, path, six_d)
        ok.append(res["teleopd"]["ok"])
        missed += len(res["teleopd"]["missed"])
        switches += solver.switches
    per_seed = " / ".join(f"{x:.2f}" for x in ok)
    return f"{head}| {per_seed} | {np.mean(ok):.2f} | {missed} | {switches} |"


def tune_dls(robot: Robot, cfg: IKConfig, six_d: bool, frames: int = 300) -> float:
    """The damping of the plain DLS with the best success on a separate wide path, then the fastest."""
    path = wide_path(robot, frames, seed=2)
    scores = []
    for damping in DLS_DAMPING:
        dls = PlainDLS(robot, cfg, damping)
        res = run_warm(robot, {"dls": dls.solve}, path, six_d)["dls"]
        scores.append((-res["ok"], float(np.median(res["cpu"])), damping))
    return min(scores)[2]


def machine() -> list[str]:
    lines = subprocess.run("lscpu | head -20", shell=True, capture_output=True, text=True).stdout.splitlines()
    wanted = ("Architecture", "CPU(s)", "Model name", "Thread(s) per core")
    keep = [ln for ln in lines if ln.split(":")[0].strip() in wanted]
    import pink
    import scipy

    keep.append(
        f"Python {platform.python_version()}, pinocchio {pin.__version__}, numpy {np.__version__}, "
        f"scipy {scipy.__version__}, pin-pink {getattr(pink, '__version__', '?')}, load average "
        f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} at start"
    )
    return keep


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", default=",".join(ROBOTS))
    ap.add_argument("--frames", type=int, default=3000, help="warm path length (30 Hz frames)")
    ap.add_argument("--cold", type=int, default=300, help="random cold-start goals per robot and goal type")
    ap.add_argument("--no-pink", action="store_true", help="leave pink out (faster)")
    ap.add_argument("--wide-seeds", default="1", help="seeds of the wide paths (comma-separated; 1 is 'wide')")
    ap.add_argument("--solver-seeds", default="", help="also run teleopd alone, a fresh solver per path and seed")
    ap.add_argument("--out", help="also write the markdown table here")
    ap.add_argument("--update-benchmarks", action="store_true", help="rewrite the block in docs/BENCHMARKS.md '## IK'")
    args = ap.parse_args(argv)

    cfg = IKConfig()
    head = machine()
    rows, misses, seeded = [], [], []
    solver_seeds = [int(x) for x in args.solver_seeds.split(",") if x]
    for name in args.robots.split(","):
        robot = load(name)
        rng = np.random.default_rng(7)
        targets = [robot.fk(q) for q in rng.uniform(robot.lower, robot.upper, size=(args.cold, robot.nq))]
        paths = {"neutral": neutral_path(robot, args.frames)}
        for seed in map(int, args.wide_seeds.split(",")):
            paths["wide" if seed == 1 else f"wide s{seed}"] = wide_path(robot, args.frames, seed=seed)
        wide = np.concatenate([path for path_name, path in paths.items() if path_name != "neutral"])
        span = (wide.max(0) - wide.min(0)) / (robot.upper - robot.lower)
        for six_d in (False, True):
            goal = "6D" if six_d else "position"
            damping = tune_dls(robot, cfg, six_d)
            ours = Solver(robot, cfg)
            dls = PlainDLS(robot, cfg, damping)
            warm = {"teleopd": lambda p, q, r, s=ours: s.solve(p, q, r, dt=DT).q, f"DLS ({damping:g})": dls.solve}
            cold = {"teleopd": lambda p, q, r, s=ours: s.solve(p, None, r).q, f"DLS ({damping:g})": dls.solve}
            if not args.no_pink:
                pink_warm = PinkSolver(robot, cfg, cfg.max_iterations)
                pink_cold = PinkSolver(robot, cfg, 100)
                warm["pink"], cold["pink"] = pink_warm.solve, pink_cold.solve
            cold_res = run_cold(robot, cold, targets, six_d)
            for path_name, path in paths.items():
                switches = ours.switches
                res = run_warm(robot, warm, path, six_d)
                missed = res["teleopd"]["missed"]
                misses.append(
                    f"| {name} | {goal} | {path_name} | {len(missed)} | {solvable_within_a_frame(robot, missed)} "
                    f"| {ours.switches - switches} |"
                )
                print(misses[-1], flush=True)
                if solver_seeds:
                    head_cells = f"| {name} | {goal} | {path_name} "
                    seeded.append(seeded_row(robot, cfg, path, six_d, solver_seeds, head_cells))
                    print(seeded[-1], flush=True)
                base = float(np.median(res[f"DLS ({damping:g})"]["cpu"]))
                for label, w in res.items():
                    c = cold_res[label]
                    rows.append(
                        f"| {name} | {goal} | {path_name} | {label} | {w['ok']:.2f} | {w['jump']:.2f} | {w['jumps']} "
                        f"| {np.median(w['cpu']):.0f} | {np.percentile(w['cpu'], 99):.0f} | {np.median(w['wall']):.0f} "
                        f"| {np.percentile(w['wall'], 99):.0f} | {np.median(w['cpu']) / base:.2f} "
                        f"| {c['ok']:.1f} | {np.median(c['wall']):.0f} | {np.percentile(c['wall'], 99):.0f} |"
                    )
                    print(rows[-1], flush=True)
        print(
            f"[{name}] wide path spans {100 * span.min():.1f}-{100 * span.max():.1f} % of the joint ranges", flush=True
        )
    command = "`.venv/bin/python tools/bench_ik.py " + " ".join(argv if argv is not None else sys.argv[1:]) + "`"
    table = [
        f"Command: {command.replace(' `', '`')}",
        "",
        "Machine:",
        "",
        *[f"    {ln}" for ln in head],
        f"    load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} at the end "
        f"({os.cpu_count()} cores, shared with other jobs)",
        "",
        f"Warm: {args.frames} frames at 30 Hz per path; cold: {args.cold} random reachable goals. ok = within 1 mm "
        "(and 1 degree for 6D). jump = largest per-frame joint change / (velocity limit x 1/30 s); jumps > 1 = "
        "frames over the velocity limit. Times in microseconds per solve: CPU time of the solving thread "
        "(thread_time) and wall clock (perf_counter). ratio = warm median CPU / the plain DLS's in the same run "
        "(DLS damping in brackets). Solvers interleaved frame by frame, alternating order.",
        "",
        "| robot | goal | path | solver | warm ok % | max jump | jumps > 1 | warm median cpu | warm p99 cpu "
        "| warm median wall | warm p99 wall | ratio to DLS | cold ok % | cold median | cold p99 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        "teleopd's missed warm frames: how many had a solution within one frame's velocity reach of the posture "
        "it came from (a patient search: 100 iterations, then 20 random seeds in that box; the rest needed the "
        "arm to reconfigure first), and how often tracking moved over to another solution (`branch_switch`).",
        "",
        "| robot | goal | path | missed frames | solvable within a frame | branch switches |",
        "|---|---|---|---|---|---|",
        *misses,
    ]
    if solver_seeds:
        table += [
            "",
            f"teleopd alone, a fresh `Solver(robot, cfg, seed=s)` per path and seed (s = {args.solver_seeds}): "
            "warm ok % per seed, their mean, and missed frames and branch switches summed over the seeds.",
            "",
            "| robot | goal | path | warm ok % per seed | mean ok % | missed frames | branch switches |",
            "|---|---|---|---|---|---|---|",
            *seeded,
        ]
    text = "\n".join(table) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    if args.update_benchmarks:
        update_section(Path(__file__).resolve().parents[1] / "docs" / "BENCHMARKS.md", text)
    return 0


def update_section(path: Path, results: str) -> None:
    """Replace the measured block of the '## IK' section (between its markers), keeping other sections."""
    doc = path.read_text() if path.exists() else "# Benchmarks\n"
    begin, end = "<!-- bench_ik:begin -->", "<!-- bench_ik:end -->"
    block = f"{begin}\n{results}{end}"
    if begin in doc and end in doc:
        doc = re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda _: block, doc, flags=re.S)
    elif "## IK" in doc:
        doc = doc.replace("## IK\n", f"## IK\n\n{block}\n", 1)
    else:
        doc = doc.rstrip("\n") + f"\n\n## IK\n\n{block}\n"
    path.write_text(doc)


if __name__ == "__main__":
    raise SystemExit(main())
