"""IK benchmark: teleopd's solver and pink side by side, same targets, same run.

    .venv/bin/python tools/bench_ik.py [--frames 3000] [--cold 500] [--out table.md] [--update-benchmarks]

Warm: a 30 Hz joint-space path (every joint a sinusoid at up to --speed rad/s, about the neutral
posture); targets are its forward kinematics, each solve warm-started from the previous solution.
Cold: forward kinematics of uniform random configurations, each solved from the neutral posture.
A frame succeeds within 1 mm (and 1 degree for 6D goals). "max jump" is the largest per-frame joint
change divided by that joint's velocity limit times the frame period (> 1: a jump the arm cannot make).
pink runs its differential-IK step (daqp QP, full steps) until the same tolerance or the same iteration
budget, with the same neutral posture as a low-weight posture task; it has one seed, no restarts.
"pink, no posture task" runs the frame task alone on the warm paths, as a plain differential-IK loop would.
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from teleopd.config import IKConfig  # noqa: E402
from teleopd.ik import Robot, Solver  # noqa: E402
from teleopd.robots import example_robot  # noqa: E402

ROBOTS = ["default", "ur5", "panda", "z1"]
DT = 1 / 30
POS_TOL_M = 1e-3
ROT_TOL_RAD = math.radians(1.0)


def load(name: str) -> Robot:
    """The shipped arm or an example-robot-data arm, loaded exactly as the daemon loads it."""
    if name == "default":
        return Robot.load(None, "tool0")
    return Robot.load(*example_robot(name))


def joint_path(robot: Robot, frames: int, speed: float, seed: int = 1) -> np.ndarray:
    """Sinusoids about the neutral posture, amplitude <= 0.6 rad, peak speed `speed` rad/s per joint."""
    a = np.minimum(0.6, 0.45 * (robot.upper - robot.lower))
    c = np.clip(robot.neutral, robot.lower + a + 0.02, robot.upper - a - 0.02)
    phase = np.random.default_rng(seed).uniform(0, 2 * np.pi, robot.nq)
    t = np.arange(frames)[:, None] * DT
    return c + a * np.sin(speed / a * t + phase)


class PinkSolver:
    """pink's differential IK iterated to convergence, with the same budget and tolerance as teleopd."""

    def __init__(self, robot: Robot, cfg: IKConfig, max_iterations: int, posture: bool = True):
        import pink
        from pink.tasks import FrameTask, PostureTask

        self.pink, self.robot, self.cfg, self.max_iterations = pink, robot, cfg, max_iterations
        self.model = robot.model
        self.data = robot.model.createData()
        self.frame = robot.model.frames[robot.frame_id].name
        self.pos_task = FrameTask(self.frame, position_cost=1.0, orientation_cost=0.0)
        self.pose_task = FrameTask(self.frame, position_cost=1.0, orientation_cost=cfg.orientation_weight)
        self.posture = PostureTask(cost=1e-3)
        self.posture.set_target(robot.neutral)
        self.tasks_extra = [self.posture] if posture else []

    def solve(self, p: np.ndarray, q0: np.ndarray | None, r: np.ndarray | None):
        pink = self.pink
        q = (self.robot.neutral if q0 is None else q0).copy()
        config = pink.Configuration(self.model, self.data, q)
        task = self.pose_task if r is not None else self.pos_task
        task.set_target(pin.SE3(r if r is not None else np.eye(3), p))
        it = 0
        for it in range(self.max_iterations + 1):
            placement = config.get_transform_frame_to_world(self.frame)
            err_m = np.linalg.norm(placement.translation - p)
            err_rad = np.linalg.norm(pin.log3(r @ placement.rotation.T)) if r is not None else 0.0
            if (err_m <= self.cfg.tolerance_m and err_rad <= self.cfg.tolerance_rad) or it == self.max_iterations:
                break
            v = pink.solve_ik(config, [task, *self.tasks_extra], 1.0, solver="daqp", safety_break=False)
            config.integrate_inplace(v, 1.0)
        return config.q.copy(), it


def errors(robot: Robot, q: np.ndarray, p: np.ndarray, r: np.ndarray | None) -> tuple[float, float]:
    pos, rot = robot.fk(q)
    return float(np.linalg.norm(pos - p)), (float(np.linalg.norm(pin.log3(r @ rot.T))) if r is not None else 0.0)


def run_warm(robot, solve, path, six_d, repeats):
    q = path[0].copy()
    times, cpu, best, ok, jump = [], [], [], 0, 0.0
    limit = robot.velocity * DT
    for q_ref in path:
        p, r = robot.fk(q_ref)
        r = r if six_d else None
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        q_new = solve(p, q, r)
        times.append(time.perf_counter_ns() - t0)
        cpu.append(time.thread_time_ns() - c0)
        fastest = times[-1]
        for _ in range(repeats - 1):  # the same solve again (both solvers are deterministic)
            t0 = time.perf_counter_ns()
            solve(p, q, r)
            fastest = min(fastest, time.perf_counter_ns() - t0)
        best.append(fastest)
        err_m, err_rad = errors(robot, q_new, p, r)
        ok += err_m < POS_TOL_M and err_rad < ROT_TOL_RAD
        jump = max(jump, float(np.max(np.abs(q_new - q) / limit)))
        q = q_new
    at_limit = float(np.mean(np.minimum(q - robot.lower, robot.upper - q) < 1e-3))
    return np.array(times) / 1e3, np.array(cpu) / 1e3, np.array(best) / 1e3, 100.0 * ok / len(path), jump, at_limit


def run_cold(robot, solve, targets, six_d, repeats):
    times, cpu, best, ok = [], [], [], 0
    for p, r in targets:
        r = r if six_d else None
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        q = solve(p, None, r)
        times.append(time.perf_counter_ns() - t0)
        cpu.append(time.thread_time_ns() - c0)
        fastest = times[-1]
        for _ in range(repeats - 1):  # timing only; success is the first solve's
            t0 = time.perf_counter_ns()
            solve(p, None, r)
            fastest = min(fastest, time.perf_counter_ns() - t0)
        best.append(fastest)
        err_m, err_rad = errors(robot, q, p, r)
        ok += err_m < POS_TOL_M and err_rad < ROT_TOL_RAD
    return np.array(times) / 1e3, np.array(cpu) / 1e3, np.array(best) / 1e3, 100.0 * ok / len(targets)


def machine() -> list[str]:
    lines = subprocess.run("lscpu | head -20", shell=True, capture_output=True, text=True).stdout.splitlines()
    wanted = ("Architecture", "CPU(s)", "Model name", "Thread(s) per core")
    keep = [ln for ln in lines if ln.split(":")[0].strip() in wanted]
    import numpy
    import pink
    import scipy

    keep.append(
        f"Python {platform.python_version()}, pinocchio {pin.__version__}, numpy {numpy.__version__}, "
        f"scipy {scipy.__version__}, pin-pink {getattr(pink, '__version__', '?')}, load average "
        f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} at start"
    )
    return keep


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", default=",".join(ROBOTS))
    ap.add_argument("--frames", type=int, default=3000, help="warm path length (30 Hz frames)")
    ap.add_argument("--cold", type=int, default=500, help="random cold-start goals per robot and goal type")
    ap.add_argument("--speed", type=float, default=0.8, help="peak joint speed of the warm path, rad/s")
    ap.add_argument("--pink-cold-iterations", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5, help="N of the min-of-N warm timing")
    ap.add_argument("--out", help="also write the markdown table here")
    ap.add_argument("--update-benchmarks", action="store_true", help="rewrite the block in docs/BENCHMARKS.md '## IK'")
    args = ap.parse_args(argv)

    cfg = IKConfig()
    head = machine()
    rows = []
    for name in args.robots.split(","):
        robot = load(name)
        ours = Solver(robot, cfg)
        theirs_warm = PinkSolver(robot, cfg, cfg.max_iterations)
        theirs_cold = PinkSolver(robot, cfg, args.pink_cold_iterations)
        bare_warm = PinkSolver(robot, cfg, cfg.max_iterations, posture=False)
        path = joint_path(robot, args.frames, args.speed)
        rng = np.random.default_rng(7)
        targets = [robot.fk(q) for q in rng.uniform(robot.lower, robot.upper, size=(args.cold, robot.nq))]
        for six_d in (False, True):
            goal = "6D" if six_d else "position"
            solvers = {
                "teleopd": (lambda p, q, r: ours.solve(p, q, r).q, lambda p, q, r: ours.solve(p, q, r).q),
                "pink": (lambda p, q, r: theirs_warm.solve(p, q, r)[0], lambda p, q, r: theirs_cold.solve(p, q, r)[0]),
                "pink, no posture task": (lambda p, q, r: bare_warm.solve(p, q, r)[0], None),
            }
            result = {}
            for label, (warm, cold) in solvers.items():
                wt, wc, wb, wok, jump, at_limit = run_warm(robot, warm, path, six_d, args.repeats)
                ct, cc, cb, cok = run_cold(robot, cold, targets, six_d, 3) if cold else (None,) * 4
                result[label] = (wt, wc, wb, wok, jump, at_limit, ct, cc, cb, cok)
            for label, (wt, wc, wb, wok, jump, at_limit, ct, cc, cb, cok) in result.items():
                med, p99 = np.median, lambda x: np.percentile(x, 99)
                cold_cells = (
                    "| - | - | - | - | -"
                    if ct is None
                    else f"| {cok:.1f} | {med(ct):.0f} | {p99(ct):.0f} | {p99(cc):.0f} | {p99(cb):.0f}"
                )
                ratio_cell = "1.0" if label == "teleopd" else f"{np.median(wt) / np.median(result['teleopd'][0]):.1f}"
                rows.append(
                    f"| {name} | {goal} | {label} | {wok:.2f} | {med(wt):.0f} | {p99(wt):.0f} | {med(wc):.0f} "
                    f"| {p99(wc):.0f} | {med(wb):.0f} | {p99(wb):.0f} | {jump:.2f} | {100 * at_limit:.0f} {cold_cells} "
                    f"| {ratio_cell} |"
                )
                print(rows[-1], flush=True)
    command = "`.venv/bin/python tools/bench_ik.py " + " ".join(argv if argv is not None else sys.argv[1:]) + "`"
    table = [
        f"Command: {command.replace(' `', '`')}",
        "",
        "Machine:",
        "",
        *[f"    {ln}" for ln in head],
        f"    load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} at the end (2 cores shared by the team)",
        "",
        f"N = {args.repeats}. Warm: {args.frames} frames at 30 Hz, joints up to {args.speed} rad/s; "
        f"cold: {args.cold} random reachable "
        "goals from the neutral posture. Success = within 1 mm (and 1 degree for 6D). Times in microseconds per "
        "solve: wall clock (perf_counter), and CPU time of the solving thread (thread_time, which leaves out "
        "the time other processes held the core), and min-of-N: each warm solve repeated N times from the same "
        "start, fastest kept, which removes most interference by other processes but keeps the solver's own "
        "slow frames (more iterations, joint limits); cold solves likewise, 3 times. max jump = largest per-frame joint change / "
        "(velocity limit x 1/30 s). at limit = % of joints "
        "within 1 mrad of a limit at the end of the warm path. ratio = warm median / teleopd's warm median. "
        "'pink, no posture task' is pink with the frame task alone (warm only), as peers usually run it.",
        "",
        "| robot | goal | solver | warm ok % | warm median | warm p99 | warm median cpu | warm p99 cpu "
        "| warm median min-of-N | warm p99 min-of-N | max jump "
        "| at limit % | cold ok % | cold median | cold p99 | cold p99 cpu | cold p99 min-of-3 | ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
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
