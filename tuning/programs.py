"""The tuner's compiled programs, loaded from exported programs on disk when they exist.

:meth:`~tuning.evaluator.ProblemEvaluator.compile` builds its forward and gradient
programs through :func:`compile_program`, which keys them (:func:`problem_parts`) and
hands them to :func:`vntsmc_jax.export_cache.compile_cached`: a second ``vntsmc tune`` in
the same configuration deserializes the lowered program instead of tracing it again (the
XLA executable then comes from JAX's persistent compilation cache).

The cache is **on by default** wherever JAX's persistent compilation cache is configured
(the ``vntsmc`` command configures it; plain library use without
``jax_compilation_cache_dir`` has no cache unless ``$VNTSMC_EXPORT_CACHE_DIR`` names one).
Turn it off with ``TuningProblem(..., export_cache=False)`` or ``VNTSMC_EXPORT_CACHE=off``;
``export_cache=PATH`` puts it in ``PATH``.

What keys a program besides the arguments' shapes, dtypes and shardings, the JAX version
and the package sources (:func:`~vntsmc_jax.export_cache.program_key`): the scenario
(every array by value, every function by module, name and captured values), the template
gains by value (the fixed gains are constants of the program) and their schedule, the free
gains and their maps, the objective weights, the gradient options, both horizons and the
measurement stage.  A scenario with functions from outside ``vntsmc_jax`` (a user's own
plant) is not cached, nor is a subclass of the problem defined outside ``tuning``: their
code is not among the hashed sources.
"""

from __future__ import annotations

import functools
import inspect

from vntsmc_jax.export_cache import compile_cached, fingerprint

__all__ = ["compile_program", "problem_parts"]

#: Packages whose code the cache key covers (by :func:`~vntsmc_jax.export_cache.source_hash`).
HASHED_PACKAGES = ("vntsmc_jax", "tuning")


class _Opaque(Exception):
    """A function whose code the key cannot cover."""


def _callables(obj, seen: set, depth: int = 0):
    """Describe the functions reachable from ``obj`` (closures, defaults, partials);
    raise :class:`_Opaque` for one defined outside :data:`HASHED_PACKAGES`."""
    if id(obj) in seen or depth > 8:
        return []
    seen.add(id(obj))
    if isinstance(obj, functools.partial):
        return (_callables(obj.func, seen, depth + 1)
                + [fingerprint(_plain(a, seen, depth)) for a in obj.args]
                + [fingerprint({k: _plain(v, seen, depth) for k, v in obj.keywords.items()})])
    fn = inspect.unwrap(obj) if callable(obj) else obj
    module = getattr(fn, "__module__", None) or type(fn).__module__
    if module.split(".")[0] not in HASHED_PACKAGES + ("jax", "numpy", "builtins"):
        raise _Opaque(f"{module}.{getattr(fn, '__qualname__', fn)!r}")
    out = [f"{module}.{getattr(fn, '__qualname__', type(fn).__qualname__)}"]
    for cell in getattr(fn, "__closure__", None) or ():
        try:
            value = cell.cell_contents
        except ValueError:  # an empty cell
            continue
        out.append(fingerprint(_plain(value, seen, depth + 1)))
    for d in getattr(fn, "__defaults__", None) or ():
        out.append(fingerprint(_plain(d, seen, depth + 1)))
    return out


def _plain(tree, seen: set, depth: int = 0):
    """``tree`` with every function replaced by its description (:func:`_callables`)."""
    import jax

    def one(leaf):
        if callable(leaf) and not hasattr(leaf, "shape"):
            return "|".join(_callables(leaf, seen, depth + 1))
        return leaf

    return jax.tree_util.tree_map(one, tree, is_leaf=lambda x: callable(x) or x is None)


def problem_parts(problem) -> dict | None:
    """What keys ``problem``'s programs (module docs), or ``None`` if it cannot be cached."""
    cls = type(problem)  # a subclass may change the program: only the package's own
    if cls.__module__.split(".")[0] not in HASHED_PACKAGES:
        return None
    try:
        scenario = fingerprint(_plain(problem.scenario, set()))
    except _Opaque:
        return None
    par = problem.par
    return {"class": f"{cls.__module__}.{cls.__qualname__}", "scenario": scenario,
            "template": fingerprint(par.template), "free": list(par.free),
            "maps": list(par.maps), "weights": repr(problem.weights),
            "gradient": repr(problem.gradient),
            "train_steps": problem.train_loop.num_steps,
            "validate_steps": problem.eval_loop.num_steps,
            "sampling_period": problem.train_loop.sampling_period,
            "measurement_noise": problem.measurement_noise}


def compile_program(problem, jitted, args: tuple, name: str):
    """``jitted`` of ``problem`` compiled for ``args``, through the export cache when the
    problem's ``export_cache`` allows (module docs); see
    :func:`~vntsmc_jax.export_cache.compile_cached` for the result."""
    cache = getattr(problem, "export_cache", None)
    parts = None if cache is False else problem_parts(problem)
    return compile_cached(jitted, args, name=name, parts=parts, cache=cache)
