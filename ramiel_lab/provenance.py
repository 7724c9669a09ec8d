"""How a result was made: git commit, versions, host, seed, ids.

``base_provenance(**fields)`` returns the dict that :class:`ramiel_lab.results.TrialRecorder`
writes to ``provenance.json`` and, key by key (prefixed ``ramiel_lab.``), into the
key-value metadata of every Parquet file of the trial.

Which git checkout is recorded
------------------------------
``git_commit()`` with no argument reports the commit of the checkout that holds the
*installed ramiel_lab package source* (for the usual editable install that is the
project repository), **not** the current working directory: the commit is meant to
say which code produced the data, and users run ``ramiel-lab`` from anywhere.  If the
package is not inside a ramiel-lab checkout (wheel install into site-packages) the
result is ``"unknown"``.  Pass ``path=`` to ask about another directory, e.g.
``git_commit(Path.cwd())``.

Nothing here raises because git is missing or the directory is not a repository:
the ``git`` binary is tried first, then a read of ``.git/HEAD`` / refs /
``packed-refs`` without git, and finally ``"unknown"``.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import socket
import subprocess
import sys
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _dist_version
from pathlib import Path
from typing import Any

__all__ = [
    "PROVENANCE_KEYS",
    "UNKNOWN",
    "base_provenance",
    "git_commit",
    "git_dirty",
    "mujoco_version",
    "package_version",
]

UNKNOWN = "unknown"

#: Keys every provenance dict from :func:`base_provenance` has (values may be None).
PROVENANCE_KEYS = (
    "trial_id",
    "trial",
    "backend",
    "seed",
    "series_id",
    "calibration_id",
    "git_commit",
    "git_dirty",
    "version",
    "start_time",
    "hostname",
    "python_version",
    "mujoco_version",
    "platform",
)

_PACKAGE_DIR = Path(__file__).resolve().parent


def _package_checkout() -> Path | None:
    """The checkout root holding the installed package source, or None."""
    root = _find_git_root(_PACKAGE_DIR)
    if root is None:
        return None
    # Guard against a site-packages that happens to live inside some unrelated repo.
    if not ((root / "pyproject.toml").is_file() and (root / "ramiel_lab").is_dir()):
        return None
    return root


def _find_git_root(start: Path) -> Path | None:
    for d in (start, *start.parents):
        if (d / ".git").exists():
            return d
    return None


def _run_git(args: list[str], cwd: Path) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
            env={**os.environ, "GIT_OPTIONAL_LOCKS": "0", "LC_ALL": "C"},
        )
    except (OSError, subprocess.SubprocessError):  # no git, not a repo, dubious ownership…
        return None
    return out.stdout.strip()


def _git_dir(root: Path) -> Path | None:
    dotgit = root / ".git"
    if dotgit.is_dir():
        return dotgit
    if dotgit.is_file():  # worktree / submodule: "gitdir: <path>"
        try:
            text = dotgit.read_text(encoding="utf-8").strip()
        except OSError:
            return None
        if text.startswith("gitdir:"):
            p = Path(text.split(":", 1)[1].strip())
            return p if p.is_absolute() else (root / p).resolve()
    return None


def _read_head_without_git(root: Path) -> str | None:
    """Resolve HEAD by reading the repository files (used when the git binary fails)."""
    gd = _git_dir(root)
    if gd is None:
        return None
    try:
        head = (gd / "HEAD").read_text(encoding="utf-8").strip()
        if not head.startswith("ref:"):
            return head if _is_sha(head) else None
        ref = head.split(":", 1)[1].strip()
        # worktrees keep refs in the common dir
        common = gd
        if (gd / "commondir").is_file():
            common = (gd / (gd / "commondir").read_text(encoding="utf-8").strip()).resolve()
        for base in (gd, common):
            ref_file = base / ref
            if ref_file.is_file():
                sha = ref_file.read_text(encoding="utf-8").strip()
                return sha if _is_sha(sha) else None
        packed = common / "packed-refs"
        if packed.is_file():
            for line in packed.read_text(encoding="utf-8").splitlines():
                parts = line.strip().split(" ", 1)
                if len(parts) == 2 and parts[1] == ref and _is_sha(parts[0]):
                    return parts[0]
    except OSError:
        return None
    return None


def _is_sha(s: str) -> bool:
    return len(s) in (40, 64) and all(c in "0123456789abcdef" for c in s.lower())


def _resolve_root(path: str | os.PathLike[str] | None) -> Path | None:
    if path is None:
        return _package_checkout()
    p = Path(path).resolve()
    return _find_git_root(p if p.is_dir() else p.parent)


def git_commit(path: str | os.PathLike[str] | None = None) -> str:
    """Full hex SHA of HEAD, or ``"unknown"``.

    ``path=None``: the checkout holding the installed ramiel_lab source (see module doc).
    Never raises.
    """
    root = _resolve_root(path)
    if root is None:
        return UNKNOWN
    sha = _run_git(["rev-parse", "--verify", "HEAD"], root)
    if sha and _is_sha(sha):
        return sha
    return _read_head_without_git(root) or UNKNOWN


def git_dirty(path: str | os.PathLike[str] | None = None) -> bool | None:
    """True if tracked files differ from HEAD; None when it cannot be told (no git/repo)."""
    root = _resolve_root(path)
    if root is None:
        return None
    out = _run_git(["status", "--porcelain", "--untracked-files=no"], root)
    if out is None:
        return None
    return bool(out)


def package_version() -> str:
    """Installed ramiel-lab version (``"0.0.0+unknown"`` if not installed)."""
    try:
        return _dist_version("ramiel-lab")
    except PackageNotFoundError:
        from ramiel_lab import __version__

        return __version__


def mujoco_version() -> str:
    """MuJoCo version without importing mujoco (cheap); ``"unknown"`` if absent."""
    mod = sys.modules.get("mujoco")
    if mod is not None and getattr(mod, "__version__", None):
        return str(mod.__version__)
    try:
        return _dist_version("mujoco")
    except PackageNotFoundError:
        return UNKNOWN


def _utc_now_iso() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds")


def base_provenance(**fields: Any) -> dict[str, Any]:
    """Provenance dict for one trial.

    Computed: ``git_commit``, ``git_dirty``, ``version`` (package), ``start_time``
    (ISO-8601 UTC, now), ``hostname``, ``python_version``, ``mujoco_version``,
    ``platform``.  Identity keys ``trial_id, trial, backend, seed, series_id,
    calibration_id`` default to None.  Every keyword given overrides / adds a key
    (e.g. ``base_provenance(trial_id=..., trial="continuous_hop", backend="mujoco",
    seed=3, series_id=None, calibration_id="cal-2024-...")``); values should be
    JSON-serialisable scalars or containers of them.
    """
    prov: dict[str, Any] = {
        "trial_id": None,
        "trial": None,
        "backend": None,
        "seed": None,
        "series_id": None,
        "calibration_id": None,
        "start_time": _utc_now_iso(),
        "hostname": socket.gethostname(),
        "python_version": platform.python_version(),
        "mujoco_version": mujoco_version(),
        "platform": platform.platform(),
        "version": package_version(),
    }
    if "git_commit" not in fields:
        prov["git_commit"] = git_commit()
    if "git_dirty" not in fields:
        # only meaningful for the checkout we looked at ourselves
        prov["git_dirty"] = None if "git_commit" in fields else git_dirty()
    prov.update(fields)
    return prov
