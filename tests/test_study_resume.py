"""``vntsmc study --resume``: a study killed mid-run continues to the uninterrupted result.

The study is killed (SIGKILL) as soon as its first chunk file appears; ``--resume`` must
then give a ``metrics.npz`` identical to an uninterrupted run, also when a 2-process run
(whose process 0 ends with a clear error when its peer is killed) is resumed by one
process with two host devices (the same per-device batches).
A mismatching configuration, or a new run over an unfinished one, is refused clearly.
"""

from __future__ import annotations

import functools
import signal
import time

import numpy as np
import pytest
from test_distributed import TIMEOUT, cli, finish, free_port, launch, load

_launch = launch

ARGS = ["--controller", "NTSMC2", "--realizations", "48", "--chunk", "2", "--horizon", "1",
        "--settle-time", "0.5", "--bands", "4", "--seed", "3"]


def _kill_after_first_chunk(procs, out, victims=None, timeout: float = TIMEOUT):
    """SIGKILL ``victims`` (default all) once a chunk file exists.

    Returns:
        ``(number of chunk files, [(returncode, output)] of every process)``.
    """
    deadline = time.monotonic() + timeout
    ckpt = out / "checkpoint"
    while time.monotonic() < deadline:
        if list(ckpt.glob("c00_chunk*.npz")):
            break
        assert all(p.poll() is None for p in procs), "the study ended before it was killed"
        time.sleep(0.005)
    for i in range(len(procs)) if victims is None else victims:
        procs[i].send_signal(signal.SIGKILL)
    ends = finish(procs, timeout=90)  # survivors must end by themselves, soon
    return len(list(ckpt.glob("c00_chunk*.npz"))), ends


def _assert_identical(a, b):
    assert sorted(a) == sorted(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_killed_study_resumes_to_the_uninterrupted_result(tmp_path, capsys):
    ref, out = tmp_path / "ref", tmp_path / "out"
    # The launches share a compilation cache: the first compiles, the others load (what is
    # tested is the checkpoint, and a cached program computes what a compiled one does).
    launch = functools.partial(_launch, cache=tmp_path / "xla")
    rc, text = finish([launch(cli("study", *ARGS, "--out", str(ref)))])[0]
    assert rc == 0, text[-3000:]
    assert not (ref / "checkpoint").exists()  # removed once the outputs are written

    saved, _ = _kill_after_first_chunk([launch(cli("study", *ARGS, "--out", str(out)))], out)
    assert 1 <= saved < 24 and not (out / "metrics.npz").exists()

    # a new run over the unfinished one, or a resume with other options, is refused (in
    # this process: the refusal comes before any work)
    from vntsmc_cli import main

    before = sorted((p.name, p.stat().st_mtime_ns) for p in out.rglob("*"))
    capsys.readouterr()
    assert main(["study", *ARGS, "--out", str(out)]) == 2
    assert "pass --resume" in capsys.readouterr().err
    assert main(["study", *ARGS, "--seed", "4", "--out", str(out), "--resume"]) == 2
    text = capsys.readouterr().err
    assert "cannot resume" in text and "seed" in text, text[-2000:]
    assert sorted((p.name, p.stat().st_mtime_ns) for p in out.rglob("*")) == before

    rc, text = finish([launch(cli("study", *ARGS, "--out", str(out), "--resume"))])[0]
    assert rc == 0, text[-3000:]
    assert "resuming:" in text
    _assert_identical(load(out / "metrics.npz"), load(ref / "metrics.npz"))
    assert not (out / "checkpoint").exists()


# Three launches of a two-process study (~45 s on 2 cores): slow; the single-process kill
# test above stays in the default run.
@pytest.mark.slow
def test_killed_two_process_study_resumes_on_one_process(tmp_path):
    ref, out = tmp_path / "ref", tmp_path / "out"
    args = [*ARGS[:-4], "--bands", "0", "--seed", "3"]  # no band figures: one compile less
    rc, text = finish([launch(cli("study", *args, "--out", str(ref)), devices=2)])[0]
    assert rc == 0, text[-3000:]
    coordinator = f"127.0.0.1:{free_port()}"
    procs = [launch(cli("study", *args, "--out", str(out), "--distributed", "--coordinator",
                        coordinator, "--num-processes", "2", "--process-id", str(i),
                        "--join-timeout", "60")) for i in range(2)]
    saved, ends = _kill_after_first_chunk(procs, out, victims=[1])  # process 0 survives it
    rc, text = ends[0]
    assert rc == 3 and "[process 0/2]" in text and "peer process failed" in text, text[-2000:]
    assert 1 <= saved < 24 and not (out / "metrics.npz").exists()
    rc, text = finish([launch(cli("study", *args, "--out", str(out), "--resume"), devices=2)])[0]
    assert rc == 0, text[-3000:]
    _assert_identical(load(out / "metrics.npz"), load(ref / "metrics.npz"))
