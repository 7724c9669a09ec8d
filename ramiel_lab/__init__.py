"""ramiel-lab: run, record and compare experiments on the RAMIEL hopping robot."""

import os
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

try:
    __version__ = _version("ramiel-lab")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

# pyarrow's default pool (mimalloc) keeps what a trial's Parquet writes and the final
# consolidation freed; with the C allocator one trial's peak memory is 40-55 MB lower
# (issue 15, measured in-process: 273 -> 217-235 MB). Set before pyarrow is first
# imported; a user's own setting wins.
os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")

__all__ = ["__version__"]
