"""``vntsmc bench``: throughput of the batched study against a plain NumPy loop."""

from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--batch", type=int, nargs="+", default=[1, 64, 1024], metavar="B",
                   help="batch sizes (default: 1 64 1024)")
    p.add_argument("--horizon", type=float, default=4.0, metavar="SECONDS",
                   help="simulated time (default 4 s = 8000 steps at 0.5 ms)")
    p.add_argument("--dtype", choices=("float32", "float64"), default="float64")
    p.add_argument("--no-grad", action="store_true", help="skip the value_and_grad timing")
    p.add_argument("--direct-disturbance", action="store_true",
                   help="time the study step with the disturbance evaluated directly at every "
                        "RK4 stage (sin/cos each time) instead of advanced by rotation")
    p.add_argument("--schedule-knots", type=int, default=16, metavar="K",
                   help="also time the tuner's gradient of a K-knot time schedule of the "
                        "gains (default 16; 0: skip)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object per configuration (and nothing else on stdout)")
    p.add_argument("--out", default="results/bench", metavar="DIR",
                   help="where bench.json is written (default results/bench)")
    p.add_argument("--host-devices", type=int, default=None, metavar="N",
                   help="split the CPU into N XLA host devices so the sharded batch runs on "
                        "N cores (default: the number of CPU cores; 1 = one device)")


def use_host_devices(count: int | None = None) -> bool:
    """Ask XLA for ``count`` CPU devices (default ``os.cpu_count()``), for this process only.

    The benchmark shards its batch over ``jax.devices()``; on a CPU-only host XLA
    otherwise exposes one device and runs the scan on one core.  The flag
    (``--xla_force_host_platform_device_count`` in ``XLA_FLAGS``) is read when JAX creates
    its CPU backend, i.e. at the first ``jax.devices()`` or array operation, so this must
    run before that: importing JAX and setting ``jax.config`` options (as the ``vntsmc``
    command does first) is fine.  JAX has no public way to ask whether its backends already
    exist, so :func:`run` checks afterwards that the device count is the one asked for.
    A value already in ``XLA_FLAGS`` wins.

    Returns:
        Whether the flag was set here.
    """
    import os

    count = (os.cpu_count() or 1) if count is None else count
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return False
    os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={count}".strip()
    return True


def run(args) -> int:
    import sys
    from pathlib import Path

    if any(b < 1 for b in args.batch):
        raise ValueError("--batch sizes must be >= 1")
    if args.schedule_knots < 0:
        raise ValueError("--schedule-knots must be >= 0")
    if args.host_devices is not None and args.host_devices < 1:
        raise ValueError("--host-devices must be >= 1")
    asked = use_host_devices(args.host_devices)

    import os

    import jax

    want = (os.cpu_count() or 1) if args.host_devices is None else args.host_devices
    if asked and jax.default_backend() == "cpu" and jax.device_count() != want:
        print(f"note: JAX was initialized before --host-devices could take effect: "
              f"{jax.device_count()} device(s), not {want}", file=sys.stderr)

    from .jobs.bench import run_benchmark

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    results = run_benchmark(tuple(args.batch), args.horizon, args.dtype, grad=not args.no_grad,
                            progress=log, direct_disturbance=args.direct_disturbance,
                            schedule_knots=args.schedule_knots)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(results, indent=2) + "\n")
    for r in results:
        if args.json:
            print(json.dumps(r))
        else:
            line = (f"batch {r['batch']:5d}: {r['forward_realization_steps_per_s'] / 1e6:7.3f} M "
                    f"realization-steps/s ({r['speedup_vs_numpy']:,.0f}x NumPy), forward "
                    f"{r['forward_s']:.2f} s on {r['devices']} device(s), compile "
                    f"{r['compile_s']:.1f} s (warm {r['compile_warm_s']:.1f} s); study "
                    f"{r['study_realization_steps_per_s'] / 1e6:.3f} M/s "
                    f"({r['study_over_forward']:.0%} of forward, disturbance by "
                    f"{r['study_disturbance']})")
            if "value_and_grad_s" in r:
                mb = (r["grad_peak_bytes"] or 0) / 2**20
                line += (f", value_and_grad {r['value_and_grad_s']:.2f} s "
                         f"({r['grad_over_forward']:.2f}x), grad peak {mb:.0f} MiB, grad "
                         f"compile {r['grad_compile_s']:.1f} s (warm "
                         f"{r['grad_compile_warm_s']:.1f} s from the export cache, "
                         f"{r['grad_compile_warm_retrace_s']:.1f} s retraced)")
            if "schedule_grad_compile_s" in r:
                line += (f"; {r['schedule_knots']}-knot schedule: gradient "
                         f"{r['schedule_grad_over_forward']:.2f}x its forward, compile "
                         f"{r['schedule_grad_compile_s']:.1f} s (warm "
                         f"{r['schedule_grad_compile_warm_s']:.1f} s)")
            print(line)
    print(f"wrote {out / 'bench.json'}", file=sys.stderr)
    return 0
