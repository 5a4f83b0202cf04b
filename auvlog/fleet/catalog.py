"""The mission catalogue: one DuckDB file, derived results as plain files beside it.

Every log is keyed by the SHA-256 of its bytes: adding it again is a no-op, a changed file
at the same path is a new *version*. Each derived result (ingested table, replay, thruster
fit, report) is keyed by ``(sha256, kind, config)``, ``config`` being the hash of what else
it depends on (mapping and vehicle file contents, options). Schema: docs/fleet.md.

>>> with Catalog("auvlog-catalog.duckdb") as cat:           # doctest: +SKIP
...     cat.add(["sample_logs/"])
...     cat.missions("duration_s > 300")
"""

from __future__ import annotations

import glob
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import duckdb
import pandas as pd

from auvlog.errors import first_line
from auvlog.fleet import DEFAULT_CATALOG
from auvlog.fleet.errors import CatalogError
from auvlog.provenance import sha256
from auvlog.vehicle import default_vehicle_path, load_vehicle

LOG_SUFFIXES = {".csv": "csv", ".mcap": "mcap", ".bin": "dataflash", ".tlog": "tlog"}
"""File suffix -> log format, for files found in folders and globs."""
KINDS = ("ingest", "replay", "fit", "report")
"""Derived results of a mission, in the order a batch computes them."""
RESULT_SUFFIX = {"ingest": ".parquet", "replay": ".parquet", "fit": ".parquet",
                 "report": ".html"}

SCHEMA = """
CREATE TABLE IF NOT EXISTS logs (
    sha256 VARCHAR PRIMARY KEY, path VARCHAR NOT NULL, name VARCHAR NOT NULL,
    format VARCHAR NOT NULL, size_bytes BIGINT NOT NULL, version INTEGER NOT NULL,
    current BOOLEAN NOT NULL, mapping_path VARCHAR, vehicle_path VARCHAR NOT NULL,
    vehicle VARCHAR NOT NULL, added_utc TIMESTAMP NOT NULL,
    start_utc TIMESTAMP, duration_s DOUBLE, distance_m DOUBLE, rows BIGINT, rate_hz DOUBLE,
    quality_problems INTEGER, quality VARCHAR);
CREATE TABLE IF NOT EXISTS results (
    sha256 VARCHAR NOT NULL, kind VARCHAR NOT NULL, config VARCHAR NOT NULL,
    status VARCHAR NOT NULL, path VARCHAR, error VARCHAR, summary VARCHAR,
    elapsed_s DOUBLE, finished_utc TIMESTAMP NOT NULL, PRIMARY KEY (sha256, kind, config));
CREATE TABLE IF NOT EXISTS thruster_estimates (
    sha256 VARCHAR NOT NULL, kind VARCHAR NOT NULL, config VARCHAR NOT NULL,
    thruster INTEGER NOT NULL, quantity VARCHAR NOT NULL, value DOUBLE,
    ci_lo DOUBLE, ci_hi DOUBLE, held BOOLEAN NOT NULL);
CREATE TABLE IF NOT EXISTS campaigns (
    campaign_id VARCHAR PRIMARY KEY, scenario VARCHAR NOT NULL, controllers VARCHAR NOT NULL,
    draws INTEGER NOT NULL, seed INTEGER NOT NULL, draws_per_task INTEGER NOT NULL,
    duration_s DOUBLE NOT NULL, ranges VARCHAR NOT NULL, status VARCHAR NOT NULL,
    path VARCHAR, html VARCHAR, created_utc TIMESTAMP NOT NULL, elapsed_s DOUBLE);
CREATE TABLE IF NOT EXISTS campaign_itae (
    campaign_id VARCHAR NOT NULL, chunk INTEGER NOT NULL, draw INTEGER NOT NULL,
    seed INTEGER NOT NULL, controller VARCHAR NOT NULL, itae_u DOUBLE, itae_psi DOUBLE,
    itae_theta DOUBLE, itae_z DOUBLE, lost_control_at_s DOUBLE, error VARCHAR);
CREATE OR REPLACE VIEW missions AS
WITH last AS (SELECT sha256, kind, arg_max(status, finished_utc) AS status
              FROM results GROUP BY sha256, kind)
SELECT l.sha256 AS mission_id, l.name, l.path, l.version, l.current, l.format, l.vehicle,
       l.start_utc, l.duration_s, l.distance_m, l.rows, l.rate_hz, l.quality_problems,
       l.quality, i.status AS ingest, r.status AS replay, f.status AS fit,
       p.status AS report, l.mapping_path, l.vehicle_path, l.size_bytes, l.added_utc
FROM logs l
LEFT JOIN last i ON i.sha256 = l.sha256 AND i.kind = 'ingest'
LEFT JOIN last r ON r.sha256 = l.sha256 AND r.kind = 'replay'
LEFT JOIN last f ON f.sha256 = l.sha256 AND f.kind = 'fit'
LEFT JOIN last p ON p.sha256 = l.sha256 AND p.kind = 'report';
"""


def utc_now() -> datetime:
    """Now, as a naive UTC datetime (the catalogue's TIMESTAMP convention)."""
    return datetime.now(UTC).replace(tzinfo=None)


def expand_paths(paths: list[str | Path]) -> list[Path]:
    """Log files named by ``paths``: files as given, folders searched recursively and globs
    expanded, both keeping files with a log suffix (:data:`LOG_SUFFIXES`). A path that
    matches nothing raises :class:`CatalogError`."""
    found: list[Path] = []
    for p in paths:
        text = str(p)
        if any(ch in text for ch in "*?["):
            hits = [Path(h) for h in sorted(glob.glob(text, recursive=True))]
            hits = [h for h in hits if h.is_file() and h.suffix.lower() in LOG_SUFFIXES]
        elif Path(text).is_dir():
            hits = sorted(h for h in Path(text).rglob("*")
                          if h.is_file() and h.suffix.lower() in LOG_SUFFIXES)
        elif Path(text).is_file():
            hits = [Path(text)]
        else:
            raise CatalogError("no such file or folder", path=text)
        if not hits:
            raise CatalogError("no log files (.csv, .mcap, .bin, .tlog) found", path=text)
        found.extend(hits)
    unique = dict.fromkeys(h.resolve() for h in found)
    return list(unique)


@dataclass
class AddResult:
    """What :meth:`Catalog.add` did: new missions (new files or new versions) and unchanged."""

    added: list[dict[str, Any]] = field(default_factory=list)
    unchanged: list[str] = field(default_factory=list)


class Catalog:
    """An open catalogue (a DuckDB file); use as a context manager. Only one process
    writes it: batch workers return results to the client, which records them."""

    def __init__(self, path: str | Path = DEFAULT_CATALOG, *, create: bool = True) -> None:
        self.path = Path(path)
        if not create and not self.path.exists():
            raise CatalogError("no catalogue here (create one with `auvlog catalog add`)",
                               path=self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.con = duckdb.connect(str(self.path))
            # the catalogue never reads other files through SQL: none may (see --where)
            self.con.execute("SET enable_external_access = false")
            self.con.execute(SCHEMA)
        except duckdb.Error as err:
            raise CatalogError(f"not a usable DuckDB catalogue ({first_line(err)})",
                               path=self.path) from None
        self.results_dir = self.path.with_name(self.path.stem + ".results")

    def __enter__(self) -> Catalog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the DuckDB connection."""
        self.con.close()

    # ------------------------------------------------------------------ missions
    def add(self, paths: list[str | Path], *, mapping: str | Path | None = None,
            vehicle: str | Path | None = None) -> AddResult:
        """Register the logs named by ``paths`` (files, folders, globs).

        ``mapping``: one mapping for all of them; default ``<stem>.map.toml`` beside each log
        (none if absent). ``vehicle``: the vehicle file of these missions; default a
        ``vehicle.toml`` in the log's folder, else the bundled AUV-R. The summary columns
        (start, duration, distance, quality) are filled when the mission is ingested.
        """
        files = expand_paths(paths)
        if mapping is not None and not Path(mapping).is_file():
            raise CatalogError("mapping file not found", path=mapping, field="--map")
        vehicles: dict[Path, tuple[str, str]] = {}
        out = AddResult()
        rows = []
        for f in files:
            digest = sha256(f)
            if self.con.execute("SELECT 1 FROM logs WHERE sha256 = ?", [digest]).fetchone():
                out.unchanged.append(str(f))
                continue
            veh_path = Path(vehicle) if vehicle is not None else (
                f.parent / "vehicle.toml" if (f.parent / "vehicle.toml").is_file()
                else default_vehicle_path())
            if veh_path not in vehicles:
                vehicles[veh_path] = (str(veh_path.resolve()), load_vehicle(veh_path).name)
            map_path = Path(mapping) if mapping is not None else f.with_name(f.stem + ".map.toml")
            rows.append({
                "sha256": digest, "path": str(f), "name": f.stem,
                "format": LOG_SUFFIXES.get(f.suffix.lower(), "csv"),
                "size_bytes": f.stat().st_size,
                "mapping_path": str(map_path.resolve()) if map_path.is_file() else None,
                "vehicle_path": vehicles[veh_path][0], "vehicle": vehicles[veh_path][1],
            })
        now = utc_now()
        self.con.execute("BEGIN")
        try:
            for r in rows:
                prev = self.con.execute("SELECT count(*) FROM logs WHERE path = ?",
                                        [r["path"]]).fetchone()
                version = int(prev[0]) + 1 if prev else 1
                self.con.execute("UPDATE logs SET current = false WHERE path = ?", [r["path"]])
                self.con.execute(
                    "INSERT INTO logs (sha256, path, name, format, size_bytes, version, current,"
                    " mapping_path, vehicle_path, vehicle, added_utc) "
                    "VALUES (?, ?, ?, ?, ?, ?, true, ?, ?, ?, ?)",
                    [r["sha256"], r["path"], r["name"], r["format"], r["size_bytes"], version,
                     r["mapping_path"], r["vehicle_path"], r["vehicle"], now])
                out.added.append({**r, "version": version})
            self.con.execute("COMMIT")
        except BaseException:
            self.con.execute("ROLLBACK")
            raise
        return out

    def missions(self, where: str | None = None) -> pd.DataFrame:
        """The ``missions`` view (docs/fleet.md) by start time, optionally filtered by a SQL
        ``where`` expression over its columns (checked by :func:`check_where`)."""
        order = " ORDER BY start_utc NULLS LAST, path, version"
        if where is None:
            return self.con.execute("SELECT * FROM missions" + order).df()
        sql = check_where(self.con, where)
        try:
            return self.con.execute(sql + order).df()
        except duckdb.Error as err:
            raise CatalogError(first_line(err), field="--where") from None

    def mission(self, key: str) -> dict[str, Any]:
        """One mission by its id (any unique prefix of the SHA-256) or its name (the latest
        version), with every result recorded for it."""
        rows = self.con.execute(
            "SELECT * FROM missions WHERE starts_with(mission_id, ?) OR (name = ? AND current)",
            [key.lower(), key]).df()
        if len(rows) != 1:
            what = "no mission" if rows.empty else f"{len(rows)} missions"
            raise CatalogError(f"{what} with this id prefix or name", field=key)
        m = _jsonable(rows.iloc[0].to_dict())
        res = self.con.execute(
            "SELECT kind, config, status, path, error, summary, elapsed_s, finished_utc "
            "FROM results WHERE sha256 = ? ORDER BY finished_utc", [m["mission_id"]]).df()
        m["results"] = [
            {**_jsonable(r), "summary": json.loads(r["summary"]) if r["summary"] else None}
            for r in res.to_dict("records")]
        return m

    def results(self, kind: str) -> pd.DataFrame:
        """Every recorded result of ``kind``: sha256, config, status, path, error."""
        return self.con.execute("SELECT sha256, config, status, path, error FROM results "
                                "WHERE kind = ?", [kind]).df()

    def result_path(self, relative: str) -> Path:
        """Absolute path of a result file recorded relative to the results folder."""
        return self.results_dir / relative

    # ------------------------------------------------------------------ recording
    def record(self, sha: str, kind: str, config: str, *, status: str, path: str | None,
               error: str | None, summary: dict[str, Any] | None, elapsed_s: float) -> None:
        """Record one result (replacing an earlier one of the same key), in one transaction:
        the result row, the mission summary (ingest) and per-thruster estimates."""
        self.con.execute("BEGIN")
        try:
            self.con.execute("DELETE FROM results WHERE sha256 = ? AND kind = ? AND config = ?",
                             [sha, kind, config])
            self.con.execute(
                "INSERT INTO results VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [sha, kind, config, status, path, error,
                 None if summary is None else json.dumps(summary, default=float), elapsed_s,
                 utc_now()])
            self.con.execute("DELETE FROM thruster_estimates WHERE sha256 = ? AND kind = ? "
                             "AND config = ?", [sha, kind, config])
            if status == "ok" and summary:
                if kind == "ingest":
                    m = summary["mission"]
                    self.con.execute(
                        "UPDATE logs SET start_utc = ?, duration_s = ?, distance_m = ?, rows = ?,"
                        " rate_hz = ?, quality_problems = ?, quality = ? WHERE sha256 = ?",
                        [m["start_utc"], m["duration_s"], m["distance_m"], m["rows"],
                         m["rate_hz"], m["quality_problems"], m["quality"], sha])
                est = summary.get("estimates", [])
                if est:
                    self.con.executemany(
                        "INSERT INTO thruster_estimates VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                        [[sha, kind, config, e["thruster"], e["quantity"], e["value"],
                          e["ci_lo"], e["ci_hi"], e["held"]] for e in est])
            self.con.execute("COMMIT")
        except BaseException:
            self.con.execute("ROLLBACK")
            raise

    def estimates(self, vehicle: str) -> pd.DataFrame:
        """Per-thruster estimates of the current version of every mission of ``vehicle``
        (latest config of each kind), with the mission's name and start, by start time."""
        return self.con.execute(
            """
            WITH latest AS (
                SELECT sha256, kind, arg_max(config, finished_utc) AS config FROM results
                WHERE status = 'ok' GROUP BY sha256, kind)
            SELECT l.sha256 AS mission_id, l.name, l.start_utc, e.thruster, e.quantity,
                   e.value, e.ci_lo, e.ci_hi, e.held
            FROM thruster_estimates e
            JOIN latest USING (sha256, kind, config)
            JOIN logs l USING (sha256)
            WHERE l.vehicle = ? AND l.current
            ORDER BY l.start_utc NULLS LAST, l.path, e.thruster, e.quantity
            """, [vehicle]).df()

    def vehicles(self) -> list[str]:
        """Vehicle names in the catalogue."""
        return [r[0] for r in self.con.execute("SELECT DISTINCT vehicle FROM logs ORDER BY 1")
                .fetchall()]


DENIED_FUNCTIONS = frozenset({"getenv", "current_setting", "nextval", "currval", "setseed",
                              "query", "query_table", "txid_current"})
"""Scalar functions a ``--where`` may not call (they read settings or state)."""


def _strip(tree: Any) -> Any:
    if isinstance(tree, dict):
        return {k: _strip(v) for k, v in tree.items() if not k.startswith("query_location")}
    if isinstance(tree, list):
        return [_strip(v) for v in tree]
    return tree


def _walk(tree: Any) -> Iterator[dict[str, Any]]:
    if isinstance(tree, dict):
        yield tree
        for v in tree.values():
            yield from _walk(v)
    elif isinstance(tree, list):
        for v in tree:
            yield from _walk(v)


def check_where(con: duckdb.DuckDBPyConnection, where: str) -> str:
    """``SELECT * FROM missions WHERE (<where>)``, once ``where`` is known to be one
    expression over the view's columns; else :class:`CatalogError`.

    DuckDB parses the statement (``json_serialize_sql``); it must be a single SELECT whose
    every part but the WHERE clause is that of ``SELECT * FROM missions`` (so no ``;``,
    UNION, CTE, other table, ORDER or LIMIT), and the clause may hold no subquery and
    call none of :data:`DENIED_FUNCTIONS`. The catalogue's connection has external access
    (files, network, extensions, ATTACH) disabled, so no expression can reach another file.
    """
    sql = f"SELECT * FROM missions WHERE (\n{where}\n)"
    bad = CatalogError("must be one SQL expression over the columns of the missions view "
                       "(no subquery, no other statement)", field="--where")
    tree = json.loads(con.execute("SELECT json_serialize_sql(?)", [sql]).fetchone()[0])
    if tree.get("error"):
        raise CatalogError(tree.get("error_message", "not valid SQL").strip().splitlines()[0],
                           field="--where")
    base = json.loads(con.execute("SELECT json_serialize_sql('SELECT * FROM missions WHERE 1')")
                      .fetchone()[0])["statements"]
    if len(tree["statements"]) != 1:
        raise bad
    node = _strip(tree["statements"][0]["node"])
    clause = node.pop("where_clause")
    expected = _strip(base[0]["node"])
    expected.pop("where_clause")
    if node != expected:
        raise bad
    for part in _walk(clause):
        if part.get("class") == "SUBQUERY" or "subquery" in part:
            raise bad
        if part.get("class") == "FUNCTION" and str(part.get("function_name")).lower() \
                in DENIED_FUNCTIONS:
            raise CatalogError(f"function {part['function_name']} is not allowed",
                               field="--where")
    return sql


def _jsonable(row: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in row.items():
        if v is None or (isinstance(v, float) and v != v) or v is pd.NaT:
            out[k] = None
        elif isinstance(v, pd.Timestamp | datetime):
            out[k] = pd.Timestamp(v).isoformat()
        elif hasattr(v, "item"):
            out[k] = v.item()
        else:
            out[k] = v
    return out
