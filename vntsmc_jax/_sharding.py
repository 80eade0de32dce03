"""The batch axis of a study across all devices, with ``jax.sharding`` (no multiprocessing).

:func:`shard_batch` pads a batch pytree to a multiple of the device count (repeating
its last row) and places it with ``NamedSharding(Mesh(devices, ("batch",)),
PartitionSpec("batch"))``; a jitted :func:`~vntsmc_jax.batch_metrics` then runs each
device's slice where it lives (XLA partitions the vmapped scan along the batch).
:func:`unpad` drops the padding.  On one device this is the identity.

>>> import jax.numpy as jnp
>>> x, valid = shard_batch(jnp.arange(3.0))
>>> unpad(x, valid).tolist()
[0.0, 1.0, 2.0]
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["batch_sharding", "shard_batch", "unpad"]


def batch_sharding(devices=None) -> NamedSharding:
    """``NamedSharding`` splitting the leading axis over ``devices`` (default all)."""
    devices = jax.devices() if devices is None else list(devices)
    return NamedSharding(Mesh(devices, ("batch",)), PartitionSpec("batch"))


def shard_batch(tree, devices=None):
    """Pad ``tree``'s leading axis to a multiple of the device count and shard it.

    Returns:
        ``(sharded_tree, num_valid)``.
    """
    sharding = batch_sharding(devices)
    ndev = sharding.mesh.size
    num = jax.tree.leaves(tree)[0].shape[0]
    pad = (-num) % ndev

    def place(v):
        if pad:
            v = jnp.concatenate([v, jnp.repeat(v[-1:], pad, axis=0)], axis=0)
        return jax.device_put(v, sharding)

    return jax.tree.map(place, tree), num


def unpad(tree, num_valid: int):
    """The first ``num_valid`` rows of every leaf."""
    return jax.tree.map(lambda v: v[:num_valid], tree)
