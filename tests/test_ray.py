"""``--engine ray``: a real local Ray runtime (2 CPUs, no dashboard) runs a small campaign through the engine, and its
store equals the local pool's trial by trial; Ray errors are one-line messages naming the option.

Ray is a test dependency (the ``test`` extra), so nothing here is skipped: a missing Ray fails at the import below.
"""

from __future__ import annotations

import signal
import socket
import sys
import time
from pathlib import Path

import ray

from flickctl.api import run_batch
from flickctl.cli import main
from flickctl.domain.profile import LoadedProfile
from flickctl.support.store import open_store

LAB = Path(__file__).resolve().parents[1] / "profiles" / "lab.yaml"

# 2 cells x 2 trials: a planned throw into a bucket (the plan is made on the driver and shipped with each job) and
# fixed finger parameters
CAMPAIGN = f"""\
name: raysmall
profile: {LAB}
backend: sim
trials: 2
base_seed: 310
cells:
  - {{object: disc14, bucket: bucket1}}
  - {{object: disc24, alpha_i: 25 deg, alpha_f: -10 deg, arm_speed: 0.6 m/s}}
"""

KEEP = ("outcome", "bucket", "max_height_m", "range_m", "landing_x_m", "seed", "alpha_i_deg", "alpha_f_deg")


def write_campaign(folder: Path) -> Path:
    p = folder / "small_campaign.yaml"
    p.write_text(CAMPAIGN)
    return p


def by_trial(store: Path, cid: str) -> dict[int, dict]:
    with open_store(store, create=False) as st:
        return {t["trial_index"]: {k: t["result"][k] for k in KEEP} | {"planned_seed": t["seed"]}
                for t in st.trials(cid)}


def run_cli(capsys, *args) -> tuple[int, str]:
    code = main([str(a) for a in args])
    _, err = capsys.readouterr()
    return code, err


def test_a_campaign_on_a_local_ray_runtime_stores_what_the_local_pool_stores(tmp_path, monkeypatch):
    assert not ray.is_initialized()
    puts: list = []
    real_put = ray.put

    def counting_put(value, *a, **kw):
        puts.append(value)
        return real_put(value, *a, **kw)

    monkeypatch.setattr(ray, "put", counting_put)
    camp = write_campaign(tmp_path)
    term = signal.getsignal(signal.SIGTERM)
    t0 = time.monotonic()
    on_ray = run_batch(camp, store=tmp_path / "ray.sqlite", engine="ray")  # no --address: a local runtime of ours
    ray_s = time.monotonic() - t0
    assert not ray.is_initialized(), "the local runtime the engine started is still up"
    assert signal.getsignal(signal.SIGTERM) is term  # ray.init installs its own SIGTERM handler; library code must not
    # the profile went into the object store once, not once per task
    assert len(puts) == 1 and isinstance(puts[0], LoadedProfile)

    local = run_batch(camp, store=tmp_path / "local.sqlite", workers=2)
    a, b = by_trial(tmp_path / "ray.sqlite", on_ray["campaign_id"]), by_trial(tmp_path / "local.sqlite",
                                                                            local["campaign_id"])
    assert sorted(a) == [0, 1, 2, 3] and on_ray["finished_trials"] == 4
    assert a == b
    assert [a[k]["seed"] for k in sorted(a)] == [310, 311, 312, 313]
    print(f"ray engine: 4 trials in {ray_s:.1f} s, runtime start and shutdown included")


def closed_loopback_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # nothing listens once the socket is closed


def test_an_address_where_no_cluster_answers_is_one_line_naming_the_option(capsys, tmp_path):
    port = closed_loopback_port()
    t0 = time.monotonic()
    code, err = run_cli(capsys, "batch", write_campaign(tmp_path), "--store", tmp_path / "s.sqlite",
                        "--engine", "ray", "--address", f"127.0.0.1:{port}")
    assert code == 2
    # one error line, the last (the batch's note on the campaign and its store comes before it)
    errors = [ln for ln in err.splitlines() if ln.startswith("error")]
    assert len(errors) == 1 and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("error: --address: no Ray cluster answers at 127.0.0.1:")
    assert time.monotonic() - t0 < 60  # ray.init itself would retry a closed port for minutes
    assert not ray.is_initialized()


def test_a_malformed_address_is_refused(capsys, tmp_path):
    code, err = run_cli(capsys, "batch", write_campaign(tmp_path), "--store", tmp_path / "s.sqlite",
                        "--engine", "ray", "--address", "headnode")
    assert code == 2 and "--address: 'headnode' is not a Ray address" in err


def test_a_runtime_that_fails_to_start_is_one_line_naming_the_engine(capsys, tmp_path, monkeypatch):
    def failing_init(*a, **kw):  # as ray.init fails when its raylet dies at start (e.g. no room in /dev/shm)
        raise RuntimeError("Failed to start the raylet.\nsee the logs in the session folder")

    monkeypatch.setattr(ray, "init", failing_init)
    code, err = run_cli(capsys, "batch", write_campaign(tmp_path), "--store", tmp_path / "s.sqlite",
                        "--engine", "ray")
    assert code == 2
    last = err.strip().splitlines()[-1]
    assert last == "error: --engine: could not start a local Ray runtime: Failed to start the raylet."


def test_without_ray_the_engine_says_what_to_install(capsys, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    code, err = run_cli(capsys, "batch", write_campaign(tmp_path), "--store", tmp_path / "s.sqlite",
                        "--engine", "ray")
    assert code == 2 and "--engine: --engine ray needs Ray: pip install 'flickctl[ray]'" in err
