"""``vntsmc bench``: the batch is sharded over the requested number of host devices."""

from __future__ import annotations

import json
import os
import subprocess
import sys


def _bench(tmp_path, *extra):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    code = "import sys; from vntsmc_cli import main; sys.exit(main(sys.argv[1:]))"
    cmd = [sys.executable, "-c", code, "bench", "--batch", "3", "2", "--horizon", "0.005",
           "--no-grad", "--json", "--out", str(tmp_path), *extra]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, check=True)
    return [json.loads(line) for line in out.stdout.splitlines()]


def test_bench_uses_requested_host_devices(tmp_path):
    two = _bench(tmp_path, "--host-devices", "2")
    one = _bench(tmp_path, "--host-devices", "1")
    assert [r["devices"] for r in two] == [2, 2] and [r["devices"] for r in one] == [1, 1]
    for r, batch in zip(two + one, [3, 2, 3, 2], strict=True):
        assert r["batch"] == batch and r["steps"] == 10
        assert r["forward_realization_steps_per_s"] > 0 and not r["recompiled"]
