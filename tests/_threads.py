"""Helpers for the scheduling tests (test_rt19_sched, test_rt21): a function run in a thread of its own, so that the
test process's main thread keeps its scheduling and CPUs, and whether this process may use SCHED_FIFO."""

from __future__ import annotations

import threading

from flickctl.hardware import realtime


def in_thread(fn, timeout_s: float = 60.0):
    """Run ``fn`` in a thread of its own and return its result or raise its error."""
    out: dict = {}

    def run():
        try:
            out["value"] = fn()
        except BaseException as e:  # handed to the test
            out["error"] = e

    t = threading.Thread(target=run)
    t.start()
    t.join(timeout_s)
    assert not t.is_alive()
    if "error" in out:
        raise out["error"]
    return out["value"]


def fifo_permitted() -> bool:
    def probe():
        r = realtime.set_thread_fifo(1, "probe")
        realtime.restore_thread(r)
        return r.applied

    return in_thread(probe)
