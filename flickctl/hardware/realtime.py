"""Real-time scheduling of the host's control threads (hardware/cell.yaml ``realtime``).

What a real cell does (ur_rtde's "Real-time Setup Guide"; its constructors' ``rt_priority`` argument, which puts the
interface's receive thread under ``SCHED_FIFO``): a PREEMPT_RT kernel and the control threads at a real-time
priority, so that no ordinary process on the host can delay them. Here, with ``policy: fifo``:

* the control loop's thread (the one that calls :meth:`flickctl.hardware.arm.URArm.prepare`, i.e. runs the throws)
  and the arm's I/O thread run under ``SCHED_FIFO`` at ``priority``;
* ur_rtde's receive threads (control and receive interface) one above it, so that a loop thread polling for the
  controller's next package never holds off the thread that delivers it. Set from here, by thread id (the threads
  the constructors started): ur_rtde 1.6.5's own ``rt_priority`` applies only where it finds a real-time kernel,
  and silently does nothing elsewhere (measured: its threads stayed SCHED_OTHER on this 6.18 PREEMPT_DYNAMIC
  kernel with ``rt_priority=81``);
* the loop's wait for the next package sleeps to ``spin`` before it is due and busy-polls from there (a sleep of
  50 us wakes 50-100 us late: the timer slack of an ordinary thread).

A host that may not do this (no ``CAP_SYS_NICE`` and no ``RLIMIT_RTPRIO``, e.g. an unprivileged container) runs with
the OS's default scheduling; :func:`set_thread_fifo` says why, and ``flickctl hardware check`` shows it as a
warning, not a failure. Linux only (``os.sched_setscheduler``); elsewhere the same warning.

The kernel's own guard: ``/proc/sys/kernel/sched_rt_runtime_us`` (default 950000 of 1000000) leaves 5 % of each CPU
to ordinary threads even if a real-time thread never blocks.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass

__all__ = ["SchedulingResult", "set_thread_fifo", "restore_thread", "current_policy", "thread_ids"]


def thread_ids() -> set[int]:
    """The ids of this process's threads (Linux: /proc/self/task; elsewhere an empty set)."""
    try:
        return {int(t) for t in os.listdir("/proc/self/task")}
    except OSError:
        return set()


@dataclass(frozen=True)
class SchedulingResult:
    """What :func:`set_thread_fifo` did: ``applied`` (the thread runs under SCHED_FIFO now), ``what`` (the
    thread), ``detail`` (the priority, or the reason it was not applied), ``previous`` (policy, priority) to
    restore."""

    applied: bool
    what: str
    detail: str
    previous: tuple[int, int] | None = None


def current_policy(tid: int = 0) -> tuple[int, int] | None:
    """The calling thread's (or thread ``tid``'s) (policy, priority), or None where the OS cannot say."""
    if not hasattr(os, "sched_getscheduler"):
        return None
    try:
        return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority
    except OSError:
        return None


def set_thread_fifo(priority: int, what: str | None = None, tid: int = 0) -> SchedulingResult:
    """Put the calling thread (or the thread ``tid`` of this process) under SCHED_FIFO at ``priority`` (Linux:
    ``sched_setscheduler`` on a thread id acts on that thread only). Never raises: a refusal comes back as
    ``applied=False`` with the OS's reason."""
    name = what or threading.current_thread().name
    if not hasattr(os, "sched_setscheduler") or not hasattr(os, "SCHED_FIFO"):
        return SchedulingResult(False, name, "this OS has no sched_setscheduler (SCHED_FIFO is Linux's)")
    previous = current_policy(tid)
    try:
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        prio = min(max(int(priority), lo), hi)
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
    except PermissionError as e:
        return SchedulingResult(False, name, f"SCHED_FIFO not permitted ({e.strerror}: needs CAP_SYS_NICE or an "
                                f"rtprio limit, e.g. 'ulimit -r {int(priority)}' / limits.conf)", previous)
    except OSError as e:
        return SchedulingResult(False, name, f"SCHED_FIFO refused ({e.strerror or e})", previous)
    return SchedulingResult(True, name, f"SCHED_FIFO priority {prio}", previous)


def restore_thread(result: SchedulingResult) -> None:
    """Give the calling thread back the scheduling it had before ``result`` (best effort, never raises)."""
    if not result.applied or result.previous is None:
        return
    policy, prio = result.previous
    try:
        os.sched_setscheduler(0, policy, os.sched_param(prio))
    except OSError:
        pass
