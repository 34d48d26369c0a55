"""Managing the trial store (library API beside :mod:`flickctl.api`): list campaigns with their live status, list a
campaign's trials, find a campaign by a prefix of its id, delete a campaign. Returns plain data; prints nothing."""

from __future__ import annotations

import io

from ..errors import FlickctlError

STATUSES = ("running", "interrupted", "failed", "finished")


def resolve_campaign_id(given: str, store=None) -> str:
    """The whole campaign id for ``given``: the id itself, or a prefix only one campaign has (as git takes commits).
    Unknown or ambiguous ids are a StoreError naming the store."""
    from ..support.store import open_store

    with open_store(store, create=False, readonly=True) as st:
        return st.resolve_id(given)


def list_campaigns(store=None, status: str | None = None) -> list[dict]:
    """Every campaign, newest first, with its status as it is now: a campaign whose process is gone shows
    ``interrupted`` (see :meth:`flickctl.support.store.TrialStore.live_status`). ``status`` keeps only that status."""
    from ..support.store import open_store

    if status is not None and status not in STATUSES:
        raise FlickctlError(f"unknown status {status!r}; use {', '.join(STATUSES)}", field="--status")
    with open_store(store, create=False, readonly=True) as st:
        rows = st.campaigns_live()
    return [r for r in rows if status is None or r["status"] == status]


def _measured_by(result: dict, backend: str | None, emulate: bool) -> str:
    if result.get("landing_source"):
        return str(result["landing_source"])
    if backend == "sim":
        return "plant"
    return "emulator" if emulate else "operator"


def _emulated(campaign_yaml: str | None) -> bool:
    if not campaign_yaml:
        return False
    try:
        from ruamel.yaml import YAML

        data = YAML(typ="safe").load(io.StringIO(campaign_yaml))
    except Exception:  # noqa: BLE001 - a stored YAML that no longer parses: say operator, the safe guess
        return False
    return bool(isinstance(data, dict) and data.get("emulate"))


def list_trials(campaign_id: str, store=None) -> list[dict]:
    """A campaign's finished trials, by index: index, object, target, seed, outcome, bucket, apex, landing, who
    measured the landing (the plant, the emulator, the operator at the throw, or the Tracker file imported)."""
    from ..support.store import open_store

    with open_store(store, create=False, readonly=True) as st:
        cid = st.resolve_id(campaign_id)
        info = st.campaign(cid)
        trials = st.trials(cid)
    emulate = _emulated(info.get("campaign_yaml"))
    out = []
    for t in trials:
        r = t["result"] or {}
        out.append({
            "campaign_id": cid, "trial_index": t["trial_index"], "cell_index": t["cell_index"], "object": t["object"],
            "target": t["target"], "seed": t["seed"], "outcome": t["outcome"], "bucket": r.get("bucket"),
            "apex_m": r.get("max_height_m"), "landing_m": r.get("landing_x_m"),
            "measured_by": _measured_by(r, info.get("backend"), emulate), "finished_at": t["finished_at"],
        })
    return out


def delete_campaign(campaign_id: str, store=None) -> dict:
    """Delete a campaign and everything stored with it; returns {campaign_id, trials} (the trials deleted)."""
    from ..support.store import open_store

    with open_store(store, create=False) as st:
        cid = st.resolve_id(campaign_id)
        n = st.delete_campaign(cid)
    return {"campaign_id": cid, "trials": n}


def campaign_summary(campaign_id: str, store=None) -> dict:
    """The campaign's row as :func:`list_campaigns` shows it (live status, counts, file)."""
    from ..support.store import open_store

    with open_store(store, create=False, readonly=True) as st:
        cid = st.resolve_id(campaign_id)
        return next(r for r in st.campaigns_live() if r["campaign_id"] == cid)
