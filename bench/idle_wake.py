"""Why the emulated cell's world step costs more on a quiet machine than on a loaded one: a fixed piece of work
done once per 2 ms, on one CPU, with the wait between two pieces done in different ways, alone on its CPU or with a
spinner beside it.

The work: ``pybullet`` (a plane and a stack of boxes in contact, 8 substeps per cycle, as the plant steps 8 substeps
per 2 ms period) or ``python`` (a fixed pure-Python loop). The waits: ``busy`` (none: the next piece at once, the
CPU never idles), ``sleep`` (``time.sleep`` to the next 2 ms deadline, as the world thread's ``Event.wait``),
``sleep+spin`` (sleep to ``--spin`` before the deadline, then poll the clock), ``spin`` (poll the clock for the
whole wait). The neighbours: ``quiet`` (nothing else pinned on the CPU) or ``spinner`` (a ``while 1: pass`` process
pinned on the same CPU under SCHED_IDLE, so it takes only what the measured loop leaves and keeps the CPU from
going idle). With ``--fifo P`` the measured loop runs under SCHED_FIFO at P (the world's 70 in the cell).

Prints, per combination, the work's cost (p50/p99/max) and the wake-up's lateness past the deadline (p50/p99).
Usage: python bench/idle_wake.py [--cpu 1] [--cycles 1500] [--fifo 70] [--spin 0.3] [--work pybullet,python]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

PERIOD_S = 0.002


def _pybullet_work():
    import pybullet as p

    cid = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=cid)
    p.setTimeStep(PERIOD_S / 8, physicsClientId=cid)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
    p.createMultiBody(0, plane, physicsClientId=cid)
    box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.02, 0.02, 0.02], physicsClientId=cid)
    for i in range(6):
        for j in range(4):
            p.createMultiBody(0.05, box, basePosition=[0.05 * i, 0.05 * j, 0.021], physicsClientId=cid)

    def step() -> None:
        for _ in range(8):
            p.stepSimulation(physicsClientId=cid)
    for _ in range(200):  # settle the stack: contacts persist from here on
        step()
    saved = p.saveState(physicsClientId=cid)

    def work() -> None:  # the same 8 substeps every cycle: the state restored first (in the timed part, constant)
        p.restoreState(saved, physicsClientId=cid)
        step()
    return work


def _python_work():
    def work() -> None:
        s = 0
        for k in range(12_000):
            s += k * k
    return work


def _wait(kind: str, deadline: float, spin_s: float) -> None:
    if kind == "busy":
        return
    if kind in ("sleep", "sleep+spin"):
        left = deadline - time.perf_counter() - (spin_s if kind == "sleep+spin" else 0.0)
        if left > 0:
            time.sleep(left)
        if kind == "sleep":
            return
    while time.perf_counter() < deadline:
        pass


def cpu_ticks(cpu: int) -> tuple[int, int]:
    """The CPU's (idle + iowait, steal) time so far (/proc/stat, USER_HZ ticks): the time it had nothing to run
    (the virtual CPU halted), and the time the hypervisor ran something else while it had work."""
    with open("/proc/stat") as f:
        for line in f:
            if line.startswith(f"cpu{cpu} "):
                v = line.split()
                return int(v[4]) + int(v[5]), int(v[8])
    return 0, 0


def steal_ticks(cpu: int) -> int:
    return cpu_ticks(cpu)[1]


def run(work, wait: str, cycles: int, spin_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cost, late, cpu = [], [], []
    deadline = time.perf_counter() + PERIOD_S
    for _ in range(cycles):
        if wait != "busy":
            _wait(wait, deadline, spin_s)
            late.append(time.perf_counter() - deadline)
        t0, c0 = time.perf_counter(), time.thread_time()
        work()
        cost.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        deadline += PERIOD_S
        if time.perf_counter() > deadline:  # overran: the next one from now (the world drops its backlog too)
            deadline = time.perf_counter() + PERIOD_S if wait != "busy" else deadline
    return np.asarray(cost) * 1e3, np.asarray(late) * 1e3, np.asarray(cpu) * 1e3


def timeline(work, waits: list[str], cycles: int, spin_s: float, seconds: float, cpu: int) -> None:
    t_end = time.perf_counter() + seconds
    t0 = time.perf_counter()
    per: dict[str, list[float]] = {w: [] for w in waits}
    idle: dict[str, list[float]] = {w: [] for w in waits}
    rows = []
    hz = os.sysconf("SC_CLK_TCK")
    while time.perf_counter() < t_end:
        row = []
        for w in waits:
            (i0, s0), b0 = cpu_ticks(cpu), time.perf_counter()
            cost, _, _ = run(work, w, cycles, spin_s)
            (i1, s1), b1 = cpu_ticks(cpu), time.perf_counter()
            per[w].append(float(np.percentile(cost, 50)))
            idle[w].append((i1 - i0) / hz / (b1 - b0))
            row.append((per[w][-1], idle[w][-1], s1 - s0))
        rows.append((time.perf_counter() - t0, row))
    for t, row in rows:
        print(f"t {t:6.1f} s  " + "  ".join(f"{w} {c:.3f} ({100 * i:3.0f} % idle{f', steal {st}' if st else ''})"
                                            for w, (c, i, st) in zip(waits, row, strict=True)))
    print("median over blocks: " + "  ".join(f"{w} {np.median(v):.3f} ms ({100 * np.mean(idle[w]):.0f} % idle)"
                                            for w, v in per.items()))
    allc = np.concatenate([per[w] for w in waits])
    alli = np.concatenate([idle[w] for w in waits])
    for lo, hi in ((0.0, 0.05), (0.05, 0.3), (0.3, 1.01)):
        sel = (alli >= lo) & (alli < hi)
        if sel.any():
            print(f"blocks with the CPU {100 * lo:.0f}-{min(100, 100 * hi):.0f} % idle: {int(sel.sum())}, work p50 "
                  f"{np.median(allc[sel]):.3f} ms (quartiles {np.percentile(allc[sel], 25):.3f}-"
                  f"{np.percentile(allc[sel], 75):.3f})")


def spinner(cpu: int) -> subprocess.Popen:
    code = (f"import os; os.sched_setaffinity(0, {{{cpu}}}); os.sched_setscheduler(0, os.SCHED_IDLE, "
            "os.sched_param(0))\nwhile 1: pass")
    return subprocess.Popen([sys.executable, "-c", code])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cpu", type=int, default=1)
    ap.add_argument("--cycles", type=int, default=1500)
    ap.add_argument("--fifo", type=int, default=0, help="SCHED_FIFO priority of the measured loop (0: OS default)")
    ap.add_argument("--spin", type=float, default=0.3, help="sleep+spin: the spin before the deadline [ms]")
    ap.add_argument("--work", default="pybullet,python")
    ap.add_argument("--waits", default="busy,sleep,sleep+spin,spin")
    ap.add_argument("--neighbours", default="quiet,spinner")
    ap.add_argument("--rounds", type=int, default=1, help="repeat every combination, interleaved")
    ap.add_argument("--blocks", type=float, default=0.0, metavar="SECONDS",
                    help="instead: for SECONDS, blocks of --cycles cycles cycling through the waits (one work, no "
                    "spinner), so that every wait samples the same moments; prints each block's p50 (a timeline) "
                    "and per wait the p50 of the block p50s")
    args = ap.parse_args()
    os.sched_setaffinity(0, {args.cpu})
    if args.fifo:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.fifo))
    print(f"CPU {args.cpu}, {args.cycles} cycles of 2 ms each, loop {'SCHED_FIFO ' + str(args.fifo) if args.fifo else 'SCHED_OTHER'}, "
          f"spin {args.spin:g} ms; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    works = {"pybullet": _pybullet_work, "python": _python_work}
    built = {w: works[w]() for w in args.work.split(",")}
    if args.blocks:
        sp = spinner(args.cpu) if args.neighbours == "spinner" else None
        try:
            timeline(built[args.work.split(",")[0]], args.waits.split(","), args.cycles, args.spin * 1e-3, args.blocks,
                     args.cpu)
        finally:
            if sp is not None:
                sp.kill()
                sp.wait()
        return
    for _, wname, neighbour in [(r, w, n) for r in range(args.rounds) for w in built
                                for n in args.neighbours.split(",")]:
        work = built[wname]
        if True:
            sp = spinner(args.cpu) if neighbour == "spinner" else None
            try:
                time.sleep(0.2)
                for wait in args.waits.split(","):
                    st0 = steal_ticks(args.cpu)
                    cost, late, cpu = run(work, wait, args.cycles, args.spin * 1e-3)
                    steal = (steal_ticks(args.cpu) - st0) * 1e3 / os.sysconf("SC_CLK_TCK")
                    lat = (f"  wake late p50 {np.percentile(late, 50):.3f} p99 {np.percentile(late, 99):.3f} ms"
                           if len(late) else "")
                    print(f"{wname:8s} {neighbour:7s} {wait:10s} cost p50 {np.percentile(cost, 50):.3f} p99 "
                          f"{np.percentile(cost, 99):.3f} max {cost.max():.3f} ms (CPU time p50 "
                          f"{np.percentile(cpu, 50):.3f}){lat}; steal {steal:.0f} ms", flush=True)
            finally:
                if sp is not None:
                    sp.kill()
                    sp.wait()
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
