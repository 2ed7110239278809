"""Atomic .npz files: a kill at any moment leaves either the old file or the new one, never half of one.

An .npz here is a flat dict of arrays plus one JSON string under "__meta__" (no pickles, ever).
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from .errors import TinyRLError


def save_npz(path, arrays: dict, meta: dict | None = None) -> None:
    """Write to ``path.tmp``, flush it to disk, then rename over ``path`` (rename is atomic on POSIX)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    payload = dict(arrays)
    payload["__meta__"] = np.array(json.dumps(meta or {}))
    with open(tmp, "wb") as f:
        np.savez(f, **payload)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_npz(path, what: str = "file") -> tuple[dict, dict]:
    """-> (arrays, meta). A missing or corrupt file is a TinyRLError that names it."""
    path = Path(path)
    if not path.is_file():
        raise TinyRLError(f"no {what} at {path}")
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
        meta = json.loads(str(arrays.pop("__meta__")))
    except (zipfile.BadZipFile, ValueError, KeyError, OSError, EOFError) as e:
        raise TinyRLError(f"the {what} {path} is corrupt or incomplete ({type(e).__name__}: {e}); "
                          "use an earlier copy or start a new run") from None
    return arrays, meta
