"""The durable trial store behind ``flickctl batch``: one SQLite file holding campaigns, their plans and finished
trials.

Durability
----------
The database runs in WAL mode with ``synchronous=FULL`` and every finished trial is committed in its own
transaction before :meth:`TrialStore.record_trial` returns. WAL with ``synchronous=NORMAL`` already survives a
SIGKILL of the process at any moment (the commit is in the WAL file, i.e. in the OS page cache, when ``COMMIT``
returns); ``FULL`` additionally fsyncs the WAL on every commit, so a recorded trial also survives power loss or a
kernel crash. A trial takes seconds (simulation) to tens of seconds (hardware), so one fsync per trial costs
nothing measurable, while losing a trial on the real cell costs operator time and wear. Hence FULL.

A kill mid-transaction leaves no partial trial: SQLite rolls the uncommitted tail of the WAL back on the next open.

Duplicates
----------
``(campaign_id, trial_index)`` is the primary key of ``trials``. Recording a trial that is already there is *not*
an error: it is ignored (``INSERT ... ON CONFLICT DO NOTHING``; the first recorded result wins) and
:meth:`TrialStore.record_trial` returns False. That makes resume idempotent: a runner that re-runs a trial whose
commit raced a kill cannot create a second row. Unlike ``INSERT OR IGNORE`` the conflict clause only swallows the
primary-key conflict, never NOT NULL / CHECK / foreign-key violations.

Every trial must belong to the campaign's plan (a composite foreign key to ``planned_trials``), and the planned
fields passed to ``record_trial`` (cell_index, object, target, seed) must match the stored plan, so a resume with a
regenerated, different plan fails loudly instead of mixing two plans.

Measurements by hand
--------------------
A landing measured after the trial (``flickctl import-landing``, a Tracker fit of a real cell's throw) is merged into
the stored result by :meth:`TrialStore.update_landing`, never silently: a trial measured before is refused unless
``replace`` is given, and the ``measurements`` table keeps every version the result has had (the one the run recorded
first, source ``run``, then each measurement), in the same transaction as the update.

Snapshots
---------
``campaign_snapshots`` holds, per campaign, what it was planned with (written by :meth:`TrialStore.create_campaign`
in the campaign's own transaction; the content is the API's business, see ``flickctl.api.campaign_snapshot``), so a
resume needs neither the campaign file nor the profile nor the model.

Format versions
---------------
``meta.format_version``: 1 (campaigns, plans, trials), 2 (+ measurements, campaign_snapshots), 3 (+ plan_runs,
campaign_owners), 4 (+ residual_observations, issue 17). A store of an older
format is migrated when it is opened for writing (one transaction); opened read-only it is read as it is. A store of
a newer format is refused.

The plan
--------
Since format 3 a campaign's plan is stored compactly, as runs of consecutive trials with the same cell and
consecutive seeds (``plan_runs``: a 14-cell campaign has 14 rows whatever its trials per cell); a trial's
``planned_trials`` row is written when the trial is recorded, so the store grows with what is finished, not with what
is planned. Plans that do not compress (older stores) keep one ``planned_trials`` row per trial; both are read alike.

Owners
------
``campaign_owners`` records which process runs a campaign (PID, host, the process's start time): written when the
campaign is created and whenever it is set running again (a resume). A campaign whose status says ``running`` but
whose owner process is gone (same host, the PID dead or reused by a process started later) is reported as
``interrupted`` by :meth:`TrialStore.campaigns` (the stored status is left as it is until a resume or ``runs rm``).
The table is created by the first write that needs it (``CREATE TABLE IF NOT EXISTS``), so stores of any format gain
it without a version change; a store without it (read-only, or older) simply has no owners, and its ``running``
campaigns stay ``running``.

Errors
------
Everything the user can act on is a :class:`StoreError` (a FlickctlError: exit code 2, no traceback) naming the
store file: a folder that cannot be created, a file that is not an SQLite database or not a flickctl store, a store
written by a newer flickctl, a store locked by another writer beyond the busy timeout, a read-only location, an
unknown campaign id.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import secrets
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from ..errors import FlickctlError

#: 1: campaigns, planned_trials, trials. 2: + measurements (the history of hand-measured results) and
#: campaign_snapshots (what a campaign was planned with, so a resume needs none of the files); see _migrate.
FORMAT_VERSION = 4  # 3: + plan_runs (a campaign's plan stored compactly) and campaign_owners (its process);
# 4: + residual_observations (what each trial taught its object's residuals, issue 17)
DEFAULT_STORE = Path("runs") / "flickctl.sqlite"
STORE_ENV = "FLICKCTL_STORE"
DEFAULT_BUSY_TIMEOUT_S = 5.0
CAMPAIGN_STATUSES = ("running", "finished", "interrupted", "failed")
_NEWEST_IDS_IN_ERRORS = 5

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value NOT NULL
);
CREATE TABLE IF NOT EXISTS campaigns (
    campaign_id    TEXT PRIMARY KEY,
    name           TEXT NOT NULL,
    campaign_file  TEXT,
    campaign_yaml  TEXT,
    campaign_hash  TEXT,
    profile_path   TEXT,
    profile_hash   TEXT,
    model_hash     TEXT,
    code_version   TEXT,
    backend        TEXT,
    base_seed      INTEGER,
    status         TEXT NOT NULL CHECK (status IN ('running', 'finished', 'interrupted', 'failed')),
    planned_trials INTEGER NOT NULL,
    created_at     TEXT NOT NULL,
    finished_at    TEXT,
    error          TEXT
);
CREATE INDEX IF NOT EXISTS campaigns_by_created ON campaigns (created_at);
CREATE TABLE IF NOT EXISTS planned_trials (
    campaign_id TEXT NOT NULL REFERENCES campaigns (campaign_id) ON DELETE CASCADE,
    trial_index INTEGER NOT NULL,
    cell_index  INTEGER,
    object      TEXT,
    target      TEXT,
    seed        INTEGER,
    PRIMARY KEY (campaign_id, trial_index)
);
CREATE TABLE IF NOT EXISTS trials (
    campaign_id TEXT NOT NULL REFERENCES campaigns (campaign_id) ON DELETE CASCADE,
    trial_index INTEGER NOT NULL,
    cell_index  INTEGER,
    object      TEXT,
    target      TEXT,
    seed        INTEGER,
    status      TEXT NOT NULL DEFAULT 'done' CHECK (status IN ('done')),
    outcome     TEXT,
    result      TEXT NOT NULL,
    started_at  TEXT,
    finished_at TEXT NOT NULL,
    wall_time_s REAL,
    PRIMARY KEY (campaign_id, trial_index),
    FOREIGN KEY (campaign_id, trial_index) REFERENCES planned_trials (campaign_id, trial_index) ON DELETE CASCADE
);
"""
# Format 2 (see _migrate): the tables a format-1 store gains.
_SCHEMA_V2 = """
CREATE TABLE IF NOT EXISTS measurements (
    campaign_id TEXT NOT NULL,
    trial_index INTEGER NOT NULL,
    seq         INTEGER NOT NULL,
    measured_at TEXT NOT NULL,
    source      TEXT NOT NULL,
    result      TEXT NOT NULL,
    PRIMARY KEY (campaign_id, trial_index, seq),
    FOREIGN KEY (campaign_id) REFERENCES campaigns (campaign_id) ON DELETE CASCADE
);
CREATE TABLE IF NOT EXISTS campaign_snapshots (
    campaign_id TEXT PRIMARY KEY REFERENCES campaigns (campaign_id) ON DELETE CASCADE,
    snapshot    TEXT NOT NULL
);
"""
# measurements: every version a trial's result has had once a landing was measured by hand (import-landing), oldest
# first: seq 0 is the result as the run recorded it (source 'run'), each later row one measurement (source e.g.
# 'tracker:flight.trk'); the newest row equals trials.result. Nothing is ever deleted from it.
# campaign_snapshots: one JSON document per campaign (see flickctl.api: the resolved profile, the cell plans, ...).
RUN_SOURCE = "run"
_SCHEMA += _SCHEMA_V2
# Format 3: a campaign's plan as runs of consecutive trials (one row per cell instead of one per trial; the
# planned_trials row of a trial is written when the trial is recorded, in the same transaction), and the process that
# owns each campaign (see "Owners" above).
_SCHEMA_V3 = """
CREATE TABLE IF NOT EXISTS plan_runs (
    campaign_id TEXT NOT NULL REFERENCES campaigns (campaign_id) ON DELETE CASCADE,
    first_index INTEGER NOT NULL,
    count       INTEGER NOT NULL CHECK (count > 0),
    cell_index  INTEGER,
    object      TEXT,
    target      TEXT,
    first_seed  INTEGER,
    PRIMARY KEY (campaign_id, first_index)
);
"""
_SCHEMA += _SCHEMA_V3
# Format 4: per (cell, object), the observation each trial with a known landing made of the forward model's residuals
# (issue 17, flickctl.services.planning.adapt): one row per trial, so a trial is never counted twice; ``seq`` is the
# order they were recorded in (the posterior is their replay); deleted with its trial, or by ``objects reset``.
_SCHEMA_V4 = """
CREATE TABLE IF NOT EXISTS residual_observations (
    cell        TEXT NOT NULL,
    object      TEXT NOT NULL,
    campaign_id TEXT NOT NULL,
    trial_index INTEGER NOT NULL,
    seq         INTEGER NOT NULL,
    model_hash  TEXT,
    observation TEXT NOT NULL,
    recorded_at TEXT NOT NULL,
    PRIMARY KEY (cell, object, campaign_id, trial_index),
    FOREIGN KEY (campaign_id, trial_index) REFERENCES trials (campaign_id, trial_index) ON DELETE CASCADE
);
"""
_SCHEMA += _SCHEMA_V4

_PLANNED_FIELDS = ("cell_index", "object", "target", "seed")

_SCHEMA_OWNERS = """
CREATE TABLE IF NOT EXISTS campaign_owners (
    campaign_id TEXT PRIMARY KEY REFERENCES campaigns (campaign_id) ON DELETE CASCADE,
    pid         INTEGER NOT NULL,
    host        TEXT NOT NULL,
    proc_start  INTEGER,
    since       TEXT NOT NULL
)
"""


def _run_ddl(conn: sqlite3.Connection, *scripts: str) -> None:
    """The ";"-separated statements of each schema script, one by one, inside the caller's transaction: sqlite3's
    executescript would COMMIT that transaction first (Python 3.11: a BEGIN IMMEDIATE open before it is committed,
    so a failed migration could no longer roll back), and a store is created and migrated in one transaction each.
    The scripts hold no ";" but between statements."""
    for script in scripts:
        for stmt in script.split(";"):
            if stmt.strip():
                conn.execute(stmt)


def _runs(rows: list[tuple]) -> list[tuple]:
    """Planned rows (trial_index, cell_index, object, target JSON, seed) as runs (first_index, count, cell_index,
    object, target, first_seed) of consecutive indices with the same cell and consecutive seeds."""
    out: list[list] = []
    for idx, cell, obj, target, seed in sorted(rows, key=lambda r: r[0]):
        if out:
            first, n, c, o, t, s0 = out[-1]
            if (idx == first + n and (c, o, t) == (cell, obj, target)
                    and ((seed is None and s0 is None) or (seed is not None and s0 is not None and seed == s0 + n))):
                out[-1][1] += 1
                continue
        out.append([idx, 1, cell, obj, target, seed])
    return [tuple(r) for r in out]


def _proc_start(pid: int) -> int | None:
    """The start time of process ``pid`` in clock ticks since boot (Linux /proc/PID/stat field 22), or None where
    there is no /proc. With the PID it tells a live owner from a later process that reused the PID."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    try:  # the command name (field 2) is in parentheses and may hold spaces: split after the last ')'
        return int(text[text.rindex(")") + 2:].split()[19])
    except (ValueError, IndexError):
        return None


def owner_alive(pid: int, host: str, proc_start: int | None) -> bool | None:
    """Whether the process that owns a campaign still runs: None when it ran on another host (cannot tell)."""
    import socket

    if host != socket.gethostname():
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process with that PID: alive, and not ours to question further
        return True
    except OSError:
        return None
    if proc_start is not None:
        now = _proc_start(pid)
        if now is not None and now != proc_start:
            return False  # the PID was reused by a later process
        if now is None and Path("/proc").is_dir():
            return False  # a zombie or a process that just went away
    try:  # a zombie (killed, not yet reaped by its parent) is gone for our purpose
        state = Path(f"/proc/{pid}/stat").read_text()
        if state[state.rindex(")") + 2:].split()[0] in ("Z", "X"):
            return False
    except (OSError, ValueError, IndexError):
        pass
    return True


class StoreError(FlickctlError):
    """The trial store cannot be opened, read or written (names the store file)."""


def default_store_path() -> Path:
    """``$FLICKCTL_STORE`` when set (and not empty), else ``runs/flickctl.sqlite`` relative to the current directory."""
    env = os.environ.get(STORE_ENV, "").strip()
    return Path(env).expanduser() if env else DEFAULT_STORE


def open_store(path: str | os.PathLike | None = None, *, create: bool = True, readonly: bool = False,
               busy_timeout: float = DEFAULT_BUSY_TIMEOUT_S) -> TrialStore:
    """Open (and with ``create`` make) the store at ``path`` (default: :func:`default_store_path`)."""
    return TrialStore(path, create=create, readonly=readonly, busy_timeout=busy_timeout)


def _now() -> datetime:
    return datetime.now(UTC)


def _iso(t: datetime) -> str:
    return t.isoformat(timespec="milliseconds")


def _json_default(o: Any):
    if isinstance(o, Path):
        return str(o)
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return dataclasses.asdict(o)
    if hasattr(o, "tolist"):  # numpy arrays and scalars
        return o.tolist()
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def _dumps(obj: Any) -> str:
    return json.dumps(obj, default=_json_default, sort_keys=True)


def _loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


class TrialStore:
    """A campaign/trial store in one SQLite file. Use as a context manager or call :meth:`close`."""

    def __init__(self, path: str | os.PathLike | None = None, *, create: bool = True, readonly: bool = False,
                 busy_timeout: float = DEFAULT_BUSY_TIMEOUT_S):
        self.path = Path(path) if path is not None else default_store_path()
        self.readonly = readonly
        self.busy_timeout = float(busy_timeout)
        self._db: sqlite3.Connection | None = None  # the open connection (None once closed)
        self._conn = self._connect(create=create and not readonly)
        try:
            try:
                self._init_schema(create=create and not readonly)
            except StoreError:
                if not self._reopen_immutable():
                    raise
                self._init_schema(create=False)
        except BaseException:
            if self._db is not None:
                self._conn.close()
            self._conn = None
            raise

    @property
    def _conn(self) -> sqlite3.Connection:
        if self._db is None:
            raise self._err("store is closed")
        return self._db

    @_conn.setter
    def _conn(self, conn: sqlite3.Connection | None) -> None:
        self._db = conn

    def _reopen_immutable(self) -> bool:
        """Read-only viewing of a WAL store in a folder nobody can write (an archived run): SQLite cannot create the
        ``-shm`` index there, so reopen with ``immutable=1``. Only when no ``-wal`` file holds unmerged commits, which
        ``immutable`` would silently skip."""
        if not self.readonly or os.access(self.path.parent, os.W_OK):
            return False
        wal = self.path.with_name(self.path.name + "-wal")
        if wal.exists() and wal.stat().st_size > 0:
            return False
        self._conn.close()
        self._conn = None
        try:
            self._conn = sqlite3.connect(self.path.resolve().as_uri() + "?mode=ro&immutable=1", uri=True,
                                         timeout=self.busy_timeout, isolation_level=None)
        except sqlite3.Error as e:
            raise self._map(e, "open") from None
        return True

    # ----------------------------------------------------------------------------------------------- opening

    def _err(self, reason: str, *, field: str | None = None) -> StoreError:
        return StoreError(reason, file=str(self.path), field=field)

    def _connect(self, *, create: bool) -> sqlite3.Connection:
        p = self.path
        if p.is_dir():
            raise self._err("is a folder, not a store file")
        if not p.exists():
            if not create:
                raise self._err("no trial store here" + ("" if self.readonly else " (nothing was created)"))
            try:
                p.parent.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise self._err(f"cannot create the store's folder {str(p.parent)!r}: {e.strerror or e}") from None
        try:
            if self.readonly:
                conn = sqlite3.connect(p.resolve().as_uri() + "?mode=ro", uri=True, timeout=self.busy_timeout,
                                       isolation_level=None)
            else:
                conn = sqlite3.connect(str(p), timeout=self.busy_timeout, isolation_level=None)
        except sqlite3.Error as e:
            raise self._map(e, "open") from None
        try:
            conn.execute(f"PRAGMA busy_timeout = {int(round(self.busy_timeout * 1000))}")
        except sqlite3.Error as e:
            conn.close()
            raise self._map(e, "open") from None
        return conn

    def _init_schema(self, *, create: bool) -> None:
        with self._guard("open"):
            tables = {r[0] for r in self._conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if "meta" in tables:
                self._check_version()
            elif tables:
                raise self._err("an SQLite database, but not a flickctl trial store (it has no meta table)")
            elif not create:
                raise self._err("not a flickctl trial store (the database is empty)")
            if not self.readonly:
                # Returns the resulting mode; on file systems without shared memory SQLite keeps a rollback
                # journal, which with synchronous=FULL is just as durable, so that is accepted.
                self._conn.execute("PRAGMA journal_mode = WAL").fetchone()
            self._conn.execute("PRAGMA synchronous = FULL")
            self._conn.execute("PRAGMA foreign_keys = ON")
            if "meta" not in tables:
                with self._write():
                    has_meta = self._conn.execute(
                        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'meta'").fetchone()
                    _run_ddl(self._conn, _SCHEMA)
                    if not has_meta:
                        self._conn.execute("INSERT OR IGNORE INTO meta (key, value) VALUES ('format_version', ?)",
                                           (FORMAT_VERSION,))
                self._check_version()  # another process may have won the race with a different version
            self._migrate()

    def _check_version(self) -> None:
        row = self._conn.execute("SELECT value FROM meta WHERE key = 'format_version'").fetchone()
        if row is None:
            raise self._err("not a flickctl trial store (meta table has no format_version)")
        try:
            version = int(row[0])
        except (TypeError, ValueError):
            raise self._err(f"corrupt store: format_version is {row[0]!r}, not an integer") from None
        if version > FORMAT_VERSION:
            raise self._err(f"store format {version} is newer than this flickctl understands ({FORMAT_VERSION}); "
                            "upgrade flickctl")
        if version < 1:
            raise self._err(f"corrupt store: format_version {version}")
        self.format_version = version  # below FORMAT_VERSION: _migrate brings it up to date (when writable)

    def _migrate(self) -> None:
        """Bring an older store up to FORMAT_VERSION, step by step, in one transaction. A store opened read-only
        stays as it is and reads as its own format (no hand-measurement history, no snapshots, and perhaps no
        ``error`` column: see :meth:`_has`).

        - to 2: the measurement history and the campaign snapshots (new tables);
        - to 3: the compact plan and the campaign owners (new tables), and ``campaigns`` rebuilt with the 'failed'
          status and the ``error`` column when it lacks them (:meth:`_rebuild_campaigns`). A store of format 1 or 2
          may lack them (format 2 and the failed status were made side by side); every format-3 store has them,
          because format 3 came after both;
        - to 4: the residual observations (a new table; an older store's trials taught nothing, so it starts empty).

        Foreign keys are off during the upgrade (the rebuild drops the old ``campaigns``, which must not cascade to
        the trials; the pragma is a no-op inside a transaction, so it is set around it) and checked before the
        commit."""
        if self.format_version >= FORMAT_VERSION or self.readonly:
            return
        self._conn.execute("PRAGMA foreign_keys = OFF")
        try:
            with self._write() as conn:
                row = conn.execute("SELECT value FROM meta WHERE key = 'format_version'").fetchone()
                version = int(row[0])  # another process may have upgraded it since it was read
                if version < 2:
                    _run_ddl(conn, _SCHEMA_V2)
                    version = 2
                if version < 3:
                    _run_ddl(conn, _SCHEMA_V3, _SCHEMA_OWNERS)
                    self._rebuild_campaigns(conn)
                    version = 3
                if version < 4:
                    _run_ddl(conn, _SCHEMA_V4)
                    version = 4
                conn.execute("UPDATE meta SET value = ? WHERE key = 'format_version'", (version,))
        finally:
            self._conn.execute("PRAGMA foreign_keys = ON")
        self.format_version = version

    def _rebuild_campaigns(self, conn: sqlite3.Connection) -> None:
        """``campaigns`` made before the 'failed' status and the ``error`` column, rebuilt with both: SQLite cannot
        change a CHECK constraint in place, so this is the table rebuild of sqlite.org/lang_altertable.html, section
        7 (inside :meth:`_migrate`'s transaction, foreign keys off)."""
        if "error" in {r[1] for r in conn.execute("PRAGMA table_info(campaigns)")}:
            return
        ddl = _SCHEMA[_SCHEMA.index("CREATE TABLE IF NOT EXISTS campaigns"):]
        ddl = ddl[:ddl.index(";")].replace("IF NOT EXISTS campaigns", "campaigns_upgraded")
        cols = ", ".join(r[1] for r in conn.execute("PRAGMA table_info(campaigns)"))
        conn.execute(ddl)
        conn.execute(f"INSERT INTO campaigns_upgraded ({cols}) SELECT {cols} FROM campaigns")
        conn.execute("DROP TABLE campaigns")
        conn.execute("ALTER TABLE campaigns_upgraded RENAME TO campaigns")
        conn.execute("CREATE INDEX IF NOT EXISTS campaigns_by_created ON campaigns (created_at)")
        if conn.execute("PRAGMA foreign_key_check").fetchone() is not None:
            raise self._err("corrupt store: trials without a campaign (found while upgrading it)")

    def _has(self, table: str) -> bool:
        return self._conn.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?",
                                  (table,)).fetchone() is not None

    # ----------------------------------------------------------------------------------------------- plumbing

    def _map(self, e: sqlite3.Error, action: str) -> StoreError:
        """A user-facing StoreError for an sqlite3 error raised while doing ``action``."""
        name = getattr(e, "sqlite_errorname", "") or ""
        msg = str(e)
        low = msg.lower()
        if name.startswith(("SQLITE_BUSY", "SQLITE_LOCKED")) or "locked" in low or "busy" in low:
            return self._err(f"store is locked by another process (gave up after {self.busy_timeout:g} s waiting "
                             f"to {action}); wait for the other flickctl run or use a different store")
        if name == "SQLITE_NOTADB" or "not a database" in low:
            return self._err("not a flickctl trial store (file is not a database)")
        if name.startswith("SQLITE_CORRUPT") or "malformed" in low:
            return self._err(f"store is corrupt ({msg})")
        if name.startswith("SQLITE_READONLY") or "readonly" in low or "read-only" in low:
            return self._err(f"cannot {action}: the store or its folder is read-only ({msg})")
        if name.startswith("SQLITE_CANTOPEN") or "unable to open" in low:
            return self._err(f"cannot open the store ({msg}); check that the folder exists and is writable")
        if name.startswith("SQLITE_FULL") or "disk is full" in low:
            return self._err(f"cannot {action}: disk full ({msg})")
        if name.startswith("SQLITE_IOERR") or "i/o error" in low:
            return self._err(f"cannot {action}: disk I/O error ({msg})")
        if isinstance(e, sqlite3.ProgrammingError) and "closed" in low:
            return self._err("store is closed")
        return self._err(f"cannot {action}: {msg}")

    @contextmanager
    def _guard(self, action: str) -> Iterator[None]:
        if self._db is None:
            raise self._err("store is closed")
        try:
            yield
        except sqlite3.Error as e:
            raise self._map(e, action) from None

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """One write transaction (BEGIN IMMEDIATE ... COMMIT); rolled back on any exception."""
        conn = self._conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            yield conn
            conn.execute("COMMIT")
        except BaseException:
            if conn.in_transaction:
                try:
                    conn.execute("ROLLBACK")
                except sqlite3.Error:
                    pass
            raise

    def _writable(self, action: str) -> None:
        if self._db is None:
            raise self._err("store is closed")
        if self.readonly:
            raise self._err(f"cannot {action}: the store was opened read-only")

    def _require_campaign(self, campaign_id: str) -> sqlite3.Row | tuple:
        row = self._conn.execute("SELECT * FROM campaigns WHERE campaign_id = ?", (campaign_id,)).fetchone()
        if row is None:
            newest = [r[0] for r in self._conn.execute(
                "SELECT campaign_id FROM campaigns ORDER BY created_at DESC, campaign_id DESC LIMIT ?",
                (_NEWEST_IDS_IN_ERRORS,))]
            hint = ("newest: " + ", ".join(newest)) if newest else "the store has no campaigns"
            raise self._err(f"unknown campaign {campaign_id!r} ({hint})", field="campaign_id")
        return row

    def _rows(self, sql: str, args: tuple = ()) -> list[dict]:
        cur = self._conn.execute(sql, args)
        cols = [d[0] for d in cur.description]
        return [dict(zip(cols, r, strict=True)) for r in cur.fetchall()]

    # ----------------------------------------------------------------------------------------------- API

    def create_campaign(self, *, name: str, campaign_file: str | os.PathLike | None, campaign_yaml: str | None,
                        profile_path: str | os.PathLike | None, profile_hash: str | None, model_hash: str | None,
                        code_version: str | None, backend: str | None, base_seed: int | None,
                        planned: list[dict], snapshot: dict | None = None) -> str:
        """Store a new campaign and its plan in one transaction; returns its id (``c-YYYYMMDD-HHMMSS-xxxx``, UTC).
        ``snapshot``: what the campaign was planned with (JSON-ready), stored with it (see :meth:`snapshot`)."""
        self._writable("create a campaign")
        rows = []
        seen: set[int] = set()
        for k, p in enumerate(planned):
            if not isinstance(p, dict) or "trial_index" not in p:
                raise self._err(f"planned trial #{k} has no trial_index", field="planned")
            idx = p["trial_index"]
            if isinstance(idx, bool) or not isinstance(idx, int):
                raise self._err(f"planned trial #{k}: trial_index {idx!r} is not an integer", field="planned")
            if idx in seen:
                raise self._err(f"trial_index {idx} is planned twice", field="planned")
            seen.add(idx)
            try:
                target = None if p.get("target") is None else _dumps(p["target"])
            except (TypeError, ValueError) as e:
                raise self._err(f"planned trial {idx}: target is not JSON serialisable ({e})",
                                field="planned") from None
            rows.append((idx, p.get("cell_index"), p.get("object"), target, p.get("seed")))
        campaign_hash = (hashlib.sha256(campaign_yaml.encode("utf-8")).hexdigest() if campaign_yaml is not None
                         else None)
        with self._guard("create a campaign"), self._write() as conn:
            created = _now()
            for _ in range(20):
                cid = f"c-{created:%Y%m%d-%H%M%S}-{secrets.token_hex(2)}"
                if conn.execute("SELECT 1 FROM campaigns WHERE campaign_id = ?", (cid,)).fetchone() is None:
                    break
            else:  # pragma: no cover - 20 collisions of a 16-bit suffix within one second
                raise self._err("could not find a free campaign id; try again")
            conn.execute(
                "INSERT INTO campaigns (campaign_id, name, campaign_file, campaign_yaml, campaign_hash, profile_path,"
                " profile_hash, model_hash, code_version, backend, base_seed, status, planned_trials, created_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 'running', ?, ?)",
                (cid, name, None if campaign_file is None else str(campaign_file), campaign_yaml, campaign_hash,
                 None if profile_path is None else str(profile_path), profile_hash, model_hash, code_version,
                 backend, base_seed, len(rows), _iso(created)))
            if self._has("plan_runs"):
                conn.executemany(
                    "INSERT INTO plan_runs (campaign_id, first_index, count, cell_index, object, target, first_seed)"
                    " VALUES (?, ?, ?, ?, ?, ?, ?)", [(cid, *r) for r in _runs(rows)])
            else:  # a store of an older format, opened by a process that could not migrate it
                conn.executemany(
                    "INSERT INTO planned_trials (campaign_id, trial_index, cell_index, object, target, seed)"
                    " VALUES (?, ?, ?, ?, ?, ?)", [(cid, *r) for r in rows])
            if snapshot is not None:
                self._insert_snapshot(conn, cid, snapshot)
            self._set_owner(conn, cid)
        return cid

    # ------------------------------------------------------------------------- campaign snapshots (format 2)

    def _insert_snapshot(self, conn: sqlite3.Connection, campaign_id: str, snapshot: dict) -> None:
        try:
            text = _dumps(snapshot)
        except (TypeError, ValueError) as e:
            raise self._err(f"campaign snapshot is not JSON serialisable ({e})", field="snapshot") from None
        conn.execute("INSERT INTO campaign_snapshots (campaign_id, snapshot) VALUES (?, ?)", (campaign_id, text))

    def snapshot(self, campaign_id: str) -> dict | None:
        """What the campaign was planned with (as given to :meth:`create_campaign`), or None for a campaign stored
        without one (by a flickctl before store format 2)."""
        with self._guard("read the campaign snapshot"):
            self._require_campaign(campaign_id)
            if not self._has("campaign_snapshots"):
                return None
            row = self._conn.execute("SELECT snapshot FROM campaign_snapshots WHERE campaign_id = ?",
                                     (campaign_id,)).fetchone()
        if row is None:
            return None
        try:
            return json.loads(row[0])
        except ValueError:
            raise self._err(f"corrupt store: the snapshot of campaign {campaign_id} is not JSON",
                            field="campaign_snapshots") from None

    def missing_trials(self, campaign_id: str) -> list[dict]:
        """The planned trials not yet recorded, ordered by trial_index: {trial_index, cell_index, object, target,
        seed}."""
        return self._plan_rows(campaign_id, only_missing=True)

    def planned_trials(self, campaign_id: str) -> list[dict]:
        """The whole plan, ordered by trial_index."""
        return self._plan_rows(campaign_id, only_missing=False)

    def _plan_rows(self, campaign_id: str, *, only_missing: bool) -> list[dict]:
        with self._guard("read the plan"):
            self._require_campaign(campaign_id)
            rows = {r["trial_index"]: r for r in self._rows(
                "SELECT trial_index, cell_index, object, target, seed FROM planned_trials WHERE campaign_id = ?",
                (campaign_id,))}
            if self._has("plan_runs"):
                for run in self._rows("SELECT * FROM plan_runs WHERE campaign_id = ?", (campaign_id,)):
                    for k in range(run["count"]):
                        idx = run["first_index"] + k
                        rows.setdefault(idx, {"trial_index": idx, "cell_index": run["cell_index"],
                                              "object": run["object"], "target": run["target"],
                                              "seed": None if run["first_seed"] is None else run["first_seed"] + k})
            if only_missing:
                done = {r[0] for r in self._conn.execute("SELECT trial_index FROM trials WHERE campaign_id = ?",
                                                         (campaign_id,))}
                rows = {k: v for k, v in rows.items() if k not in done}
        out = [rows[k] for k in sorted(rows)]
        for r in out:
            r["target"] = _loads(r["target"])
        return out

    def _planned_row(self, conn: sqlite3.Connection, campaign_id: str, idx: int) -> tuple | None:
        """(cell_index, object, target JSON, seed) of a planned trial, from its row or from its run (whose row is
        then written, inside the caller's transaction)."""
        plan = conn.execute("SELECT cell_index, object, target, seed FROM planned_trials"
                            " WHERE campaign_id = ? AND trial_index = ?", (campaign_id, idx)).fetchone()
        if plan is not None or not self._has("plan_runs"):
            return plan
        run = conn.execute("SELECT first_index, cell_index, object, target, first_seed FROM plan_runs"
                           " WHERE campaign_id = ? AND first_index <= ? AND ? < first_index + count",
                           (campaign_id, idx, idx)).fetchone()
        if run is None:
            return None
        plan = (run[1], run[2], run[3], None if run[4] is None else run[4] + idx - run[0])
        conn.execute("INSERT INTO planned_trials (campaign_id, trial_index, cell_index, object, target, seed)"
                     " VALUES (?, ?, ?, ?, ?, ?)", (campaign_id, idx, *plan))
        return plan

    def record_trial(self, campaign_id: str, planned_trial: dict, result: dict, wall_time_s: float, *,
                     started_at: str | None = None, residual: dict | None = None) -> bool:
        """Commit one finished trial in its own transaction. True if inserted, False if it was already recorded
        (the stored result is kept). The trial must be in the campaign's plan and agree with it. ``residual``
        ({cell, object, model_hash, observation}): what the trial taught its object's residuals, stored in the same
        transaction (only with a trial that is inserted: a re-run counts nothing twice)."""
        self._writable("record a trial")
        idx = planned_trial.get("trial_index") if isinstance(planned_trial, dict) else None
        if isinstance(idx, bool) or not isinstance(idx, int):
            raise self._err(f"planned trial has no integer trial_index ({idx!r})", field="trial_index")
        try:
            result_json = _dumps(result)
        except (TypeError, ValueError) as e:
            raise self._err(f"trial {idx}: result is not JSON serialisable ({e})", field="result") from None
        outcome = result.get("outcome") if isinstance(result, dict) else None
        if isinstance(outcome, dict):
            outcome = outcome.get("outcome")
        elif dataclasses.is_dataclass(outcome) and not isinstance(outcome, type):
            outcome = getattr(outcome, "outcome", None)
        if outcome is not None and not isinstance(outcome, str):
            outcome = str(outcome)
        finished = _now()
        wall = float(wall_time_s) if wall_time_s is not None else None
        if started_at is None and wall is not None and math.isfinite(wall) and wall >= 0:
            started_at = _iso(finished - timedelta(seconds=wall))
        with self._guard("record a trial"), self._write() as conn:
            plan = self._planned_row(conn, campaign_id, idx)
            if plan is None:
                self._require_campaign(campaign_id)
                raise self._err(f"trial {idx} is not in the plan of campaign {campaign_id}", field="trial_index")
            stored = dict(zip(_PLANNED_FIELDS, plan, strict=True))
            stored["target"] = _loads(stored["target"])
            for f in _PLANNED_FIELDS:
                if f in planned_trial:
                    given = planned_trial[f]
                    if f == "target" and given is not None:
                        given = json.loads(_dumps(given))
                    if not _same(given, stored[f]):
                        raise self._err(f"trial {idx}: {f} {given!r} does not match the stored plan "
                                        f"({stored[f]!r}) of campaign {campaign_id}", field=f)
            cur = conn.execute(
                "INSERT INTO trials (campaign_id, trial_index, cell_index, object, target, seed, status, outcome,"
                " result, started_at, finished_at, wall_time_s) VALUES (?, ?, ?, ?, ?, ?, 'done', ?, ?, ?, ?, ?)"
                " ON CONFLICT (campaign_id, trial_index) DO NOTHING",
                (campaign_id, idx, stored["cell_index"], stored["object"], plan[2], stored["seed"], outcome,
                 result_json, started_at, _iso(finished), wall))
            inserted = cur.rowcount == 1
            if inserted and residual is not None:
                self._put_residual(conn, campaign_id, idx, residual)
        return inserted

    # ------------------------------------------------------------------ residual observations (format 4, issue 17)

    def _put_residual(self, conn: sqlite3.Connection, campaign_id: str, trial_index: int, residual: dict) -> None:
        """Insert (or, for a trial observed before, replace in its place in the order) one trial's observation."""
        try:
            text = _dumps(residual["observation"])
        except (KeyError, TypeError, ValueError) as e:
            raise self._err(f"trial {trial_index}: residual observation is not JSON serialisable ({e})",
                            field="residual") from None
        key = (residual["cell"], residual["object"])
        # one upsert (SQLite >= 3.24): a new trial goes last in its object's order (seq), one observed before keeps
        # its place and takes the new observation. VALUES, not SELECT, so that ON CONFLICT parses as the upsert
        conn.execute("INSERT INTO residual_observations (cell, object, campaign_id, trial_index, seq, model_hash,"
                     " observation, recorded_at) VALUES (?, ?, ?, ?, (SELECT coalesce(max(seq), -1) + 1 FROM"
                     " residual_observations WHERE cell = ? AND object = ?), ?, ?, ?)"
                     " ON CONFLICT (cell, object, campaign_id, trial_index) DO UPDATE SET"
                     " observation = excluded.observation, model_hash = excluded.model_hash,"
                     " recorded_at = excluded.recorded_at",
                     (*key, campaign_id, trial_index, *key, residual.get("model_hash"), text, _iso(_now())))

    def set_residual(self, campaign_id: str, trial_index: int, residual: dict) -> None:
        """Record (or replace) what a finished trial taught its object's residuals, in its own transaction."""
        self._writable("record a residual observation")
        with self._guard("record a residual observation"), self._write() as conn:
            if conn.execute("SELECT 1 FROM trials WHERE campaign_id = ? AND trial_index = ?",
                            (campaign_id, trial_index)).fetchone() is None:
                self._require_campaign(campaign_id)
                raise self._err(f"campaign {campaign_id} has no finished trial {trial_index}", field="trial_index")
            self._put_residual(conn, campaign_id, trial_index, residual)

    def residual_observations(self, cell: str, obj: str | None = None) -> list[dict]:
        """The residual observations of a cell (of one object), in the order they were recorded: {cell, object,
        campaign_id, trial_index, seq, model_hash, observation, recorded_at}; [] for a store before format 4."""
        with self._guard("read the residual observations"):
            if not self._has("residual_observations"):
                return []
            where, args = ("", (cell,)) if obj is None else (" AND object = ?", (cell, obj))
            rows = self._rows(f"SELECT * FROM residual_observations WHERE cell = ?{where} ORDER BY object, seq", args)
        for r in rows:
            r["observation"] = _loads(r["observation"])
        return rows

    def reset_residuals(self, cell: str, obj: str) -> int:
        """Forget an object's residual observations on a cell (the trials stay); returns how many were dropped."""
        self._writable("reset an object's residuals")
        with self._guard("reset an object's residuals"), self._write() as conn:
            if not self._has("residual_observations"):
                return 0
            cur = conn.execute("DELETE FROM residual_observations WHERE cell = ? AND object = ?", (cell, obj))
        return int(cur.rowcount)

    def update_landing(self, campaign_id: str, trial_index: int, fields: dict, *, source: str,
                       replace: bool = False, residual=None) -> dict:
        """Merge a landing measured after the trial (operator, Tracker) into a stored result; returns the result.

        Nothing is lost: the result as the run recorded it and every measurement stay in the measurement history
        (:meth:`measurements`). A trial whose landing was measured before is refused unless ``replace``."""
        self._writable("update a trial")
        if not isinstance(source, str) or not source or source == RUN_SOURCE:
            raise self._err(f"a measurement needs a source other than {RUN_SOURCE!r} (got {source!r})",
                            field="source")
        with self._guard("update a trial"), self._write() as conn:
            row = conn.execute("SELECT result, finished_at FROM trials WHERE campaign_id = ? AND trial_index = ?",
                               (campaign_id, trial_index)).fetchone()
            if row is None:
                self._require_campaign(campaign_id)
                raise self._err(f"campaign {campaign_id} has no finished trial {trial_index}", field="trial_index")
            old = _loads(row[0])
            history = conn.execute("SELECT seq, source, measured_at FROM measurements"
                                   " WHERE campaign_id = ? AND trial_index = ? ORDER BY seq",
                                   (campaign_id, trial_index)).fetchall()
            before = [h for h in history if h[1] != RUN_SOURCE]
            legacy = isinstance(old, dict) and old.get("landing_source") and not before
            if (before or legacy) and not replace:
                src, when = (before[-1][1], before[-1][2]) if before else (old["landing_source"], "an earlier run")
                raise self._err(f"trial {trial_index} of campaign {campaign_id} was measured already ({src}, "
                                f"{when}); give --replace to replace it (the earlier measurement is kept)",
                                field="trial_index")
            now = _iso(_now())
            seq = history[-1][0] + 1 if history else 0
            if not history:  # the first measurement: keep the result as the run recorded it
                conn.execute("INSERT INTO measurements (campaign_id, trial_index, seq, measured_at, source, result)"
                             " VALUES (?, ?, ?, ?, ?, ?)",
                             (campaign_id, trial_index, seq, row[1],
                              old.get("landing_source") if legacy else RUN_SOURCE, row[0]))
                seq += 1
            result = {**old, **fields}
            text = _dumps(result)
            conn.execute("UPDATE trials SET result = ?, outcome = ? WHERE campaign_id = ? AND trial_index = ?",
                         (text, result.get("outcome"), campaign_id, trial_index))
            conn.execute("INSERT INTO measurements (campaign_id, trial_index, seq, measured_at, source, result)"
                         " VALUES (?, ?, ?, ?, ?, ?)", (campaign_id, trial_index, seq, now, source, text))
            # what the measured landing teaches the object's residuals (replacing the operator's bound), in the same
            # transaction: ``residual(result)`` -> {cell, object, model_hash, observation} or None
            obs = None if residual is None else residual(result)
            if obs is not None:
                self._put_residual(conn, campaign_id, trial_index, obs)
        return result

    def measurements(self, campaign_id: str, trial_index: int | None = None) -> list[dict]:
        """The measurement history (oldest first per trial): {trial_index, seq, measured_at, source, result}. The
        first row of a trial is the result as the run recorded it (source 'run'); the last is the current one."""
        with self._guard("read the measurement history"):
            self._require_campaign(campaign_id)
            if not self._has("measurements"):
                return []
            where, args = ("", (campaign_id,)) if trial_index is None else (" AND trial_index = ?",
                                                                            (campaign_id, trial_index))
            rows = self._rows("SELECT trial_index, seq, measured_at, source, result FROM measurements"
                              f" WHERE campaign_id = ?{where} ORDER BY trial_index, seq", args)
        for r in rows:
            r["result"] = _loads(r["result"])
        return rows

    def trials(self, campaign_id: str) -> list[dict]:
        """The recorded trials, ordered by trial_index, with ``target`` and ``result`` decoded."""
        with self._guard("read trials"):
            self._require_campaign(campaign_id)
            rows = self._rows("SELECT * FROM trials WHERE campaign_id = ? ORDER BY trial_index", (campaign_id,))
        for r in rows:
            r["target"] = _loads(r["target"])
            r["result"] = _loads(r["result"])
        return rows

    def campaign(self, campaign_id: str) -> dict:
        """All campaign columns plus ``planned_trials``/``finished_trials``/``missing_trials`` counts
        (``planned``/``finished`` are aliases)."""
        with self._guard("read the campaign"):
            self._require_campaign(campaign_id)
            row = self._rows(
                "SELECT c.*, c.planned_trials AS n_planned,"  # the plan's size (its rows may be compact runs)
                " (SELECT count(*) FROM trials t WHERE t.campaign_id = c.campaign_id) AS n_finished"
                " FROM campaigns c WHERE c.campaign_id = ?", (campaign_id,))[0]
        row["planned_trials"] = row.pop("n_planned")
        row["finished_trials"] = row.pop("n_finished")
        row["missing_trials"] = row["planned_trials"] - row["finished_trials"]
        row["planned"] = row["planned_trials"]
        row["finished"] = row["finished_trials"]
        return row

    def campaigns(self) -> list[dict]:
        """Every campaign, newest first: campaign_id, name, campaign_file, status, planned_trials, finished_trials,
        created_at."""
        with self._guard("list campaigns"):
            return self._rows(
                "SELECT c.campaign_id, c.name, c.campaign_file, c.status, c.planned_trials,"
                " (SELECT count(*) FROM trials t WHERE t.campaign_id = c.campaign_id) AS finished_trials, c.created_at"
                " FROM campaigns c ORDER BY c.created_at DESC, c.campaign_id DESC")

    def set_status(self, campaign_id: str, status: str, error: str | None = None) -> None:
        """'running' (clears finished_at and error, e.g. on resume), 'finished', 'interrupted' or 'failed' (stamp
        finished_at; ``error``: what ended the run, kept in the campaign's ``error`` column)."""
        self._writable("set a campaign's status")
        if status not in CAMPAIGN_STATUSES:
            raise self._err(f"unknown campaign status {status!r} (expected one of {', '.join(CAMPAIGN_STATUSES)})",
                            field="status")
        finished_at = None if status == "running" else _iso(_now())
        with self._guard("set a campaign's status"), self._write() as conn:
            self._require_campaign(campaign_id)
            conn.execute("UPDATE campaigns SET status = ?, finished_at = ?, error = ? WHERE campaign_id = ?",
                         (status, finished_at, error, campaign_id))
            if status == "running":
                self._set_owner(conn, campaign_id)

    # ----------------------------------------------------------------------------- owners, ids, deletion

    def _set_owner(self, conn: sqlite3.Connection, campaign_id: str) -> None:
        """This process owns the campaign now (inside the caller's write transaction)."""
        import socket

        conn.execute(_SCHEMA_OWNERS)
        conn.execute("INSERT INTO campaign_owners (campaign_id, pid, host, proc_start, since) VALUES (?, ?, ?, ?, ?)"
                     " ON CONFLICT (campaign_id) DO UPDATE SET pid = excluded.pid, host = excluded.host,"
                     " proc_start = excluded.proc_start, since = excluded.since",
                     (campaign_id, os.getpid(), socket.gethostname(), _proc_start(os.getpid()), _iso(_now())))

    def owners(self) -> dict[str, dict]:
        """campaign_id -> {pid, host, proc_start, since} for the campaigns whose process is recorded."""
        with self._guard("read the campaign owners"):
            if not self._has("campaign_owners"):
                return {}
            return {r.pop("campaign_id"): r for r in self._rows("SELECT * FROM campaign_owners")}

    def live_status(self, row: dict, owners: dict[str, dict] | None = None) -> str:
        """A campaign's status as it is now: a ``running`` one whose owner process is gone is ``interrupted``."""
        status = str(row.get("status"))
        if status != "running":
            return status
        own = (self.owners() if owners is None else owners).get(row["campaign_id"])
        if own is not None and owner_alive(own["pid"], own["host"], own["proc_start"]) is False:
            return "interrupted"
        return status

    def campaigns_live(self) -> list[dict]:
        """:meth:`campaigns` with each status as it is now (see :meth:`live_status`) and the owner's pid/host."""
        rows = self.campaigns()
        owners = self.owners()
        for r in rows:
            r["status"] = self.live_status(r, owners)
            own = owners.get(r["campaign_id"])
            r["pid"] = own["pid"] if own else None
            r["host"] = own["host"] if own else None
        return rows

    def resolve_id(self, given: str) -> str:
        """A campaign id from the whole id or a prefix of it that only one campaign has (as git takes commits)."""
        with self._guard("find the campaign"):
            if self._conn.execute("SELECT 1 FROM campaigns WHERE campaign_id = ?", (given,)).fetchone():
                return given
            like = given.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"
            hits = [r[0] for r in self._conn.execute(
                "SELECT campaign_id FROM campaigns WHERE campaign_id LIKE ? ESCAPE '\\' ORDER BY campaign_id",
                (like,))]
            if len(hits) == 1 and given:
                return hits[0]
            if len(hits) > 1 and given:
                shown = ", ".join(hits[:_NEWEST_IDS_IN_ERRORS]) + (", ..." if len(hits) > _NEWEST_IDS_IN_ERRORS else "")
                raise self._err(f"{given!r} is the start of {len(hits)} campaign ids ({shown}); give more of it",
                                field="campaign_id")
            self._require_campaign(given)  # raises: unknown, with the newest ids
        return given

    def delete_campaign(self, campaign_id: str) -> int:
        """Delete a campaign with its plan, trials and everything stored with it; returns the trials deleted. A
        campaign whose owner process is alive on this host is refused (stop it first)."""
        self._writable("delete a campaign")
        with self._guard("delete a campaign"):
            self._require_campaign(campaign_id)
            status = self._conn.execute("SELECT status FROM campaigns WHERE campaign_id = ?",
                                        (campaign_id,)).fetchone()[0]
            own = self.owners().get(campaign_id)
            if status == "running" and own is not None and owner_alive(own["pid"], own["host"],
                                                                             own["proc_start"]):
                raise self._err(f"campaign {campaign_id} is running (process {own['pid']} on {own['host']}); "
                                "stop it first", field="campaign_id")
            with self._write() as conn:
                n = conn.execute("SELECT count(*) FROM trials WHERE campaign_id = ?", (campaign_id,)).fetchone()[0]
                conn.execute("DELETE FROM campaigns WHERE campaign_id = ?", (campaign_id,))
        return int(n)

    def close(self) -> None:
        if self._db is not None:
            try:
                self._conn.close()
            finally:
                self._conn = None

    def __enter__(self) -> TrialStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"TrialStore({str(self.path)!r}{', readonly' if self.readonly else ''})"
