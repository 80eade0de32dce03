"""The attack's gradient program: value-and-grad over ``z`` against a forward batch, for variants.

The attack (:mod:`tuning.attack`) charges a realization's badness with its gradient
``GRAD_COST`` forward rollouts: the seconds of a value-and-grad batch of 16 plants over those
of the forward batch of 16 (the methods' batch sizes).  This measures that ratio, in one
process and alternating the programs in rounds (like with like on a shared machine), for
variants of the gradient program over ``z``:

* ``checkpoint``: reverse mode through the streaming scan checkpointed in blocks of
  ``m ≈ √N`` samples (the library's default for every gradient): the reverse pass
  recomputes every block once more;
* ``no-checkpoint``: reverse mode keeping every sample's residuals (memory ``O(N)`` per
  plant: 16 plants of an 8000-sample horizon);
* ``jacfwd``: forward mode, ``jax.jacfwd`` over ``z`` (``d`` vmapped JVPs, no reverse pass);
* ``block=M``: reverse mode, checkpointed blocks of ``M`` samples.

Gains: ``--presets`` (the paper's four) at ``--preset-scale`` and ``--runs`` folders (each a
``vntsmc tune`` run folder: its ``constant_gains.json`` and ``tuned_gains.json``) at
``--scale``.  Per gains and variant: the best and median seconds of ``--rounds`` calls, the
ratio to the forward batch's best (and median), the compile seconds and XLA's temporary
bytes; the largest difference of each variant's badness and gradient from the first
variant's (relative to the row's largest gradient component); and central differences
(step ``--fd-step``) of the badness along ``--fd-coords`` against every variant's gradient.
The load average (``os.getloadavg``) is recorded before and after each gains.

    python benchmarks/attack_grad_variants.py --presets --runs results/td/seed0 \\
        --variants checkpoint,no-checkpoint,jacfwd,block=400 --rounds 5 --out DIR
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def build(target, variant: str):
    """The jitted, vmapped ``(b, diverged, ∂b/∂z)`` program of ``variant`` (module docs)."""
    import jax
    import jax.numpy as jnp

    from tuning.attack import _one

    if variant == "jacfwd":
        def vg(g, s, z):
            def f(zz):
                b, bad = _one(target, g, s, zz)
                return b, (b, bad)

            grad, (b, bad) = jax.jacfwd(f, has_aux=True)(z)
            ok = jnp.all(jnp.isfinite(grad)) & ~bad
            return b, bad, jnp.where(ok, grad, jnp.zeros_like(grad))
    else:
        if variant == "checkpoint":
            kw = {"checkpoint": True}
        elif variant == "no-checkpoint":
            kw = {"checkpoint": False}
        elif variant.startswith("block="):
            kw = {"checkpoint": True, "block": int(variant.partition("=")[2])}
        else:
            raise SystemExit(f"unknown variant {variant!r}")

        def vg(g, s, z):
            (b, bad), grad = jax.value_and_grad(lambda zz: _one(target, g, s, zz, **kw),
                                                has_aux=True)(z)
            ok = jnp.all(jnp.isfinite(grad)) & ~bad
            return b, bad, jnp.where(ok, grad, jnp.zeros_like(grad))

    return jax.jit(jax.vmap(vg, in_axes=(None, None, 0)))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--presets", action="store_true")
    p.add_argument("--preset-scale", type=float, default=1.0)
    p.add_argument("--runs", nargs="+", default=[])
    p.add_argument("--scale", type=float, default=1.5)
    p.add_argument("--variants", default="checkpoint,no-checkpoint,jacfwd")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--horizon", type=float, default=None)
    p.add_argument("--fd-coords", default="sin.amp[0,0];noise.phase[0,0]",
                   help="coordinate names, separated by ;")
    p.add_argument("--fd-step", type=float, default=1e-6)
    p.add_argument("--out", default="results/attack_grad_variants")
    args = p.parse_args(argv)

    from vntsmc_cli._jax_setup import configure_jax

    configure_jax()
    import jax

    import vntsmc_jax as vj
    from tuning.attack import _compiled, _scale, attack_target
    from vntsmc_jax.uncertainty import uncertainty_box

    sc = vj.get_scenario("arm")
    cases = []
    if args.presets:
        cases += [(f"paper-{k}", v, args.preset_scale) for k, v in sc.gains.items()]
    for d in args.runs:
        d = Path(d)
        for label, f in (("constant", "constant_gains.json"), ("schedule", "tuned_gains.json")):
            cases.append((f"{d.name}:{label}", vj.load_gains(d / f, n=sc.plant.n), args.scale))
    variants = args.variants.split(",")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, progs = [], {}
    rng = np.random.default_rng(0)
    for gname, g, scale in cases:
        load0 = os.getloadavg()
        box = uncertainty_box(sc, scale=scale)
        target = attack_target(sc, g, box, horizon=args.horizon)
        s = _scale(target)
        z = rng.uniform(-0.9, 0.9, (args.batch, box.dim))
        fwd = _compiled(target, "forward")
        t0 = time.perf_counter()
        jax.block_until_ready(fwd(g, s, z))
        fwd_first = time.perf_counter() - t0
        rec = {"gains": gname, "scale": scale, "program": str(target.program),
               "num_steps": target.loop.num_steps, "batch": args.batch,
               "forward_first_call_s": fwd_first, "variants": {}}
        for v in variants:
            key = (target.program, v)
            if key not in progs:
                fn = build(target, v)
                t0 = time.perf_counter()
                comp = fn.lower(g, s, z).compile()
                ma = comp.memory_analysis()
                progs[key] = (comp, time.perf_counter() - t0,
                              None if ma is None else int(ma.temp_size_in_bytes))
                jax.block_until_ready(comp(g, s, z))
            comp, cs, temp = progs[key]
            rec["variants"][v] = {"compile_s": cs, "temp_bytes": temp, "times": []}
        rec["forward_times"] = []
        for _ in range(args.rounds):
            t0 = time.perf_counter()
            jax.block_until_ready(fwd(g, s, z))
            rec["forward_times"].append(time.perf_counter() - t0)
            for v in variants:
                comp = progs[(target.program, v)][0]
                t0 = time.perf_counter()
                jax.block_until_ready(comp(g, s, z))
                rec["variants"][v]["times"].append(time.perf_counter() - t0)
        f_best, f_med = min(rec["forward_times"]), float(np.median(rec["forward_times"]))
        ref = None
        # central differences of the forward program along the named coordinates
        idx = [box.index(c) for c in args.fd_coords.split(";") if c]
        fd = {}
        for j in idx:
            e = np.zeros(box.dim)
            e[j] = args.fd_step
            bp, _ = fwd(g, s, z + e)
            bm, _ = fwd(g, s, z - e)
            fd[box.names[j]] = (np.asarray(bp) - np.asarray(bm)) / (2 * args.fd_step)
        b_fwd, bad_fwd = (np.asarray(a) for a in fwd(g, s, z))
        for v in variants:
            r = rec["variants"][v]
            comp = progs[(target.program, v)][0]
            b, bad, gr = (np.asarray(a) for a in comp(g, s, z))
            r["best_s"], r["median_s"] = min(r["times"]), float(np.median(r["times"]))
            r["ratio"], r["ratio_median"] = r["best_s"] / f_best, r["median_s"] / f_med
            r["badness_max_abs_diff_vs_forward"] = float(np.max(np.abs(b - b_fwd)))
            r["diverged"] = int(np.sum(bad))
            if ref is None:
                ref = (b, gr)
            scale_g = np.maximum(np.max(np.abs(ref[1]), axis=1), 1e-300)
            r["badness_max_abs_diff"] = float(np.max(np.abs(b - ref[0])))
            r["grad_max_rel_diff"] = float(np.max(np.max(np.abs(gr - ref[1]), axis=1) / scale_g))
            r["fd"] = {}
            for j in idx:
                name = box.names[j]
                den = np.maximum(np.abs(fd[name]), 1e-12)
                rel = np.abs(gr[:, j] - fd[name]) / den
                r["fd"][name] = {"median_rel_diff": float(np.median(rel)),
                                 "max_rel_diff": float(np.max(rel))}
        rec["forward_best_s"], rec["forward_median_s"] = f_best, f_med
        rec["load_before"], rec["load_after"] = list(load0), list(os.getloadavg())
        rows.append(rec)
        vj.io.atomic_write_text(out / "attack_grad_variants.json",
                                json.dumps({"argv": sys.argv[1:], "rows": rows}, indent=1))
        cells = ", ".join(
            f"{v} {rec['variants'][v]['ratio']:.2f} ({rec['variants'][v]['ratio_median']:.2f}"
            f" med; compile {rec['variants'][v]['compile_s']:.0f} s; grad diff "
            f"{rec['variants'][v]['grad_max_rel_diff']:.1e})" for v in variants)
        print(f"{gname} scale {scale:g}: forward {f_best * 1e3:.0f} ms; grad/forward {cells}; "
              f"load {load0[0]:.2f} -> {rec['load_after'][0]:.2f}", flush=True)
        for v in variants:
            print(f"    {v} fd: " + "; ".join(
                f"{k} median {x['median_rel_diff']:.1e} max {x['max_rel_diff']:.1e}"
                for k, x in rec["variants"][v]["fd"].items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
