"""The shared batched evaluator: a :class:`~tuning.problem.TuningProblem` seen as flat vectors.

Every tuning method (:mod:`tuning.methods`) is scored through one
:class:`ProblemEvaluator`: ``losses`` simulates ``K`` candidate gain vectors on the whole
training batch in one vectorized call (``K × B`` rollouts), ``value_and_grad`` returns the
training objective and its exact pathwise gradient at ``K`` points in one call.  Each
``(K, grad)`` shape is compiled once, ahead of time, by :meth:`ProblemEvaluator.compile`
(the driver times it and reports it apart from the budget); a second run in the same
configuration loads the exported program (:mod:`tuning.programs`) and its executable from
JAX's persistent compilation cache instead.

θ is the problem's unconstrained parameter dict (log-gains) flattened in a fixed order
(:func:`jax.flatten_util.ravel_pytree`); :meth:`ProblemEvaluator.raw` maps back.
"""

from __future__ import annotations

import time

import jax
import numpy as np
from jax.flatten_util import ravel_pytree

from .objective import risk
from .parameterization import to_gains, to_raw
from .problem import TuningProblem
from .programs import compile_program

__all__ = ["ProblemEvaluator"]


class ProblemEvaluator:
    """Flat-vector evaluator over a tuning problem (the :class:`~tuning.methods.Evaluator`).

    Args:
        problem: the :class:`~tuning.problem.TuningProblem` (training and validation sets,
            objective, loops).
        devices: spread the candidates of a forward query over these devices (each device
            simulates its share of the candidates on the whole training batch, which is
            replicated; a query is padded to a multiple of the device count with copies of
            its first point).  ``None`` (default) or one device: one device runs the
            query.  Not with a training set that is already sharded (a multi-process run).
            Every candidate's loss is computed by the same program on one device either
            way; the result depends only on the device count.

    Usage, given a ``problem``::

        ev = ProblemEvaluator(problem)
        ev.losses(np.stack([ev.theta0, ev.theta0]))  # (2,) training objectives
    """

    def __init__(self, problem: TuningProblem, devices=None):
        self.problem = problem
        flat, self._unravel = ravel_pytree(to_raw(problem.par))
        self.theta0 = np.asarray(flat, dtype=np.float64)
        self.dim = int(self.theta0.size)
        self._dtype = flat.dtype
        pb = problem

        def many(points, train):
            return pb.batch_losses(jax.vmap(self._unravel)(points), train)

        def many_grad(points, train):
            def one(p):
                sv = pb.batch_value_and_grad(self._unravel(p), train)
                return sv.loss, ravel_pytree(sv.grad)[0]

            if points.shape[0] == 1:  # one point (the pathwise methods' query): no vmap
                # over candidates, whose batching of the checkpointed, linearized scans is
                # most of the program's tracing and half its compile time
                loss, g = one(points[0])  # (docs/measurements.md)
                return loss[None], g[None]
            return jax.vmap(one)(points)

        def many_per(points, train):  # the objective and each realization's loss
            per = pb.batch_realization_losses(jax.vmap(self._unravel)(points), train)
            return jax.vmap(lambda v: risk(v, pb.weights))(per), per

        def many_jac(points, train):  # ... and the Jacobian ∂ℓ/∂θ (B, d) of each point
            def one(p):
                sv, per, grads = pb.batch_jacobian(self._unravel(p), train)
                jac = jax.vmap(lambda g: ravel_pytree(g)[0])(grads)
                return sv.loss, ravel_pytree(sv.grad)[0], per, jac

            if points.shape[0] == 1:  # as many_grad: no vmap over one candidate
                return tuple(x[None] for x in one(points[0]))
            return jax.vmap(one)(points)

        self._fns = {False: jax.jit(many), True: jax.jit(many_grad),
                     (False, "per"): jax.jit(many_per), (True, "per"): jax.jit(many_jac)}
        # A training set sharded over several devices (a global batch of a multi-process
        # run) gets its candidates replicated on the same devices.
        self._points_sharding = _replicated_like(problem.train)
        # Candidates over local devices: points split along their first axis, the training
        # set replicated (forward queries only; a gradient query keeps one device).
        self._spread = None
        devices = list(devices or ())
        #: the devices the candidates are spread over (as given)
        self.devices = tuple(devices)
        if self._points_sharding is None and len(devices) > 1:
            mesh = jax.sharding.Mesh(np.asarray(devices), ("candidates",))
            self._spread = (len(devices),
                            jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(
                                "candidates")),
                            jax.device_put(problem.train, jax.sharding.NamedSharding(
                                mesh, jax.sharding.PartitionSpec())))
        self._compiled: dict = {}
        #: seconds each (K, grad) shape took to compile, and the shapes called since
        #: :meth:`reset_usage` (a method's compile cost is that of the shapes it uses,
        #: whichever method compiled them first).
        self.compile_times: dict = {}
        self.used: set = set()
        self.calls = {"losses": 0, "value_and_grad": 0}

    # -- parameter vectors --------------------------------------------------------------------
    def raw(self, theta) -> dict:
        """The problem's parameter dict of a flat ``theta`` (d,)."""
        return self._unravel(jax.numpy.asarray(theta, self._dtype))

    def gains(self, theta):
        """The gains pytree of ``theta``."""
        return to_gains(self.problem.par, self.raw(theta))

    def flatten(self, raw: dict) -> np.ndarray:
        """A flat ``theta`` of the problem's parameter dict."""
        return np.asarray(ravel_pytree(raw)[0], dtype=np.float64)

    # -- the protocol -------------------------------------------------------------------------
    def compile(self, k: int, grad: bool, per: bool = False) -> float:
        """Compile the ``k``-candidate call (with gradients if ``grad``; of
        :meth:`realizations` if ``per``); seconds taken."""
        key = (int(k), bool(grad)) + (("per",) if per else ())
        if key in self._compiled:
            return 0.0
        t = time.perf_counter()
        spread = None if per else self._spread_for(int(k), bool(grad))
        if spread is None:
            pts = jax.ShapeDtypeStruct((int(k), self.dim), self._dtype,
                                       sharding=self._points_sharding)
            train = self.problem.train
        else:
            n, sharding, train = spread
            pts = jax.ShapeDtypeStruct((-(-int(k) // n) * n, self.dim), self._dtype,
                                       sharding=sharding)
        fn = self._fns[(bool(grad), "per") if per else bool(grad)]
        what = ("jacobian" if grad else "realizations") if per else (
            "grad" if grad else "losses")
        self._compiled[key] = compile_program(self.problem, fn, (pts, train),
                                              f"tuning.evaluator.{what}")
        self.compile_times[key] = time.perf_counter() - t
        return self.compile_times[key]

    def program(self, grad: bool):
        """The jitted ``(points, train)`` program of :meth:`losses` (``grad`` False) or
        :meth:`value_and_grad` (True), for callers that time or compile it themselves."""
        return self._fns[bool(grad)]

    def device_points(self, points):
        """``points`` (``(k, dim)``) as the evaluator hands them to its programs: its dtype,
        and replicated over the training set's devices where that set is sharded."""
        pts = np.asarray(points, dtype=self._dtype)
        return (jax.numpy.asarray(pts) if self._points_sharding is None
                else jax.device_put(pts, self._points_sharding))

    def reset_usage(self) -> None:
        """Forget which shapes were called (see :attr:`used`)."""
        self.used = set()

    def usage_compile_seconds(self) -> float:
        """Compile seconds of the shapes called since :meth:`reset_usage`."""
        return float(sum(self.compile_times.get(k, 0.0) for k in self.used))

    def _spread_for(self, k: int, grad: bool):
        """``(devices, points sharding, replicated training set)`` of a ``k``-candidate
        forward query spread over devices, or ``None`` (one device runs it)."""
        if self._spread is None or grad or int(k) < 2:
            return None
        return self._spread

    def _call(self, points, grad: bool, per: bool = False):
        points = np.asarray(points, dtype=np.float64).reshape(-1, self.dim)
        k = points.shape[0]
        key = (k, bool(grad)) + (("per",) if per else ())
        self.used.add(key)
        if key not in self._compiled:
            self.compile(k, bool(grad), per)
        spread = None if per else self._spread_for(k, grad)
        if spread is None:
            pts = self.device_points(points)
            return self._compiled[key](pts, self.problem.train)
        n, sharding, train = spread
        pad = (-k) % n
        padded = np.vstack([points, np.repeat(points[:1], pad, axis=0)]) if pad else points
        out = self._compiled[key](jax.device_put(np.asarray(padded, self._dtype), sharding),
                                  train)
        return out[:k] if pad else out

    def losses(self, points) -> np.ndarray:
        """``(K, d) -> (K,)`` training objective of each candidate (one batched call)."""
        self.calls["losses"] += 1
        return np.asarray(self._call(points, False), dtype=np.float64)

    def value_and_grad(self, points) -> tuple[np.ndarray, np.ndarray]:
        """``(K, d) -> ((K,), (K, d))``: training objective and its pathwise gradient."""
        self.calls["value_and_grad"] += 1
        f, g = self._call(points, True)
        return np.asarray(f, dtype=np.float64), np.asarray(g, dtype=np.float64)

    def realizations(self, points, grad: bool):
        """``(K, d) -> (f (K,), g (K, d) or None, ℓ (K, B), J (K, B, d) or None)``: the
        training objective ``f`` (its gradient ``g``) and each training realization's loss
        ``ℓ_b`` (its gradient ``J_b = ∂ℓ_b/∂θ`` with ``grad``; ``f`` is the risk of ``ℓ``).
        With ``grad`` it is the program of :meth:`value_and_grad` without the sum over
        realizations, at the same cost."""
        self.calls["realizations"] = self.calls.get("realizations", 0) + 1
        out = self._call(points, grad, per=True)
        if grad:
            return tuple(np.asarray(x, dtype=np.float64) for x in out)
        f, per = out
        return np.asarray(f, dtype=np.float64), None, np.asarray(per, dtype=np.float64), None

    def validate(self, point) -> float:
        """Validation objective of one point (selection and early stopping only)."""
        return float(self.problem.raw_objective(self.raw(point))[0])

    def evaluate(self, point, batch, which: str = "validate"):
        """``(objective, terms, metrics)`` of ``point`` on any batch (reporting)."""
        return self.problem.objective(self.gains(point), batch, which)


def _replicated_like(batch):
    """A replicated sharding over the devices of ``batch`` (None: one device)."""
    leaf = jax.tree_util.tree_leaves(batch)[0]
    sharding = getattr(leaf, "sharding", None)
    mesh = getattr(sharding, "mesh", None)
    if mesh is None or len(sharding.device_set) < 2:
        return None
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
