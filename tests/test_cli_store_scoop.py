"""Issue 16: `flickctl plan` and `flickctl throw` feed the trial store's scoop outcomes into the flickctl planner's
scoop model, as `batch` does (the store batch writes: --store, else $FLICKCTL_STORE, else runs/flickctl.sqlite)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flickctl.cli import main
from flickctl.domain.profile import load_profile
from flickctl.services.planning.service import load_model
from flickctl.support.store import open_store

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "profiles" / "lab.yaml"


@pytest.fixture(scope="module")
def model_hash() -> str:
    return load_model(load_profile(LAB), required=True).hash


def _failing_store(path: Path, model_hash: str, obj: str = "disc24", per_bin: int = 80) -> None:
    """A campaign planned with this finger model in which every scoop of ``obj`` failed, at every approach speed
    the scoop map has (0.3, 0.5, 0.8 m/s) and every α_i of the commandable box (20-40°, 1° apart)."""
    planned, results = [], []
    for v in (0.3, 0.5, 0.8):
        for ai in range(18, 43):
            for _ in range(per_bin):
                i = len(planned)
                planned.append({"trial_index": i, "cell_index": 0, "object": obj, "target": {"bucket": "bucket1"},
                                "seed": i})
                results.append({"outcome": "scoop_failed", "object": obj, "alpha_i_deg": float(ai),
                                "approach_speed_mps": v})
    with open_store(path) as st:
        cid = st.create_campaign(name="scoops", campaign_file=None, campaign_yaml="a: 1", profile_path=None,
                                 profile_hash=None, model_hash=model_hash, code_version=None, backend="sim",
                                 base_seed=0, planned=planned, snapshot={"model": {"hash": model_hash}})
        for p, r in zip(planned, results, strict=True):
            st.record_trial(cid, p, r, 1.0)


def _plan(capsys, *extra) -> dict:
    code = main(["plan", "--profile", str(LAB), "--object", "disc24", "--bucket", "bucket1", "--json", *extra])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


@pytest.fixture
def here(tmp_path, monkeypatch) -> Path:
    """An empty current folder (no runs/flickctl.sqlite) and no $FLICKCTL_STORE."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("FLICKCTL_STORE", raising=False)
    return tmp_path


def test_plan_reads_the_store_given_with_store(here, capsys, model_hash):
    base = _plan(capsys)
    assert base["p_scoop"] > 0.9
    store = here / "elsewhere" / "s.sqlite"
    store.parent.mkdir()
    _failing_store(store, model_hash)
    fed = _plan(capsys, "--store", str(store))
    # 1,500 failed scoops of disc24 at every command: P(scoop) of the best command falls far
    assert fed["p_scoop"] < base["p_scoop"] - 0.5
    assert fed["p_success"] < base["p_success"] - 0.5


def test_plan_reads_the_default_store_as_batch_does(here, capsys, model_hash):
    base = _plan(capsys)
    (here / "runs").mkdir()
    _failing_store(here / "runs" / "flickctl.sqlite", model_hash)
    assert _plan(capsys)["p_scoop"] < base["p_scoop"] - 0.5


def test_plan_reads_the_store_named_by_the_environment(here, capsys, model_hash, monkeypatch):
    base = _plan(capsys)
    store = here / "env.sqlite"
    _failing_store(store, model_hash)
    monkeypatch.setenv("FLICKCTL_STORE", str(store))
    assert _plan(capsys)["p_scoop"] < base["p_scoop"] - 0.5


def test_a_store_of_another_finger_model_changes_nothing(here, capsys):
    base = _plan(capsys)
    store = here / "other.sqlite"
    _failing_store(store, "another-finger")
    assert _plan(capsys, "--store", str(store))["p_scoop"] == pytest.approx(base["p_scoop"])


def test_throw_plans_with_the_store(here, capsys, model_hash):
    store = here / "s.sqlite"
    _failing_store(store, model_hash)
    code = main(["throw", "--profile", str(LAB), "--object", "disc24", "--bucket", "bucket1", "--no-noise",
                 "--json", "--store", str(store)])
    out, err = capsys.readouterr()
    assert code == 0, err
    plan = json.loads(out.splitlines()[0])["plan"]
    assert plan["p_scoop"] < 0.4
