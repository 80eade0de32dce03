"""Joining a multi-process run from the command line (``--distributed``).

:func:`join` wraps ``jax.distributed.initialize`` and must run before anything builds a
JAX array (importing ``vntsmc_jax`` builds none, so it may come before or after the
import).  With no explicit arguments JAX detects the
run itself (SLURM, Open MPI, or the ``JAX_COORDINATOR_ADDRESS`` / ``JAX_NUM_PROCESSES`` /
``JAX_PROCESS_ID`` environment variables); CPU processes talk through gloo.  A process
whose peers are not all there within ``timeout`` seconds prints one clear line on stderr
and exits with status :data:`EXIT_PEERS`, instead of JAX's abort; a peer that dies later
makes the next collective fail at once (gloo), and JAX's heartbeat ends a process whose
coordinator is gone within ``timeout`` seconds.  :func:`fail` ends this process at once
after an error, without waiting at JAX's shutdown barrier for a peer that may be gone.
"""

from __future__ import annotations

import os
import sys
import threading

__all__ = ["EXIT_PEERS", "add_arguments", "check_arguments", "fail", "join", "run_joined"]

#: Exit status of a process that lost (or never found) its peers.
EXIT_PEERS = 3


def add_arguments(p) -> None:
    """``--distributed``, ``--coordinator``, ``--num-processes``, ``--process-id``,
    ``--join-timeout`` on an ``argparse`` parser."""
    g = p.add_argument_group("multi-process runs (jax.distributed)")
    g.add_argument("--distributed", action="store_true",
                   help="join a multi-process run via jax.distributed.initialize(); without "
                        "the next three options JAX detects SLURM, Open MPI or its "
                        "JAX_COORDINATOR_ADDRESS / JAX_NUM_PROCESSES / JAX_PROCESS_ID variables")
    g.add_argument("--coordinator", metavar="HOST:PORT",
                   help="address of process 0's coordination service")
    g.add_argument("--num-processes", type=int, metavar="N")
    g.add_argument("--process-id", type=int, metavar="I")
    g.add_argument("--join-timeout", type=float, default=300.0, metavar="SECONDS",
                   help="give up (clear error, exit status 3) when the peers are not all there "
                        "within this time; also JAX's heartbeat timeout (default 300)")


def join(coordinator: str | None = None, num_processes: int | None = None,
         process_id: int | None = None, *, timeout: float = 300.0) -> tuple[int, int]:
    """Join the run; returns ``(process_index, process_count)``.

    Args:
        coordinator: ``HOST:PORT`` of process 0's coordination service (``None``: detect).
        num_processes: number of processes (``None``: detect).
        process_id: this process's index (``None``: detect).
        timeout: seconds to wait for the peers (and JAX's heartbeat timeout).

    Example (two shells, the same command with ``--process-id 0`` and ``1``)::

        >>> join("127.0.0.1:4711", 2, 0)  # doctest: +SKIP
        (0, 2)
    """
    import jax

    if jax.distributed.is_initialized():
        return jax.process_index(), jax.process_count()
    try:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    except (AttributeError, KeyError, ValueError):  # an older JAX without the option
        pass
    wait = max(1, int(round(timeout)))
    where = coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS", "the detected coordinator")
    who = "this process" if process_id is None else f"process {process_id}"
    expect = "" if num_processes is None else f" of {num_processes}"
    joined = threading.Event()

    def watchdog():
        if not joined.wait(wait):
            fail(f"error: {who}{expect} could not join the run at {where} within {wait} s: a "
                 "peer is missing, failed or unreachable")

    threading.Thread(target=watchdog, name="join-watchdog", daemon=True).start()
    try:
        jax.distributed.initialize(
            coordinator, num_processes, process_id,
            initialization_timeout=wait + 30,  # the watchdog speaks first, and clearly
            heartbeat_timeout_seconds=wait, shutdown_timeout_seconds=wait)
    except RuntimeError as exc:
        raise ValueError(f"cannot join the run: {exc}") from exc
    finally:
        joined.set()
    return jax.process_index(), jax.process_count()


def fail(message: str, status: int = EXIT_PEERS) -> None:
    """Print ``message`` on stderr and end this process now (no shutdown barrier)."""
    sys.stdout.flush()
    sys.stderr.write(message.rstrip() + "\n")
    sys.stderr.flush()
    os._exit(status)


def check_arguments(args) -> None:
    """``--coordinator``, ``--num-processes`` and ``--process-id`` need ``--distributed``."""
    if not args.distributed and any(
            v is not None for v in (args.coordinator, args.num_processes, args.process_id)):
        raise ValueError("--coordinator, --num-processes and --process-id need --distributed")


def run_joined(args, body, command: str) -> int:
    """Join the run described by ``args``, then ``body(label)``; errors end every process.

    ``label`` is ``"[process i/P] "`` for log lines.  A failure that names the transport
    (a peer gone) ends this process with :data:`EXIT_PEERS`, any other with status 2, at
    once (:func:`fail`), so no process waits at JAX's shutdown barrier for a dead peer.
    """
    index, count = join(args.coordinator, args.num_processes, args.process_id,
                        timeout=args.join_timeout)
    label = f"[process {index}/{count}] "
    try:
        return body(label)
    except Exception as exc:  # a peer may be gone: end now, not at JAX's shutdown barrier
        text = str(exc)
        peer = any(w in text for w in ("Gloo", "gloo", "UNAVAILABLE", "Connection", "DEADLINE"))
        if peer:
            fail(f"{label}vntsmc {command}: error: a peer process failed or became "
                 f"unreachable ({text.splitlines()[0][:300]})")
        fail(f"{label}vntsmc {command}: error: {text}", status=2)
    return 2
