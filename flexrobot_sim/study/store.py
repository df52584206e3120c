"""Durable study state: one SQLite database per study directory (WAL mode).

Every configuration's result, and every candidate's fatigue result, is committed in its own
transaction as soon as it arrives, so a kill at any moment loses at most the runs in flight.
The study's hash is stored once; --resume refuses a directory that holds a different study.
"""

import fcntl
import json
import os
import sqlite3
from pathlib import Path

from flexrobot_common.errors import UserError

DB_NAME = "study.sqlite"
LOCK_NAME = ".study.lock"
SCHEMA_VERSION = "1"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS configs (
    c INTEGER PRIMARY KEY,
    params TEXT NOT NULL,          -- JSON {dotted key: SI value}
    status TEXT NOT NULL,          -- 'ok', 'skipped' or 'error: ...'
    mass_kg REAL, J_osc_m REAL, t_task_s REAL,
    mcap TEXT,                     -- path of the run relative to the study directory
    points TEXT,                   -- JSON {critical point: material name}
    note TEXT,                     -- the eliminating constraint of a skipped configuration
    wall_s REAL
);
CREATE TABLE IF NOT EXISTS fatigue (
    c INTEGER PRIMARY KEY,
    status TEXT NOT NULL,          -- 'ok' or 'error: ...'
    lifetime_s REAL,               -- min over the points; inf when no point is damaged
    critical_point TEXT,
    points TEXT,                   -- JSON list of per-point results
    wall_s REAL
);
CREATE TABLE IF NOT EXISTS criteria (
    c INTEGER PRIMARY KEY,
    values_si TEXT NOT NULL        -- JSON {results column: SI value} of the run's quality criteria
);
CREATE TABLE IF NOT EXISTS load_cases (
    c INTEGER PRIMARY KEY,
    cases TEXT NOT NULL            -- JSON [{name, share, mcap, J_osc_m, t_task_s, criteria}] (several cases)
);
"""


class StudyStore:
    """The SQLite database of one study directory; use from one process (the runner's)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.con = sqlite3.connect(self.path, isolation_level=None, timeout=30.0)
        self.con.execute("PRAGMA journal_mode=WAL")
        self.con.execute("PRAGMA synchronous=NORMAL")   # WAL + NORMAL: a process kill loses nothing
        self.con.executescript(_SCHEMA)

    @classmethod
    def open(cls, out_dir: Path, spec_hash: str, canonical: dict, *, resume: bool) -> "StudyStore":
        """Create the study database in out_dir, or reopen it with resume=True (same study only)."""
        out_dir = Path(out_dir)
        lock = _lock(out_dir)
        db = out_dir / DB_NAME
        existed = db.exists()
        if existed and not resume:
            os.close(lock)
            raise UserError(f"{str(out_dir)!r} already holds a study ({DB_NAME}): pass --resume to "
                            f"continue it, or choose another -o")
        try:
            store = cls(db)
        except sqlite3.Error as exc:
            os.close(lock)
            raise UserError(f"cannot open the study database {str(db)!r}: {exc}") from None
        store._lock_fd = lock
        stored = store.get_meta("spec_hash")
        if stored is None:
            with store.transaction():
                store._set_meta("schema", SCHEMA_VERSION)
                store._set_meta("spec_hash", spec_hash)
                store._set_meta("spec", json.dumps(canonical, sort_keys=True))
        elif stored != spec_hash:
            old = json.loads(store.get_meta("spec") or "{}")
            store.close()
            raise UserError(f"--resume: {str(out_dir)!r} holds a different study "
                            f"({old.get('name', '?')!r}, hash {stored[:12]}, this one {spec_hash[:12]}); "
                            f"use another -o")
        return store

    def close(self) -> None:
        self.con.close()
        if getattr(self, "_lock_fd", None) is not None:
            os.close(self._lock_fd)      # releases the directory lock
            self._lock_fd = None

    def transaction(self):
        return _Transaction(self.con)

    # meta -----------------------------------------------------------------------------------
    def get_meta(self, key: str) -> str | None:
        row = self.con.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else row[0]

    def _set_meta(self, key: str, value: str) -> None:
        self.con.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, value))

    def set_meta(self, key: str, value: str) -> None:
        with self.transaction():
            self._set_meta(key, value)

    # configurations -------------------------------------------------------------------------
    def put_config(self, row: dict) -> None:
        """Commit one configuration's result (replacing an earlier one of the same c)."""
        with self.transaction():
            self.con.execute(
                "INSERT OR REPLACE INTO configs (c, params, status, mass_kg, J_osc_m, t_task_s, mcap, "
                "points, note, wall_s) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (int(row["c"]), json.dumps(row["params"], sort_keys=True), str(row["status"]),
                 row.get("mass_kg"), row.get("J_osc_m"), row.get("t_task_s"), row.get("mcap"),
                 json.dumps(row.get("point_materials") or {}, sort_keys=True), row.get("note"),
                 row.get("wall_s")))
            if row.get("criteria"):      # in the same transaction: a row never lacks its criteria
                self.con.execute("INSERT OR REPLACE INTO criteria (c, values_si) VALUES (?, ?)",
                                 (int(row["c"]), json.dumps(row["criteria"], sort_keys=True)))
            if row.get("cases"):         # a study of several load cases: each case's own values
                self.con.execute("INSERT OR REPLACE INTO load_cases (c, cases) VALUES (?, ?)",
                                 (int(row["c"]), json.dumps(row["cases"], sort_keys=True)))
            else:
                self.con.execute("DELETE FROM load_cases WHERE c = ?", (int(row["c"]),))

    def configs(self) -> dict[int, dict]:
        """Every committed configuration, by c, with its run criteria ({} where none were stored) and
        its load cases' own values ([] for a single-case study)."""
        out = {}
        cur = self.con.execute("SELECT configs.c, params, status, mass_kg, J_osc_m, t_task_s, mcap, points, "
                               "note, wall_s, criteria.values_si, load_cases.cases FROM configs LEFT JOIN criteria "
                               "ON criteria.c = configs.c LEFT JOIN load_cases ON load_cases.c = configs.c "
                               "ORDER BY configs.c")
        for c, params, status, mass, josc, ttask, mcap, points, note, wall, crit, cases in cur:
            out[c] = dict(c=c, params=json.loads(params), status=status, mass_kg=mass, J_osc_m=josc,
                          t_task_s=ttask, mcap=mcap, point_materials=json.loads(points or "{}"),
                          note=note, wall_s=wall, criteria=json.loads(crit) if crit else {},
                          cases=json.loads(cases) if cases else [])
        return out

    # fatigue of the candidates ---------------------------------------------------------------
    def put_fatigue(self, row: dict) -> None:
        with self.transaction():
            self.con.execute(
                "INSERT OR REPLACE INTO fatigue (c, status, lifetime_s, critical_point, points, wall_s) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (int(row["c"]), str(row["status"]), row.get("lifetime_s"), row.get("critical_point"),
                 json.dumps(row.get("points") or []), row.get("wall_s")))

    def fatigue(self) -> dict[int, dict]:
        out = {}
        cur = self.con.execute("SELECT c, status, lifetime_s, critical_point, points, wall_s FROM fatigue "
                               "ORDER BY c")
        for c, status, life, crit, points, wall in cur:
            out[c] = dict(c=c, status=status, lifetime_s=life, critical_point=crit,
                          points=json.loads(points or "[]"), wall_s=wall)
        return out


class _Transaction:
    """BEGIN IMMEDIATE ... COMMIT (ROLLBACK on error) on an autocommit connection."""

    def __init__(self, con: sqlite3.Connection):
        self.con = con

    def __enter__(self):
        self.con.execute("BEGIN IMMEDIATE")
        return self.con

    def __exit__(self, exc_type, exc, tb):
        self.con.execute("ROLLBACK" if exc_type else "COMMIT")
        return False


def _lock(out_dir: Path) -> int:
    """Hold an exclusive lock on out_dir/.study.lock: one study process per directory."""
    fd = os.open(out_dir / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise UserError(f"{str(out_dir)!r} is in use by another running study") from None
    return fd


def check_writable(out_dir: Path) -> Path:
    """Create out_dir (and runs/, figures/) or raise UserError naming why it cannot be written."""
    out_dir = Path(out_dir)
    try:
        for sub in ("", "runs", "figures"):
            (out_dir / sub).mkdir(parents=True, exist_ok=True)
        probe = out_dir / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UserError(f"output directory {str(out_dir)!r} is not writable: {exc.strerror or exc}") from None
    return out_dir


def read_spec(out_dir: Path) -> dict:
    """The canonical spec a study directory's database holds (meta 'spec'), opened read-only so a
    reader never writes or locks it; {} without a database or with an unreadable one."""
    db = Path(out_dir) / DB_NAME
    if not db.is_file():
        return {}
    try:
        con = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True)
        try:
            row = con.execute("SELECT value FROM meta WHERE key = 'spec'").fetchone()
        finally:
            con.close()
        return json.loads(row[0]) if row else {}
    except (sqlite3.Error, json.JSONDecodeError):
        return {}
