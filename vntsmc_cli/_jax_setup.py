"""Process-wide JAX settings of the ``vntsmc`` command (the library sets none).

* float64 (``jax_enable_x64``): the reproduction and the reference checks need it;
  ``vntsmc bench --dtype float32`` casts its inputs explicitly.
* JAX's persistent compilation cache, so that a second ``vntsmc tune`` or ``vntsmc study``
  in the same configuration loads its compiled programs instead of compiling again.  The
  directory is ``$JAX_COMPILATION_CACHE_DIR`` when set (JAX's own variable), else
  ``$VNTSMC_CACHE_DIR``, else ``~/.cache/vntsmc_jax/xla``; ``VNTSMC_CACHE_DIR=off``
  disables it.  The tuner keeps its exported (lowered) programs in the ``exported`` folder
  of that directory, so a warm start skips their tracing too
  (:mod:`vntsmc_jax.export_cache`; ``VNTSMC_EXPORT_CACHE=off`` turns off that part alone).
* On a CPU host, the number of XLA devices the batch is sharded over
  (:func:`use_host_devices`; ``vntsmc study`` and ``vntsmc bench``).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_dir", "configure_jax", "use_host_devices"]


def cache_dir() -> Path | None:
    """The persistent compilation cache directory (``None``: disabled)."""
    env = os.environ.get("JAX_COMPILATION_CACHE_DIR") or os.environ.get("VNTSMC_CACHE_DIR")
    if env is not None and env.strip().lower() in ("", "off", "none", "0"):
        return None
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "vntsmc_jax" / "xla"


def configure_jax(*, compilation_cache: bool = True) -> Path | None:
    """Enable float64 and (optionally) the persistent compilation cache; returns its dir."""
    import jax

    jax.config.update("jax_enable_x64", True)
    path = cache_dir() if compilation_cache else None
    if path is not None:
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError:
            return None  # a read-only home: run without the cache
        jax.config.update("jax_compilation_cache_dir", str(path))
        # Cache every program: the default 1 s threshold would skip the tuner's small
        # evaluators, and the hundred eager operations of drawing realizations compile in
        # a few hundredths of a second each, seconds together, on every warm start.
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def use_host_devices(count: int | None = None) -> bool:
    """Ask XLA for ``count`` CPU devices (default ``os.cpu_count()``), for this process only.

    The benchmark shards its batch over ``jax.devices()``; on a CPU-only host XLA
    otherwise exposes one device and runs the scan on one core.  The flag
    (``--xla_force_host_platform_device_count`` in ``XLA_FLAGS``) is read when JAX creates
    its CPU backend, i.e. at the first ``jax.devices()`` or array operation, so this must
    run before that: importing JAX and setting ``jax.config`` options (as the ``vntsmc``
    command does first) is fine.  JAX has no public way to ask whether its backends already
    exist, so :func:`~vntsmc_cli.jobs.bench.bench_job` checks afterwards that the device
    count is the one asked for.  A value already in ``XLA_FLAGS`` wins.

    Returns:
        Whether the flag was set here.
    """
    count = (os.cpu_count() or 1) if count is None else count
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return False
    os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={count}".strip()
    return True
