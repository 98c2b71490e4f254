"""Runs `marcha solve` and scikit-fmm on the same grids and prints a table of medians.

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


def grids(quick):
    yield "500x500 speed 1", np.ones((500, 500))
    yield "500x500 smooth", smooth_field(500)
    if quick:
        return
    yield "2000x2000 speed 1", np.ones((2000, 2000))
    yield "2000x2000 smooth", smooth_field(2000)
    yield "200^3 speed 1", np.ones((200, 200, 200))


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


def run_ours(marcha, speed_path, out_path, centre, order, solver):
    """One `marcha solve`; returns (solve_ms, peak RSS in bytes, CPU ms of the whole
    process: reading, solving and writing)."""
    cmd = [
        marcha, "solve", "--speed", speed_path, "--source", ",".join(map(str, centre)),
        "--order", str(order), "--solver", solver, "--out", out_path,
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


def run_skfmm(speed, centre, order):
    import skfmm

    phi = np.ones_like(speed)
    phi[centre] = 0.0  # the zero contour is the centre cell: a point source at time 0
    start, cpu0 = time.perf_counter(), time.process_time()
    t = skfmm.travel_time(phi, speed, dx=1.0, order=order)
    cpu = (time.process_time() - cpu0) * 1e3
    return (time.perf_counter() - start) * 1e3, np.asarray(t), cpu


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--marcha", required=True)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-skfmm", action="store_true")
    args = ap.parse_args()

    # Every solver `marcha solve --solver` knows, per order (untidy runs exact Fast Marching
    # at second order, so it is not timed twice).
    configs = [(1, "fmm"), (1, "untidy"), (1, "sweep"), (2, "fmm"), (2, "sweep")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tiny = os.path.join(tmp, "tiny.npy")
        np.save(tiny, np.ones((1, 1)))
        _, base_rss, _ = run_ours(args.marcha, tiny, os.path.join(tmp, "tiny-t.npy"), (0, 0), 1, "fmm")
        for name, speed in grids(args.quick):
            speed = np.ascontiguousarray(speed, dtype=np.float64)
            centre = tuple(n // 2 for n in speed.shape)
            speed_path = os.path.join(tmp, "speed.npy")
            np.save(speed_path, speed)
            # Runs go in rounds, each round running every configuration once, so that a
            # change in the machine's load falls on all of them alike and the ratios between
            # them (ours against scikit-fmm, second order against first) stay fair.
            sk_runs = {order: ([], [], None) for order in (1, 2)} if not args.no_skfmm else {}
            our_runs = {cfg: ([], [], []) for cfg in configs}
            out_paths = {cfg: os.path.join(tmp, f"t-{cfg[0]}-{cfg[1]}.npy") for cfg in configs}
            for r in range(args.runs):
                for order in list(sk_runs):
                    ms, t_sk, cpu = run_skfmm(speed, centre, order)
                    times, cpus, _ = sk_runs[order]
                    times.append(ms)
                    cpus.append(cpu)
                    sk_runs[order] = (times, cpus, t_sk)
                for cfg in configs:
                    order, solver = cfg
                    ms, peak, cpu = run_ours(args.marcha, speed_path, out_paths[cfg], centre, order, solver)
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
                    row["diff"] = float(np.max(np.abs(t_ours - t_sk)))
                rows.append(row)

    print(f"\nmedians of {args.runs} runs; ratio = scikit-fmm / ours (higher is better for us)")
    print(f"process footprint of a 1x1 solve: {base_rss / 2**20:.1f} MiB")
    print("max dT = largest |T ours - T scikit-fmm| (time units)\n")
    head = (
        f"| {'grid':<18} | order | {'solver':<6} | {'ours ms':>8} | {'scikit-fmm ms':>13} "
        f"| {'ratio':>6} | {'peak B/cell':>11} | {'net beyond input':>16} | {'max dT':>8} |"
    )
    print(head)
    print("|" + "|".join("-" * (len(c)) for c in head.split("|")[1:-1]) + "|")
    for r in rows:
        sk = f"{r['skfmm']:13.1f}" if "skfmm" in r else f"{'-':>13}"
        ratio = f"{r['ratio']:6.2f}" if "ratio" in r else f"{'-':>6}"
        diff = f"{r['diff']:8.3f}" if "diff" in r else f"{'-':>8}"
        print(
            f"| {r['grid']:<18} | {r['order']:>5} | {r['solver']:<6} | {r['ours']:8.1f} | {sk} "
            f"| {ratio} | {r['bpc']:11.2f} | {r['beyond']:16.2f} | {diff} |"
        )

    # The fastest solver per grid and order, and how second order compares with the fastest
    # first order on the same grid (the goal: at most 1.3x).
    print("\nfastest solver per grid and order (wall: solve alone; CPU: our whole process,")
    print("reading and writing included, against scikit-fmm's call: fair on a loaded machine)")
    head = (
        f"| {'grid':<18} | order | {'best':<6} | {'ours ms':>8} | {'scikit-fmm ms':>13} "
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
            f"| {grid:<18} | {order:>5} | {r['solver']:<6} | {r['ours']:8.1f} | {sk} "
            f"| {ratio} | {rel} | {r['cpu']:11.1f} | {skc} | {cr} |"
        )


if __name__ == "__main__":
    main()
