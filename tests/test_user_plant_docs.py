"""The user-plant recipe in docs/user_plants.md runs as written and does what it says."""

import re
from pathlib import Path

import numpy as np

DOC = Path(__file__).resolve().parents[1] / "docs" / "user_plants.md"


def test_recipe_runs_top_to_bottom(tmp_path, monkeypatch, capsys):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) >= 4
    source = "\n".join(blocks).replace("/tmp/pendulum_gains.json", str(tmp_path / "g.json"))
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(source, str(DOC), "exec"), ns)  # noqa: S102 - our own documentation
    out = capsys.readouterr().out
    assert "objective" in out
    # 1-DOF pendulum: an n-order plant with no library change.
    assert ns["pendulum"].n == 1 and ns["pendulum"].mechanical is None
    # Simulation tracks (the reference amplitude is 0.5 rad, the initial error 0.6 rad).
    late = np.asarray(ns["traj"].t) >= 2.0
    assert np.abs(np.asarray(ns["traj"].e)[late]).max() < 0.05
    # The batched study ran every plant without divergence.
    assert ns["trajs"].e.shape[0] == 64 and not np.asarray(ns["trajs"].diverged).any()
    # Tuning lowered its objective and wrote the public JSON format.
    assert ns["after"] < 0.9 * ns["before"]
    assert (tmp_path / "g.json").exists()
    # Independent check of the pendulum model against its equation of motion.
    p, x1, x2, u = ns["true_params"], np.array([0.3]), np.array([-0.2]), np.array([0.7])
    ml2 = float(p.mass) * float(p.length) ** 2
    want = (u - float(p.damping) * x2 - float(p.mass) * float(p.gravity) * float(p.length)
            * np.sin(x1)) / ml2
    got = ns["pendulum"].x2_dot(p, x1, x2, u)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-14)
