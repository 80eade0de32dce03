"""The batch axis of a study across devices: a 1-D ``"batch"`` mesh, padding, sharding.

:func:`batch_mesh` lays every device of the run (all processes' devices after
:func:`vntsmc_jax.distributed.initialize`, else this process's) along one ``"batch"``
axis, each process's devices next to each other, so each process holds one contiguous
range of rows.  :func:`shard_batch` pads a batch pytree of this process to a multiple
of the device count (repeating its last row) and places it with
``NamedSharding(mesh, PartitionSpec("batch"))``; a jitted
:func:`~vntsmc_jax.batch_metrics` then runs each device's slice where it lives (XLA
partitions the vmapped scan along the batch).  :func:`unpad` drops the padding.  On one
device this is the identity.  Batches spread over several processes are built with
:func:`vntsmc_jax.distributed.global_batch`.

>>> import jax.numpy as jnp
>>> x, valid = shard_batch(jnp.arange(3.0))
>>> unpad(x, valid).tolist()
[0.0, 1.0, 2.0]
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["batch_mesh", "batch_sharding", "padded_size", "shard_batch", "unpad"]

AXIS = "batch"


def batch_mesh(devices=None) -> Mesh:
    """A 1-D mesh ``("batch",)`` over ``devices`` (default ``jax.devices()``, every process's).

    Devices are ordered by process, then id: each process's devices are adjacent, so a
    batch sharded over the mesh gives every process one contiguous range of rows.

    Args:
        devices: a sequence of devices, or a :class:`~jax.sharding.Mesh` (returned as is).

    Returns:
        The mesh.

    >>> batch_mesh().axis_names
    ('batch',)
    """
    if isinstance(devices, Mesh):
        return devices
    devices = jax.devices() if devices is None else list(devices)
    devices = sorted(devices, key=lambda d: (d.process_index, d.id))
    return Mesh(np.asarray(devices), (AXIS,))


def batch_sharding(devices=None) -> NamedSharding:
    """``NamedSharding`` splitting the leading axis over :func:`batch_mesh` of ``devices``.

    >>> batch_sharding().spec == PartitionSpec("batch")
    True
    """
    return NamedSharding(batch_mesh(devices), PartitionSpec(AXIS))


def padded_size(num: int, devices=None) -> int:
    """The smallest multiple of the device count that holds ``num`` rows.

    >>> padded_size(5, jax.devices()[:1])
    5
    """
    size = batch_mesh(devices).size
    return -(-int(num) // size) * size


def shard_batch(tree, devices=None):
    """Pad ``tree``'s leading axis to a multiple of the device count and shard it.

    Every leaf is this process's full batch (single-process use; for a batch spread over
    processes see :func:`vntsmc_jax.distributed.global_batch`).

    Args:
        tree: a pytree whose leaves share the leading axis ``B``.
        devices: devices or a mesh (default all).

    Returns:
        ``(sharded_tree, num_valid)``: leaves padded to :func:`padded_size` rows.
    """
    sharding = batch_sharding(devices)
    num = jax.tree.leaves(tree)[0].shape[0]
    pad = padded_size(num, sharding.mesh) - num

    def place(v):
        if pad:
            v = jnp.concatenate([v, jnp.repeat(v[-1:], pad, axis=0)], axis=0)
        return jax.device_put(v, sharding)

    return jax.tree.map(place, tree), num


def unpad(tree, num_valid: int):
    """The first ``num_valid`` rows of every leaf.

    >>> unpad({"a": jnp.arange(4)}, 2)["a"].tolist()
    [0, 1]
    """
    return jax.tree.map(lambda v: v[:num_valid], tree)
