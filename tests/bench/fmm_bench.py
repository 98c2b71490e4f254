"""Runs `marcha solve` and scikit-fmm on the same grids and prints a table of medians.

The grids: speed 1 and a smooth field with the source at the centre; a 2-D maze (walls
with alternating doors, source in a corner); and the maps users make: the learned W of the
shipped tasks `fig10.toml` and `box3d.toml` at fine cells (2000 x 2000 and 200^3), made
by our own learner (`marcha learn`, `method = "paper"`: an isotropic map, which scikit-fmm
can solve; the default `flow` learner's metric is anisotropic), solved from the task's goal,
as the planner's second wave is. Blocked cells (W = 0) are masked for scikit-fmm.

Called by fmm-vs-scikit-fmm.sh (which builds the binary and the virtual environment).
Our time is the `solve_ms` line `marcha solve` prints (the solve alone, input checks
included); scikit-fmm's is `skfmm.travel_time` timed around the call. Our peak memory is
the peak resident set of the whole `marcha solve` process (reading, solving, writing),
divided by the number of cells; "net beyond input" first subtracts the process's fixed
footprint (the peak of a 1x1 solve) and then the 8 bytes a cell the speed map takes.
CPU times (our whole process's user + system time, reading and writing included, against
the CPU time of scikit-fmm's call) are printed too: on a machine shared with other work,
wall times of both grow with the load, CPU times much less.

The peak is measured through a small launcher process: Linux carries the peak resident
set of a forked process across exec, so a child forked straight from this (large) Python
process would report Python's own memory.
"""

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np


def smooth_field(n):
    x = np.linspace(0.0, 1.0, n)
    y = np.linspace(0.0, 1.0, n)
    xx, yy = np.meshgrid(x, y)  # rows are y, columns are x
    return 0.1 + 0.9 * np.abs(np.sin(7 * np.pi * xx) * np.sin(5 * np.pi * yy) + 0.3)


def maze(n, corridor=100, wall=4):
    """Walls across the grid every `corridor` cells, each with a door of one corridor's
    width at alternating ends: the wave winds through every corridor."""
    speed = np.ones((n, n))
    for k, row in enumerate(range(corridor, n - wall, corridor)):
        speed[row:row + wall, :] = 0.0
        if k % 2 == 0:
            speed[row:row + wall, n - corridor:] = 1.0
        else:
            speed[row:row + wall, :corridor] = 1.0
    return speed


def learned(marcha, name, cell, tmp):
    """The learned W (`method = "paper"`) of the shipped task `name` at `cell`, made by
    `marcha learn`, and the goal cell (where its D is 0)."""
    tasks = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "config", "tasks")
    tasks = os.path.abspath(tasks)
    with open(os.path.join(tasks, name)) as f:
        text = f.read()
    text = re.sub(r"(?m)^cell = .*$", f"cell = {cell}", text)
    text = text.replace('"demos/', f'"{tasks}/demos/')
    text = re.sub(r'(?m)^method = .*\n', "", text)
    text = text.replace("[learning]\n", '[learning]\nmethod = "paper"\n')
    task = os.path.join(tmp, name)
    with open(task, "w") as f:
        f.write(text)
    out = os.path.join(tmp, "learned-" + name)
    subprocess.run(
        [marcha, "learn", task, "--allow-outside-task", "--out", out],
        check=True, capture_output=True,
    )
    w = np.load(os.path.join(out, "W.npy"))
    d = np.load(os.path.join(out, "D.npy"))
    goal = tuple(int(i) for i in np.unravel_index(np.argmin(d), d.shape))
    return w, goal


def grids(quick, marcha, tmp, only=""):
    """(name, speed, source cell, cell size) of every benchmark grid whose name contains
    `only` (the others are not even made: a learned map costs a `marcha learn`)."""
    cases = [
        ("500x500 speed 1", lambda: (np.ones((500, 500)), (250, 250), 1.0)),
        ("500x500 smooth", lambda: (smooth_field(500), (250, 250), 1.0)),
    ]
    if not quick:
        cases += [
            ("2000x2000 speed 1", lambda: (np.ones((2000, 2000)), (1000, 1000), 1.0)),
            ("2000x2000 smooth", lambda: (smooth_field(2000), (1000, 1000), 1.0)),
            ("2000x2000 maze", lambda: (maze(2000), (10, 10), 1.0)),
            ("2000^2 learned fig10",
             lambda: (*learned(marcha, "fig10.toml", 0.00025, tmp), 0.00025)),
            ("200^3 speed 1", lambda: (np.ones((200, 200, 200)), (100, 100, 100), 1.0)),
            ("200^3 learned box3d",
             lambda: (*learned(marcha, "box3d.toml", 0.002, tmp), 0.002)),
        ]
    for name, make in cases:
        if only in name:
            yield (name, *make())


# Forks, execs argv[1:], waits, and reports the child's peak resident set on stderr.
LAUNCHER = """
import os, sys
pid = os.fork()
if pid == 0:
    os.execv(sys.argv[1], sys.argv[1:])
_, status, usage = os.wait4(pid, 0)
sys.stderr.write("\\nmaxrss_kb %d\\n" % usage.ru_maxrss)
sys.stderr.write("cpu_ms %.3f\\n" % ((usage.ru_utime + usage.ru_stime) * 1e3))
sys.exit(os.waitstatus_to_exitcode(status))
"""


def run_ours(marcha, speed_path, out_path, centre, order, solver, cell=1.0):
    """One `marcha solve`; returns (solve_ms, peak RSS in bytes, CPU ms of the whole
    process: reading, solving and writing)."""
    # `blocks@1`: the block solver on one thread (`marcha --threads 1`); plain names run on
    # every core, as a user gets them.
    solver, _, threads = solver.partition("@")
    cmd = [marcha] + (["--threads", threads] if threads else []) + [
        "solve", "--speed", speed_path, "--source", ",".join(map(str, centre)),
        "--order", str(order), "--solver", solver, "--cell", repr(cell), "--out", out_path,
    ]
    proc = subprocess.run(
        [sys.executable, "-S", "-c", LAUNCHER, *cmd], capture_output=True, text=True
    )
    if proc.returncode != 0:
        sys.exit(f"marcha solve failed: {' '.join(cmd)}\n{proc.stderr}")
    ms = next(float(l.split()[1]) for l in proc.stdout.splitlines() if l.startswith("solve_ms "))
    kb = next(int(l.split()[1]) for l in proc.stderr.splitlines() if l.startswith("maxrss_kb "))
    cpu = next(float(l.split()[1]) for l in proc.stderr.splitlines() if l.startswith("cpu_ms "))
    return ms, kb * 1024, cpu


def run_skfmm(speed, centre, order, cell=1.0):
    import skfmm

    phi = np.ones_like(speed)
    phi[centre] = 0.0  # the zero contour is the source cell: a point source at time 0
    blocked = speed == 0.0
    if blocked.any():
        # scikit-fmm takes impassable cells as a mask (a zero speed is not allowed).
        phi = np.ma.MaskedArray(phi, blocked)
        speed = np.where(blocked, 1.0, speed)
    start, cpu0 = time.perf_counter(), time.process_time()
    t = skfmm.travel_time(phi, speed, dx=cell, order=order)
    cpu = (time.process_time() - cpu0) * 1e3
    if np.ma.isMaskedArray(t):
        t = t.filled(np.inf)
    return (time.perf_counter() - start) * 1e3, np.asarray(t), cpu


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--marcha", required=True)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-skfmm", action="store_true")
    ap.add_argument("--only", default="", help="only the grids whose name contains this")
    args = ap.parse_args()

    # Every solver `marcha solve --solver` knows, per order (untidy runs exact Fast Marching
    # at second order, so it is not timed twice).
    # The block solver shares its work over every core; `blocks@1` is it on one thread,
    # scikit-fmm's own footing.
    configs = [(1, "fmm"), (1, "untidy"), (1, "sweep"), (1, "blocks"), (1, "blocks@1"),
               (2, "fmm"), (2, "sweep")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tiny = os.path.join(tmp, "tiny.npy")
        np.save(tiny, np.ones((1, 1)))
        _, base_rss, _ = run_ours(args.marcha, tiny, os.path.join(tmp, "tiny-t.npy"), (0, 0), 1, "fmm")
        for name, speed, centre, cell in grids(args.quick, args.marcha, tmp, args.only):
            speed = np.ascontiguousarray(speed, dtype=np.float64)
            speed_path = os.path.join(tmp, "speed.npy")
            np.save(speed_path, speed)
            # Runs go in rounds, each round running every configuration once, so that a
            # change in the machine's load falls on all of them alike and the ratios between
            # them (ours against scikit-fmm, second order against first) stay fair.
            sk_runs = {order: ([], [], None) for order in (1, 2)} if not args.no_skfmm else {}
            our_runs = {cfg: ([], [], []) for cfg in configs}
            out_paths = {cfg: os.path.join(tmp, f"t-{cfg[0]}-{cfg[1].replace('@', '-')}.npy") for cfg in configs}
            for r in range(args.runs):
                for order in list(sk_runs):
                    ms, t_sk, cpu = run_skfmm(speed, centre, order, cell)
                    times, cpus, _ = sk_runs[order]
                    times.append(ms)
                    cpus.append(cpu)
                    sk_runs[order] = (times, cpus, t_sk)
                for cfg in configs:
                    order, solver = cfg
                    ms, peak, cpu = run_ours(
                        args.marcha, speed_path, out_paths[cfg], centre, order, solver, cell
                    )
                    times, rss, cpus = our_runs[cfg]
                    times.append(ms)
                    rss.append(peak)
                    cpus.append(cpu)
                print(f"  round {r + 1}/{args.runs} done: {name}", file=sys.stderr, flush=True)
            sk = {
                order: (statistics.median(times), t_sk, statistics.median(cpus))
                for order, (times, cpus, t_sk) in sk_runs.items()
            }
            for cfg in configs:
                order, solver = cfg
                times, rss, cpus = our_runs[cfg]
                ours = statistics.median(times)
                t_ours = np.load(out_paths[cfg])
                cells = speed.size
                row = {
                    "grid": name,
                    "order": order,
                    "solver": solver,
                    "ours": ours,
                    "cpu": statistics.median(cpus),
                    "bpc": max(rss) / cells,
                    "beyond": (max(rss) - base_rss) / cells - 8.0,
                }
                if order in sk:
                    sk_ms, t_sk, sk_cpu = sk[order]
                    row["skfmm"] = sk_ms
                    row["ratio"] = sk_ms / ours
                    row["skfmm_cpu"] = sk_cpu
                    both = np.isfinite(t_ours) & np.isfinite(t_sk)
                    row["diff"] = float(np.max(np.abs(t_ours[both] - t_sk[both])))
                rows.append(row)

    print(f"\nmedians of {args.runs} runs; ratio = scikit-fmm / ours (higher is better for us)")
    print(f"process footprint of a 1x1 solve: {base_rss / 2**20:.1f} MiB")
    print("max dT = largest |T ours - T scikit-fmm| (time units)\n")
    head = (
        f"| {'grid':<18} | order | {'solver':<8} | {'ours ms':>8} | {'scikit-fmm ms':>13} "
        f"| {'ratio':>6} | {'peak B/cell':>11} | {'net beyond input':>16} | {'max dT':>8} |"
    )
    print(head)
    print("|" + "|".join("-" * (len(c)) for c in head.split("|")[1:-1]) + "|")
    for r in rows:
        sk = f"{r['skfmm']:13.1f}" if "skfmm" in r else f"{'-':>13}"
        ratio = f"{r['ratio']:6.2f}" if "ratio" in r else f"{'-':>6}"
        diff = f"{r['diff']:8.3f}" if "diff" in r else f"{'-':>8}"
        print(
            f"| {r['grid']:<18} | {r['order']:>5} | {r['solver']:<8} | {r['ours']:8.1f} | {sk} "
            f"| {ratio} | {r['bpc']:11.2f} | {r['beyond']:16.2f} | {diff} |"
        )

    # The fastest solver per grid and order, and how second order compares with the fastest
    # first order on the same grid (the goal: at most 1.3x).
    print("\nfastest solver per grid and order (wall: solve alone; CPU: our whole process,")
    print("reading and writing included, against scikit-fmm's call: fair on a loaded machine)")
    head = (
        f"| {'grid':<18} | order | {'best':<8} | {'ours ms':>8} | {'scikit-fmm ms':>13} "
        f"| {'ratio':>6} | {'vs best order 1':>15} | {'ours CPU ms':>11} "
        f"| {'scikit CPU ms':>13} | {'CPU ratio':>9} |"
    )
    print(head)
    print("|" + "|".join("-" * (len(c)) for c in head.split("|")[1:-1]) + "|")
    best = {}
    for r in rows:
        k = (r["grid"], r["order"])
        if k not in best or r["ours"] < best[k]["ours"]:
            best[k] = r
    for (grid, order), r in best.items():
        sk = f"{r['skfmm']:13.1f}" if "skfmm" in r else f"{'-':>13}"
        ratio = f"{r['ratio']:6.2f}" if "ratio" in r else f"{'-':>6}"
        first = best.get((grid, 1))
        rel = f"{r['ours'] / first['ours']:14.2f}x" if first else f"{'-':>15}"
        skc = f"{r['skfmm_cpu']:13.1f}" if "skfmm_cpu" in r else f"{'-':>13}"
        cr = f"{r['skfmm_cpu'] / r['cpu']:9.2f}" if "skfmm_cpu" in r else f"{'-':>9}"
        print(
            f"| {grid:<18} | {order:>5} | {r['solver']:<8} | {r['ours']:8.1f} | {sk} "
            f"| {ratio} | {rel} | {r['cpu']:11.1f} | {skc} | {cr} |"
        )


if __name__ == "__main__":
    main()
