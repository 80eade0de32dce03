"""Exported programs on disk: warm starts that skip JAX's Python tracing.

JAX's persistent compilation cache skips the XLA compilation of a program it has seen, but
not the Python tracing and lowering that produce the program, and for the tuner's
checkpointed, vmapped gradient that tracing is most of a warm start.  This cache keeps the
lowered program itself: :func:`compile_cached` serializes it with :mod:`jax.export` under a
key of everything that changes it, and a later process with the same key deserializes it
instead of tracing, then compiles it (an executable from the persistent compilation cache
when that is on).

The key (:func:`program_key`) is a SHA-256 over the caller's description of the program
(``parts``: plant, law, gains and schedule, horizon, objective, gradient options, ...), the
structure, shapes, dtypes and shardings of the arguments, the JAX and jaxlib versions, the
backend and its device count, ``jax_enable_x64``, and a hash of the source files of
``vntsmc_jax`` and ``tuning`` (:func:`source_hash`).  What the caller's parts cannot
describe (a user's own plant code) must not be cached: callers pass ``parts=None`` then.

A hit runs the deserialized program; a miss exports the program (tracing it once), writes
it, and runs the exported program too, so a hit and a miss compute the same thing.  A
file holds a one-line JSON header (the layout version and the structure of the results,
whose NamedTuple types are looked up only in ``vntsmc_jax`` and ``tuning``) and JAX's own
serialization of the ``Exported`` record (``jax.export``'s flatbuffer: the StableHLO module
and its calling convention); nothing is pickled.  A program runs what the file says, so
use only a cache directory you trust, as with JAX's own compilation cache, whose files are
executables.  Any
failure to export, write, read or deserialize falls back to the plain
``jitted.lower(*args).compile()``: the cache can make a start faster, never fail it.

Where: ``$VNTSMC_EXPORT_CACHE_DIR`` when set, else the ``exported`` folder inside JAX's
persistent compilation cache directory (``jax_compilation_cache_dir``, which the ``vntsmc``
command sets, ``vntsmc_cli._jax_setup``); without either there is no cache.
``VNTSMC_EXPORT_CACHE=off`` (or ``0``, ``none``) disables it, as does ``cache=False``;
a multi-process (``jax.distributed``) run never uses it.  The key sees code through the
source files: a function replaced at run time (a test's monkeypatch) is not seen, so
disable the cache where programs are patched.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import tempfile
from pathlib import Path

import jax
import numpy as np

__all__ = ["EXPORT_CACHE_ENV", "EXPORT_DIR_ENV", "compile_cached", "export_dir", "fingerprint",
           "program_key", "source_hash"]

#: Environment variable that disables the cache (``off``, ``0``, ``none``, ``false``).
EXPORT_CACHE_ENV = "VNTSMC_EXPORT_CACHE"
#: Environment variable naming the cache directory.
EXPORT_DIR_ENV = "VNTSMC_EXPORT_CACHE_DIR"
#: Version of the file layout (a new one misses every old file).
FORMAT = 2
_OFF = ("", "off", "0", "none", "false", "no")


def export_dir(cache=None) -> Path | None:
    """The directory of exported programs, or ``None`` (no cache).

    Args:
        cache: ``False``: none; a path: that directory; ``None`` or ``True``: the default
            (module docs), unless ``$VNTSMC_EXPORT_CACHE`` turns it off.
    """
    if cache is False or os.environ.get(EXPORT_CACHE_ENV, "on").strip().lower() in _OFF:
        return None
    if cache not in (None, True):
        return Path(cache).expanduser()
    env = os.environ.get(EXPORT_DIR_ENV)
    if env:
        return Path(env).expanduser()
    xla = jax.config.jax_compilation_cache_dir
    return Path(xla) / "exported" if xla else None


@functools.lru_cache(maxsize=1)
def source_hash() -> str:
    """SHA-256 of the ``.py`` files of ``vntsmc_jax`` and ``tuning`` (paths and contents)."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent
    for pkg in ("vntsmc_jax", "tuning"):
        for f in sorted((root / pkg).rglob("*.py")):
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def fingerprint(tree) -> str:
    """A stable text of a pytree's structure and exact leaf values (arrays by their bytes).

    Non-array leaves are described by their type and ``repr`` (functions by module and
    qualified name), so two trees that could build different programs differ here.
    """
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    h = hashlib.sha256(str(treedef).encode())
    for leaf in leaves:
        if callable(leaf):
            h.update(f"fn:{getattr(leaf, '__module__', '')}."
                     f"{getattr(leaf, '__qualname__', repr(leaf))}".encode())
        elif isinstance(leaf, str | bool | int | float | complex | type(None)):
            h.update(f"{type(leaf).__name__}:{leaf!r}".encode())
        else:
            a = np.asarray(leaf)
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _arg_spec(args) -> dict:
    leaves, treedef = jax.tree_util.tree_flatten(args)
    specs = []
    for leaf in leaves:
        a = leaf if hasattr(leaf, "shape") and hasattr(leaf, "dtype") else np.asarray(leaf)
        sharding = getattr(a, "sharding", None)
        specs.append([list(a.shape), str(a.dtype),
                      None if sharding is None else str(sharding)])
    return {"tree": str(treedef), "leaves": specs}


def program_key(name: str, parts: dict, args) -> str:
    """The cache key of program ``name`` described by ``parts``, called with ``args``."""
    import jaxlib

    material = {"format": FORMAT, "name": name, "parts": parts, "args": _arg_spec(args),
                "jax": jax.__version__, "jaxlib": jaxlib.__version__,
                "backend": jax.default_backend(), "devices": jax.device_count(),
                "x64": bool(jax.config.jax_enable_x64), "source": source_hash()}
    text = json.dumps(material, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


class _Program:
    """A compiled program called with the original (pytree) arguments.

    ``from_export_cache``: ``True`` loaded from the cache, ``False`` traced and written to
    it, ``None`` traced without the cache.
    """

    def __init__(self, compiled, out_tree=None, hit: bool | None = None):
        self.compiled, self.out_tree, self.from_export_cache = compiled, out_tree, hit

    def memory_analysis(self):
        """The compiled program's :meth:`jax.stages.Compiled.memory_analysis`."""
        return self.compiled.memory_analysis()

    def __call__(self, *args):
        if self.out_tree is None:  # the jitted program itself
            return self.compiled(*args)
        out = self.compiled(*jax.tree_util.tree_leaves(args))
        return jax.tree_util.tree_unflatten(self.out_tree, out)


_MAGIC = b"vntsmc-export\n"
_TRUSTED = ("vntsmc_jax", "tuning")


def _tree_json(node):
    """A pytree of leaf indices as JSON-able data (module docs: the types it knows)."""
    if isinstance(node, int):
        return {"leaf": node}
    if node is None:
        return {"none": True}
    if isinstance(node, tuple) and hasattr(node, "_fields"):
        cls = type(node)
        return {"namedtuple": f"{cls.__module__}:{cls.__qualname__}",
                "items": [_tree_json(v) for v in node]}
    if isinstance(node, (tuple, list)):
        return {"tuple" if isinstance(node, tuple) else "list": [_tree_json(v) for v in node]}
    if isinstance(node, dict) and all(isinstance(k, str) for k in node):
        return {"dict": {k: _tree_json(v) for k, v in node.items()}}
    raise TypeError(f"no JSON form for a {type(node).__name__} node")


def _tree_from_json(d):
    if "leaf" in d:
        return int(d["leaf"])
    if "none" in d:
        return None
    if "namedtuple" in d:
        import importlib

        module, _, qual = d["namedtuple"].partition(":")
        if module.split(".")[0] not in _TRUSTED:
            raise ValueError(f"untrusted type {d['namedtuple']}")
        cls = importlib.import_module(module)
        for part in qual.split("."):
            cls = getattr(cls, part)
        if not (isinstance(cls, type) and issubclass(cls, tuple) and hasattr(cls, "_fields")):
            raise ValueError(f"{d['namedtuple']} is not a NamedTuple")
        return cls(*(_tree_from_json(v) for v in d["items"]))
    if "tuple" in d:
        return tuple(_tree_from_json(v) for v in d["tuple"])
    if "list" in d:
        return [_tree_from_json(v) for v in d["list"]]
    return {k: _tree_from_json(v) for k, v in d["dict"].items()}


def _load(path: Path, leaves):
    """``(exported, out_tree)`` from ``path``, or ``None`` if it is missing or unusable."""
    try:
        data = path.read_bytes()
        if not data.startswith(_MAGIC):
            return None
        head, _, body = data[len(_MAGIC):].partition(b"\n")
        meta = json.loads(head)
        if meta.get("format") != FORMAT:
            return None
        exp = jax.export.deserialize(bytearray(body))
        want = [(tuple(v.shape), str(v.dtype)) for v in leaves]
        got = [(tuple(a.shape), str(a.dtype)) for a in exp.in_avals]
        if got != want:
            return None
        example = _tree_from_json(meta["out"])
        out_tree = jax.tree_util.tree_structure(example)
        if out_tree.num_leaves != len(exp.out_avals):
            return None
        return exp, out_tree
    except Exception:  # noqa: BLE001 - a corrupt or foreign file: trace instead
        return None


def _store(path: Path, exp, out_tree) -> None:
    # JAX's own serialization of the program (a flatbuffer), after a one-line JSON header
    # with the layout version and the structure of the results.
    example = jax.tree_util.tree_unflatten(out_tree, list(range(out_tree.num_leaves)))
    head = json.dumps({"format": FORMAT, "out": _tree_json(example)}).encode()
    blob = _MAGIC + head + b"\n" + bytes(exp.serialize())
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)  # atomic: a reader sees the old file or the whole new one
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _spread(leaf):
    """The sharding of a leaf spread over several devices, else ``None`` (a one-device array
    beside sharded ones is placed by jit, as the traced program's arguments are)."""
    sharding = getattr(leaf, "sharding", None)
    return sharding if sharding is not None and len(sharding.device_set) > 1 else None


def compile_cached(jitted, args: tuple, *, name: str, parts: dict | None, cache=None):
    """``jitted`` compiled for ``args``, from an exported program on disk when there is one.

    Args:
        jitted: a :func:`jax.jit` function.
        args: its arguments (arrays or :class:`jax.ShapeDtypeStruct`, any pytree).
        name: the program's name in the key (e.g. ``"tuning.evaluator.grad"``).
        parts: everything else that changes the program (JSON-able, or by ``repr``);
            ``None``: the program cannot be described, so it is not cached.
        cache: ``False``, a directory, or ``None`` (the default directory, module docs).

    Returns:
        A callable taking ``args``-shaped arguments; its ``from_export_cache`` attribute
        says whether the program was loaded (``None``: no cache was used).
    """
    # Several processes must all run one program; a cache that hit on one and missed on
    # another could give them different ones, so a multi-process run traces as before.
    root = None if parts is None or jax.process_count() > 1 else export_dir(cache)
    if root is None:
        compiled = jitted.lower(*args).compile()
        return _Program(compiled)
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    specs = [jax.ShapeDtypeStruct(np.shape(v), v.dtype, sharding=_spread(v)) for v in leaves]
    path = root / f"{program_key(name, parts, args)}.jaxexport"
    loaded = _load(path, leaves) if path.is_file() else None
    hit = loaded is not None
    if hit:
        exp, out_tree = loaded
    else:
        try:
            def flat(*xs):
                out = jitted(*jax.tree_util.tree_unflatten(in_tree, xs))
                flat.out_tree = jax.tree_util.tree_structure(out)
                return jax.tree_util.tree_leaves(out)

            exp = jax.export.export(jax.jit(flat))(*specs)
            out_tree = flat.out_tree
        except Exception:  # noqa: BLE001 - a program jax.export cannot express: trace
            compiled = jitted.lower(*args).compile()
            return _Program(compiled)
        try:
            _store(path, exp, out_tree)
        except Exception:  # noqa: BLE001 - a read-only or full disk: run uncached
            pass
    try:
        compiled = jax.jit(exp.call).lower(*specs).compile()
    except Exception:  # noqa: BLE001 - e.g. a program exported for other devices
        compiled = jitted.lower(*args).compile()
        return _Program(compiled)
    return _Program(compiled, out_tree, hit)

