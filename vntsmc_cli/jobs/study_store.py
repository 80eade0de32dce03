"""The checkpoint of a resumable study: a manifest and one ``.npz`` file per finished part.

A long study saves each chunk of metrics (and each controller's trajectory bands) as it
finishes, under ``OUT/checkpoint/``, every file written to a temporary name and renamed
into place (a killed study leaves only whole files).  ``manifest.json`` records the
study's configuration; ``vntsmc study --resume`` continues only a study of the same
configuration and refuses any other with the keys that differ.  The directory is removed
once the final outputs are written.

>>> import tempfile
>>> tmp = tempfile.TemporaryDirectory()
>>> store = StudyStore(tmp.name)
>>> store.open({"seed": 0}, resume=False)
set()
>>> store.save("c00_chunk0000000", {"x": np.arange(3.0)})
>>> sorted(store.open({"seed": 0}, resume=True)), store.load("c00_chunk0000000")["x"].tolist()
(['c00_chunk0000000'], [0.0, 1.0, 2.0])
>>> tmp.cleanup()
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np

from vntsmc_jax.io import atomic_write_bytes, atomic_write_npz

__all__ = ["StudyStore", "free_disk", "npz_bytes"]

FORMAT = 1


def npz_bytes(spec: dict, rows: int) -> int:
    """Size of the file :func:`~vntsmc_jax.io.atomic_write_npz` writes for ``rows`` rows.

    ``spec`` is ``{name: (shape, dtype)}``; a ``None`` first entry of a shape is the row
    axis (an array without one is written whole).  The size is measured: one- and two-row
    files are written to memory, and a file grows by the same bytes for every further row
    (up to the few bytes by which the arrays' headers grow with the digits of ``rows``).

    >>> spec = {"x": ((None, 2), "float64")}
    >>> npz_bytes(spec, 1000) - npz_bytes(spec, 1)  # 999 rows of 16 bytes
    15984
    """
    def size(r: int) -> int:
        buf = io.BytesIO()
        np.savez(buf, **{k: np.zeros(tuple(r if d is None else d for d in shape), dtype)
                         for k, (shape, dtype) in spec.items()})
        return buf.tell()

    one, two = size(1), size(2)
    return one + (two - one) * (int(rows) - 1)


def free_disk(path) -> int:
    """Free bytes on the file system that holds ``path`` (or its nearest existing parent:
    the output directory may not exist yet)."""
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return shutil.disk_usage(p).free


def _canonical(config: dict) -> dict:
    return json.loads(json.dumps(config, allow_nan=False))


class StudyStore:
    """Checkpoint files of one study in ``OUT/checkpoint`` (written by process 0 only)."""

    def __init__(self, out_dir):
        self.dir = Path(out_dir) / "checkpoint"
        self.manifest = self.dir / "manifest.json"

    def exists(self) -> bool:
        """Whether an earlier, unfinished study left a checkpoint here."""
        return self.manifest.exists()

    def open(self, config: dict, *, resume: bool) -> set[str]:
        """Start (or, with ``resume``, continue) the study of ``config``.

        Returns:
            The names of the parts already saved (empty for a new study).

        Raises:
            ValueError: a checkpoint exists and ``resume`` is false, or its configuration
                differs from ``config`` (the message names the differing keys).
        """
        config = _canonical(config)
        if self.exists():
            if not resume:
                raise ValueError(
                    f"{self.dir} holds the checkpoint of an unfinished study: pass --resume "
                    "to continue it, or remove that directory to start again")
            saved = json.loads(self.manifest.read_text())
            old = saved.get("config", {})
            if saved.get("format") != FORMAT or old != config:
                keys = sorted(k for k in set(old) | set(config) if old.get(k) != config.get(k))
                detail = "; ".join(f"{k}: checkpoint {old.get(k)!r}, now {config.get(k)!r}"
                                   for k in keys[:6])
                raise ValueError(
                    f"cannot resume the study in {self.dir}: its configuration differs in "
                    f"{', '.join(keys) or 'format'} ({detail}); run it with the same options, "
                    "or remove that directory to start again")
            return {p.stem for p in self.dir.glob("c*.npz")}
        self.dir.mkdir(parents=True, exist_ok=True)
        doc = {"format": FORMAT, "config": config}
        atomic_write_bytes(self.manifest, (json.dumps(doc, indent=1) + "\n").encode())
        return set()

    def save(self, name: str, arrays: dict) -> None:
        """Save one finished part atomically."""
        atomic_write_npz(self.dir / f"{name}.npz", arrays)

    def load(self, name: str) -> dict:
        """A saved part, ``{key: ndarray}`` (no pickles)."""
        with np.load(self.dir / f"{name}.npz", allow_pickle=False) as z:
            return {k: z[k] for k in z.files}

    def saved_bytes(self) -> int:
        """Bytes of the parts saved so far (0 without a checkpoint)."""
        return sum(p.stat().st_size for p in self.dir.glob("c*.npz")) if self.exists() else 0

    def remove(self) -> None:
        """Delete the checkpoint (the study's outputs are written)."""
        shutil.rmtree(self.dir, ignore_errors=True)
