"""Find trial folders from paths and globs, and read them — read-only.

A *trial folder* holds ``summary.parquet``, ``timeseries.parquet``, ``timeseries.parts/``
or ``provenance.json`` (the layout of :mod:`ramiel_lab.results`). A path may name a trial
folder, a series folder or a results root (searched recursively for trial folders), a
``summary.parquet`` file, or be a glob (``runs/series-*``; ``**`` recurses).

Nothing here writes: Parquet is read with pyarrow, and a killed trial (parts, no summary)
is reported as ``killed`` for ``ramiel-lab recover`` instead of being repaired.

Problems are collected as one-line warnings (:attr:`Collection.warnings`) naming the
file: an unreadable (corrupt) or foreign Parquet file is skipped, a pattern that matched
nothing is named.
"""

from __future__ import annotations

import glob
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import pyarrow as pa
import pyarrow.parquet as pq
import yaml

from ._contract import (
    CONFIG_FILE,
    EVENT_COLUMNS,
    EVENTS_FILE,
    KV_CONFIG,
    KV_KIND,
    KV_PROVENANCE,
    KV_RECOVERED,
    KV_ROBOT_INSTANCE,
    LOCK_FILE,
    META_PREFIX,
    PART_RE,
    PARTS_DIR,
    PROVENANCE_FILE,
    SUMMARY_COLUMNS,
    SUMMARY_FILE,
    TIMESERIES_FILE,
)

try:  # POSIX: tell a live recorder (it holds an flock) from a dead one
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "Collection",
    "TrialRecord",
    "TrialState",
    "collect",
    "expand_patterns",
    "find_trial_dirs",
    "flatten_config",
    "is_trial_dir",
    "read_events",
    "read_timeseries",
    "read_trial",
]

TrialState = Literal["summarised", "killed", "running"]

_TRIAL_MARKERS = (SUMMARY_FILE, TIMESERIES_FILE, PARTS_DIR, PROVENANCE_FILE)
_SKIP_DIRS = {"calibrations", "plots", ".hydra", "__pycache__"}


@dataclass
class TrialRecord:
    """One trial folder as read from disk.

    ``state``: ``summarised`` (it has a readable summary), ``killed`` (time-series parts
    or provenance but no summary, and no live recorder: ``ramiel-lab recover`` makes it
    whole) or ``running`` (a live recorder holds the folder).
    """

    path: Path
    state: TrialState
    summary: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    config: dict[str, Any] | None = None
    recovered: bool = False  # the summary was written by ``recover`` (status fault)
    parts: int = 0  # killed/running: time-series part files found
    rows_flushed: int = 0  # killed/running: rows in the readable parts

    # ---- identity, with the provenance as the fallback ------------------------------
    def _get(self, key: str) -> Any:
        v = self.summary.get(key)
        if v is None:
            v = self.provenance.get(key)
        return v

    @property
    def trial_id(self) -> str:
        return str(self._get("trial_id") or self.path.name)

    @property
    def trial(self) -> str:
        return str(self._get("trial") or "unknown")

    @property
    def backend(self) -> str:
        return str(self._get("backend") or "unknown")

    @property
    def seed(self) -> int | None:
        v = self._get("seed")
        return int(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None

    @property
    def robot_instance(self) -> str:
        v = self.provenance.get("robot_instance")
        return str(v) if v not in (None, "") else "unknown"

    @cached_property
    def plant(self) -> str:
        """The simulated plant the trial ran on, as its calibration key names it
        (:func:`ramiel_lab.backend.plant_key`): ``ideal`` for the default plant,
        ``lab-1a2b3c4d`` (name and a hash of every parameter) otherwise; ``unknown`` if
        the config does not say."""
        plant = (self.config or {}).get("plant")
        if not isinstance(plant, Mapping):
            return "unknown"
        return plant_label(plant)

    @property
    def event_source(self) -> str:
        v = self.summary.get("event_source")
        return str(v) if v not in (None, "") else "unknown"

    @property
    def start_time(self) -> str:
        return str(self.provenance.get("start_time") or "")

    @property
    def has_hops(self) -> bool:
        """True for a summarised trial that counted hops (hop trials; not calibration)
        with a valid count (see :attr:`hop_count_problem`)."""
        return (self.state == "summarised" and self.summary.get("hop_count") is not None
                and self.hop_count_problem is None)

    @property
    def hop_count_problem(self) -> str | None:
        """Why the summary's ``hop_count`` is no count (negative, non-integer, non-finite
        or not a number), or None (a count, or no hop count at all)."""
        v = self.summary.get("hop_count")
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return f"hop_count={v!r} is not a number"
        if not math.isfinite(v):
            return f"hop_count={v!r} is not finite"
        if v != int(v):
            return f"hop_count={v!r} is not an integer"
        if v < 0:
            return f"hop_count={v!r} is negative"
        return None

    @cached_property
    def flat_config(self) -> dict[str, Any]:
        """The resolved config with dotted keys (``controller.hop.k_foot_s``)."""
        return flatten_config(self.config or {})

    def config_value(self, dotted: str) -> tuple[bool, Any]:
        """(found, value) of a dotted key of the resolved config."""
        flat = self.flat_config
        if dotted in flat:
            return True, flat[dotted]
        return False, None


@dataclass
class Collection:
    """What :func:`collect` read: the trials (sorted by start time) and what went wrong."""

    patterns: list[str]
    records: list[TrialRecord] = field(default_factory=list)
    unmatched: list[str] = field(default_factory=list)  # patterns that matched nothing
    skipped: list[dict[str, str]] = field(default_factory=list)  # {"path", "reason"}
    warnings: list[str] = field(default_factory=list)
    #: trials read more than once (same trial_id): {"trial_id", "kept", "dropped"}
    duplicates: list[dict[str, Any]] = field(default_factory=list)
    #: summarised trials whose hop_count is no count: {"path", "trial_id", "reason"}
    bad_hop_counts: list[dict[str, str]] = field(default_factory=list)

    @property
    def summarised(self) -> list[TrialRecord]:
        return [r for r in self.records if r.state == "summarised"]

    @property
    def not_summarised(self) -> list[TrialRecord]:
        return [r for r in self.records if r.state != "summarised"]


# --------------------------------------------------------------------------- helpers


def plant_label(plant: Mapping[str, Any]) -> str:
    """``ideal`` for the default plant, else ``<name>-<hash>`` as in the trial's robot
    instance key (:func:`ramiel_lab.backend.plant_key`, the one definition); a plant the
    current schema cannot read is hashed as it is recorded."""
    from ramiel_lab.backend import plant_key

    try:
        return plant_key(dict(plant)) or "ideal"
    except Exception:  # noqa: BLE001 - an older or foreign plant section: still kept apart
        import hashlib

        raw = json.dumps(plant, sort_keys=True, default=str)
        return f"{plant.get('name', 'plant')}-{hashlib.sha256(raw.encode()).hexdigest()[:8]}"


def _one_line(msg: object) -> str:
    return " ".join(str(msg).split())


def flatten_config(cfg: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"controller": {"hop": {"k_foot_s": 0.12}}}`` → ``{"controller.hop.k_foot_s": 0.12}``.
    Lists stay values (as tuples, so they can be grouped on)."""
    out: dict[str, Any] = {}
    for k, v in cfg.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_config(v, key + "."))
        elif isinstance(v, list):
            out[key] = tuple(v)
        else:
            out[key] = v
    return out


def _kv(metadata: Mapping[bytes, bytes] | None) -> dict[str, str]:
    pre = META_PREFIX.encode()
    out: dict[str, str] = {}
    for k, v in (metadata or {}).items():
        if k.startswith(pre):
            out[k[len(pre):].decode("utf-8", "replace")] = v.decode("utf-8", "replace")
    return out


def _is_running(d: Path) -> bool:
    """A live recorder holds an exclusive flock on its lock file (opened read-only here)."""
    if fcntl is None:  # pragma: no cover
        return False
    try:
        fh = open(d / LOCK_FILE, "rb")
    except OSError:
        return False
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:  # pragma: no cover - filesystem without flock
        return False
    finally:
        fh.close()
    return False


def _read_json(p: Path) -> dict[str, Any] | None:
    try:
        v = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return v if isinstance(v, dict) else None


def _parse_yaml(text: str) -> dict[str, Any] | None:
    try:
        v = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    return v if isinstance(v, dict) else None


def _parts(d: Path) -> list[Path]:
    pd_ = d / PARTS_DIR
    if not pd_.is_dir():
        return []
    return sorted(p for p in pd_.iterdir() if p.is_file() and PART_RE.match(p.name))


def _read_part(p: Path) -> pa.Table:
    """A part file: Arrow IPC (``part-*.arrow``, the recorder's) or Parquet (older ones)."""
    with open(p, "rb") as f:
        parquet = f.read(4) == b"PAR1"
    if parquet:
        return pq.read_table(p)
    with pa.OSFile(str(p)) as f:
        return pa.ipc.open_file(f).read_all()


# --------------------------------------------------------------------------- finding


def is_trial_dir(d: Path) -> bool:
    return d.is_dir() and any((d / m).exists() for m in _TRIAL_MARKERS)


def _incidental(p: Path) -> bool:
    """What a glob like ``series/*`` also matches and nobody meant: ``multirun.yaml``,
    logs, the ``calibrations/`` folder."""
    if p.is_file():
        return p.suffix != ".parquet"
    return p.name in _SKIP_DIRS


def expand_patterns(patterns: Iterable[str]) -> tuple[list[Path], list[str]]:
    """Paths named by ``patterns`` (globs expanded, sorted; what a glob matches only
    incidentally — non-Parquet files, ``calibrations/`` — is dropped) and the patterns that
    matched nothing."""
    paths: list[Path] = []
    unmatched: list[str] = []
    for pat in patterns:
        if glob.has_magic(pat):
            hits = [Path(h) for h in sorted(glob.glob(pat, recursive=True))]
            hits = [h for h in hits if not _incidental(h)]
        else:
            hits = [Path(pat)] if Path(pat).exists() else []
        if not hits:
            unmatched.append(pat)
        paths.extend(hits)
    return paths, unmatched


def find_trial_dirs(path: Path) -> list[Path]:
    """Trial folders at or below ``path`` (a trial folder is not searched further)."""
    if path.is_file():
        return [path.parent] if is_trial_dir(path.parent) else []
    if is_trial_dir(path):
        return [path]
    found: list[Path] = []
    for root, dirs, _files in os.walk(path):
        dirs.sort()
        keep = []
        for name in dirs:
            sub = Path(root) / name
            if name in _SKIP_DIRS or name.startswith("."):
                continue
            if is_trial_dir(sub):
                found.append(sub)
            else:
                keep.append(name)
        dirs[:] = keep
    return found


# --------------------------------------------------------------------------- reading


def _summary_problem(table: pa.Table, kv: Mapping[str, str]) -> str | None:
    """Why a readable Parquet file is not a ramiel-lab summary (None if it is one)."""
    kind = kv.get(KV_KIND)
    if kind is not None and kind != "summary":
        return f"its {META_PREFIX}{KV_KIND} is {kind!r}, not 'summary'"
    missing = [c for c in SUMMARY_COLUMNS if c not in table.column_names]
    if missing:
        more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
        return f"not a ramiel-lab summary (missing column(s) {', '.join(missing[:3])}{more})"
    if table.num_rows != 1:
        return f"a summary has one row, this one has {table.num_rows}"
    return None


def read_trial(d: Path) -> tuple[TrialRecord | None, list[str]]:
    """Read one trial folder. Returns (record or None if unusable, warnings)."""
    warns: list[str] = []
    prov_file = _read_json(d / PROVENANCE_FILE)
    cfg_file = d / CONFIG_FILE
    summary_path = d / SUMMARY_FILE

    if summary_path.is_file():
        try:
            table = pq.read_table(summary_path)
        except Exception as e:  # noqa: BLE001 - any unreadable file is "corrupt"
            return None, [f"{summary_path}: unreadable Parquet, skipped "
                          f"({type(e).__name__}: {_one_line(e)})"]
        kv = _kv(table.schema.metadata)
        problem = _summary_problem(table, kv)
        if problem:
            return None, [f"{summary_path}: foreign Parquet, skipped ({problem})"]
        summary = table.to_pylist()[0]
        prov: dict[str, Any] = {}
        if KV_PROVENANCE in kv:
            try:
                got = json.loads(kv[KV_PROVENANCE])
                prov = got if isinstance(got, dict) else {}
            except ValueError:
                warns.append(f"{summary_path}: provenance metadata is not JSON; using "
                             f"{PROVENANCE_FILE}")
        if not prov and prov_file:
            prov = prov_file
        if KV_ROBOT_INSTANCE in kv and "robot_instance" not in prov:
            prov["robot_instance"] = kv[KV_ROBOT_INSTANCE]
        config = _parse_yaml(kv[KV_CONFIG]) if kv.get(KV_CONFIG) else None
        if config is None and cfg_file.is_file():
            config = _parse_yaml(cfg_file.read_text(encoding="utf-8", errors="replace"))
        return TrialRecord(path=d, state="summarised", summary=summary, provenance=prov,
                           config=config, recovered=kv.get(KV_RECOVERED) == "true"), warns

    # no summary: killed (or still running); identity from provenance.json or a part
    parts = _parts(d)
    rows = 0
    prov = dict(prov_file or {})
    config = None
    for p in parts:
        try:
            part = _read_part(p)
        except Exception as e:  # noqa: BLE001
            warns.append(f"{p}: unreadable part ({type(e).__name__}: "
                         f"{_one_line(e)})")
            continue
        rows += part.num_rows
        if not prov or config is None:
            kv = _kv(part.schema.metadata)
            if not prov and KV_PROVENANCE in kv:
                try:
                    prov = json.loads(kv[KV_PROVENANCE])
                except ValueError:
                    pass
            if config is None and kv.get(KV_CONFIG):
                config = _parse_yaml(kv[KV_CONFIG])
    if config is None and cfg_file.is_file():
        config = _parse_yaml(cfg_file.read_text(encoding="utf-8", errors="replace"))
    state: TrialState = "running" if _is_running(d) else "killed"
    return TrialRecord(path=d, state=state, provenance=prov, config=config, parts=len(parts),
                       rows_flushed=rows), warns


def collect(patterns: Sequence[str]) -> Collection:
    """Every trial folder the patterns name, read (sorted by start time, then id)."""
    coll = Collection(patterns=list(patterns))
    paths, coll.unmatched = expand_patterns(patterns)
    for pat in coll.unmatched:
        coll.warnings.append(f"{pat}: matched nothing")
    seen: set[Path] = set()
    dirs: list[Path] = []
    for p in paths:
        found = find_trial_dirs(p)
        if not found:
            why = "not a trial folder" if p.is_file() else "holds no trial folder"
            coll.warnings.append(f"{p}: {why}")
            coll.skipped.append({"path": str(p), "reason": why})
        for d in found:
            key = d.resolve()
            if key not in seen:
                seen.add(key)
                dirs.append(d)
    read: list[TrialRecord] = []
    for d in dirs:
        rec, warns = read_trial(d)
        coll.warnings.extend(warns)
        if rec is None:
            coll.skipped.append({"path": str(d / SUMMARY_FILE), "reason": warns[-1]})
        else:
            read.append(rec)
    coll.records = _once_per_trial(read, coll)
    for rec in coll.records:
        problem = rec.hop_count_problem if rec.state == "summarised" else None
        if problem:
            coll.bad_hop_counts.append({"path": str(rec.path), "trial_id": rec.trial_id,
                                        "reason": problem})
            coll.warnings.append(f"{rec.path / SUMMARY_FILE}: {problem}; the trial is left "
                                 "out of the statistics")
    coll.records.sort(key=lambda r: (r.start_time, r.trial_id, str(r.path)))
    return coll


def _once_per_trial(records: list[TrialRecord], coll: Collection) -> list[TrialRecord]:
    """One record per ``trial_id``: a backup copy of a folder (``cp -r series
    series.bak``) is the same trial and would double n and narrow every interval. Kept:
    a summarised folder before a killed or running one, the trial's own summary before a
    recovered one, then the first path in order; the others are named in a warning and
    in :attr:`Collection.duplicates`."""
    rank = {"summarised": 0, "running": 1, "killed": 2}
    by_id: dict[str, list[TrialRecord]] = {}
    for r in records:
        by_id.setdefault(r.trial_id, []).append(r)
    kept = []
    for trial_id, recs in by_id.items():
        recs.sort(key=lambda r: (rank[r.state], r.recovered, r.path.parts))
        kept.append(recs[0])
        if len(recs) > 1:
            dropped = [str(r.path) for r in recs[1:]]
            coll.duplicates.append({"trial_id": trial_id, "kept": str(recs[0].path),
                                    "dropped": dropped})
            coll.warnings.append(f"trial {trial_id} was read {len(recs)} times (copies of "
                                 f"one trial folder): counted once, from {recs[0].path}; "
                                 f"ignored {', '.join(dropped)}")
    return kept


def read_events(rec: TrialRecord) -> tuple[pa.Table | None, str | None]:
    """The trial's events.parquet (None and a warning if absent, corrupt or foreign)."""
    p = rec.path / EVENTS_FILE
    if not p.is_file():
        return None, None
    try:
        t = pq.read_table(p)
    except Exception as e:  # noqa: BLE001
        return None, f"{p}: unreadable Parquet, skipped ({type(e).__name__}: {_one_line(e)})"
    missing = [c for c in EVENT_COLUMNS if c not in t.column_names]
    if missing:
        return None, f"{p}: foreign Parquet, skipped (missing column(s) {', '.join(missing)})"
    return t, None


def read_timeseries(run_dir: Path, columns: Sequence[str] | None = None
                    ) -> tuple[pa.Table, str]:
    """The time series of a trial folder, read-only: ``timeseries.parquet``, or — for a
    killed or running trial — the readable parts concatenated in memory.

    Returns (table, where it came from: ``"timeseries"`` or ``"parts"``). Raises
    ``FileNotFoundError`` if the folder has neither, ``ValueError`` if nothing is readable.
    """
    f = run_dir / TIMESERIES_FILE
    if f.is_file():
        try:
            schema = pq.read_schema(f)
            cols = [c for c in columns if c in schema.names] if columns else None
            return pq.read_table(f, columns=cols), "timeseries"
        except Exception as e:
            if not _parts(run_dir):
                raise ValueError(f"{f}: unreadable Parquet ({type(e).__name__}: "
                                 f"{_one_line(e)})") from e
    tables = []
    for p in _parts(run_dir):
        try:
            t = _read_part(p)
        except Exception:  # noqa: BLE001 - a half-written part is skipped
            continue
        tables.append(t.replace_schema_metadata(None))
    if not tables:
        if not (run_dir / PARTS_DIR).is_dir():
            raise FileNotFoundError(f"{run_dir}: no {TIMESERIES_FILE} and no {PARTS_DIR}/")
        raise ValueError(f"{run_dir}/{PARTS_DIR}: no readable part")
    table = pa.concat_tables(tables, promote_options="default")
    if columns:
        table = table.select([c for c in columns if c in table.column_names])
    return table, "parts"
