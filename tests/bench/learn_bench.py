"""`marcha learn --no-maps` on the shipped tasks at fine cells (issue 20's targets), as a
user runs it: the whole process, wall and CPU time and peak memory, on 1 thread and on all
cores (`--threads`), optionally beside another build of marcha (`--baseline`: the same runs,
interleaved; `--baseline-env NAME=VALUE` sets its environment, e.g. ours without huge pages:
`--baseline target/release/marcha --baseline-env GLIBC_TUNABLES=glibc.malloc.hugetlb=0`).
Prints medians and the ratios, and each target's verdict. "compute" is the sum of the
stage times marcha prints (learning, both waves, the descent); "faults" the process's page
faults (minor and major).

Tasks: fig10.toml at 2000 x 2000 cells (`method = "paper"`, as shipped), box3d.toml at 200^3
with `method = "paper"` and with the default learner (`flow`), each planned from its first
demonstration's start. Standard library only."""

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile

# Forks, execs argv[1:], waits, and reports the child's wall and CPU time, peak resident
# set and page faults.
LAUNCHER = """
import os, sys, time
start = time.perf_counter()
pid = os.fork()
if pid == 0:
    os.execv(sys.argv[1], sys.argv[1:])
_, status, usage = os.wait4(pid, 0)
sys.stderr.write("\\nwall_s %.6f\\n" % (time.perf_counter() - start))
sys.stderr.write("maxrss_kb %d\\n" % usage.ru_maxrss)
sys.stderr.write("cpu_s %.6f\\n" % (usage.ru_utime + usage.ru_stime))
sys.stderr.write("faults %d\\n" % (usage.ru_minflt + usage.ru_majflt))
sys.exit(os.waitstatus_to_exitcode(status))
"""

# (name, shipped task, cell, learning method or None for the task's own, cells,
#  target wall seconds or None, target bytes a cell or None, target compute ms or None)
TASKS = [
    ("fig10 2000^2 paper", "fig10.toml", 0.00025, None, 2000 * 2000, 0.4, None, 200),
    ("box3d 200^3 paper", "box3d.toml", 0.002, "paper", 200 ** 3, 1.0, 24, None),
    ("box3d 200^3 flow (default)", "box3d.toml", 0.002, None, 200 ** 3, 1.0, 24, None),
]


def fine_task(root, tmp, task, cell, method):
    """A copy of the shipped `task` with `space.cell = cell` (and `learning.method`), next
    to a copy of its demonstrations."""
    tasks = os.path.join(root, "config", "tasks")
    demos = os.path.join(tmp, "demos")
    if not os.path.isdir(demos):
        shutil.copytree(os.path.join(tasks, "demos"), demos)
    lines = []
    with open(os.path.join(tasks, task), encoding="utf-8") as f:
        for line in f:
            if line.startswith("cell = "):
                line = f"cell = {cell}\n"
            elif method and line.startswith("method = "):
                continue
            elif method and line.strip() == "[learning]":
                line = f'[learning]\nmethod = "{method}"\n'
            lines.append(line)
    path = os.path.join(tmp, f"{os.path.splitext(task)[0]}-{cell}-{method or 'own'}.toml")
    with open(path, "w", encoding="utf-8") as f:
        f.writelines(lines)
    return path


def run(marcha, task, threads, out, env):
    """One `marcha [--threads N] learn TASK --no-maps` (no `--threads` when `threads` is
    None: as the user gets it, and older builds lack the option) with `env` added to the
    environment: (wall s, CPU s, peak bytes, page faults, compute ms, second wave ms, path
    length m)."""
    cmd = [marcha] + (["--threads", str(threads)] if threads else [])
    cmd += ["learn", task, "--no-maps", "--out", out]
    proc = subprocess.run(
        [sys.executable, "-S", "-c", LAUNCHER, *cmd],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
    )
    if proc.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{proc.stdout}\n{proc.stderr}")
    stats = {}
    for line in proc.stderr.splitlines():
        key, _, value = line.partition(" ")
        if key in ("wall_s", "maxrss_kb", "cpu_s", "faults"):
            stats[key] = float(value)
    wave = length = None
    compute = 0.0
    for line in proc.stdout.splitlines():
        words = line.split()
        if line.startswith(("learning ", "first wave ", "second wave ")):
            compute += float(words[words.index("ms") - 1])
        if line.startswith("second wave"):
            wave = float(words[2])
        if line.startswith("path") and "length" in words:
            length = float(words[words.index("length") + 1])
            compute += float(words[words.index("descent") + 1])
    return (stats["wall_s"], stats["cpu_s"], stats["maxrss_kb"] * 1024, stats["faults"],
            compute, wave, length)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--marcha", required=True, help="the marcha binary to measure")
    ap.add_argument("--baseline", help="another marcha binary, run interleaved with ours")
    ap.add_argument("--baseline-env", action="append", default=[], metavar="NAME=VALUE",
                    help="set in the baseline's environment (repeatable)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--only", default="", help="only the tasks whose name contains this")
    args = ap.parse_args()
    base_env = {}
    for pair in args.baseline_env:
        name, eq, value = pair.partition("=")
        if not eq or not name:
            ap.error(f"--baseline-env {pair!r}: give NAME=VALUE")
        base_env[name] = value
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    cores = os.cpu_count() or 1
    # Ours on one thread and on every core, then the baseline as its user gets it.
    configs = [("ours", args.marcha, 1), ("ours", args.marcha, cores)]
    if args.baseline:
        configs.append(("baseline", args.baseline, None))
    print(f"marcha learn --no-maps, {args.runs} rounds, {cores} cores, medians")
    print("| task | build, threads | wall s | CPU s | peak MB | B/cell | faults | compute ms "
          "| second wave ms | path m |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    verdicts = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, task, cell, method, cells, target_s, target_b, target_ms in TASKS:
            if args.only not in name:
                continue
            path = fine_task(root, tmp, task, cell, method)
            samples = {c: [] for c in configs}
            for r in range(args.runs):
                for c in configs:
                    who, binary, threads = c
                    env = base_env if who == "baseline" else {}
                    samples[c].append(run(binary, path, threads, os.path.join(tmp, "out"), env))
                print(f"  round {r + 1}/{args.runs}: {name}", file=sys.stderr, flush=True)
            med = {}
            for c, runs in samples.items():
                cols = list(zip(*runs))
                med[c] = [statistics.median(v) if None not in v else None for v in cols]
                wall, cpu, peak, faults, compute, wave, length = med[c]
                print(f"| {name} | {c[0]}, {c[2] or 'default'} | {wall:.3f} | {cpu:.3f} | {peak / 1e6:.0f} "
                      f"| {peak / cells:.0f} | {faults:.0f} | {compute:.1f} "
                      f"| {wave if wave is None else round(wave, 1)} | {length} |")
            ours = med[("ours", args.marcha, cores)]
            one = med[("ours", args.marcha, 1)]
            line = f"{name}: {one[0] / ours[0]:.2f}x from 1 to {cores} threads (wall)"
            if args.baseline:
                base = med[("baseline", args.baseline, None)]
                line += f"; {base[0] / ours[0]:.2f}x the baseline's wall, {base[1] / ours[1]:.2f}x its CPU"
            if target_s:
                line += f"; target wall <= {target_s} s: {'met' if ours[0] <= target_s else 'NOT met'} ({ours[0]:.3f})"
            if target_ms:
                ms = ours[4]
                line += f"; target compute <= {target_ms} ms: {'met' if ms <= target_ms else 'NOT met'} ({ms:.1f})"
            if target_b:
                b = ours[2] / cells
                line += f"; target <= {target_b} B/cell: {'met' if b <= target_b else 'NOT met'} ({b:.0f})"
            verdicts.append(line)
    print()
    for v in verdicts:
        print(v)


if __name__ == "__main__":
    main()
