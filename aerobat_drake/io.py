"""Atomic output files: written to a temporary file in the same folder, then renamed into place, so that a
reader never sees a half-written metrics file or log."""

import json
import os
import tempfile
from pathlib import Path

import numpy as np


def _atomic_write(path: Path, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(handle)
    try:
        write(temporary)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)  # mkstemp makes the file private; give it a normal file's mode
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.remove(temporary)
    return path


def write_json_atomically(path: str | Path, data) -> Path:
    """Writes `data` as indented JSON."""
    def write(temporary):
        with open(temporary, "w") as f:
            json.dump(data, f, indent=2)
            f.write("\n")
    return _atomic_write(path, write)


def write_npz_atomically(path: str | Path, **arrays: np.ndarray) -> Path:
    """Writes the arrays as a compressed .npz."""
    def write(temporary):
        with open(temporary, "wb") as f:
            np.savez_compressed(f, **arrays)
    return _atomic_write(path, write)


def write_with(path: str | Path, write) -> Path:
    """Runs `write(temporary_path)` and renames the result to `path` (for writers such as savefig)."""
    return _atomic_write(path, write)
