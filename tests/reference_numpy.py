"""Independent plain-NumPy ground truth for the sampled-data manipulator loop.

This module re-implements, with explicit Python loops over time and no JAX,
the closed loop of the paper's 2-DOF manipulator study (docs/equations.md §6)
under

* NTSMC   -- law (12) with the smoothing of Remark 6 (47), docs/equations.md §4;
* AVNTSMC -- law (30)-(35) with the smoothing (47), docs/equations.md §5.

It is deliberately written independently of the ``vntsmc_jax`` package so the
test suite can compare the two.  Everything is float64.

Sampling sequence at every sample k (docs/equations.md §5), t_k = k * dt:

1. measure x(t_k) = (q, q');
2. evaluate the reference qd, qd', qd'' at t_k;
3. compute u_k with the current estimates b_hat_k;
4. saturate every joint of u_k to +/- saturation (this is the applied torque);
5. b_hat_{k+1} = b_hat_k + dt * b_hat'(x(t_k), b_hat_k)   (forward Euler);
6. integrate the TRUE plant from t_k to t_k + dt with the saturated u_k held
   (zero-order hold), using ``substeps`` equal RK4 (or Euler) sub-steps.
"""

import time

import numpy as np

# --------------------------------------------------------------------------
# Paper gains, docs/equations.md §6 (paper (53)-(56))
# --------------------------------------------------------------------------

_COMMON = {"p": [9, 9], "q": [5, 5], "lam": [1.0, 1.0], "varsigma": [0.001, 0.001]}

PAPER_GAINS = {
    "NTSMC1": dict(_COMMON, b1=0.8, b2=1.8, b3=0.09),   # (53)
    "NTSMC2": dict(_COMMON, b1=2.4, b2=5.4, b3=0.27),   # (54)
    "NTSMC3": dict(_COMMON, b1=7.2, b2=16.2, b3=0.8),   # (55)
    "AVNTSMC": dict(                                    # (56)
        _COMMON,
        d1=[10.0, 1.8],
        d2=[17.0, 2.0],
        d3=[0.001, 0.001],
        b1_0=[1.0, 0.1],
        b2_0=[1.0, 0.1],
        b3_0=[0.1, 0.1],
    ),
}

PAPER_CONTROLLER_KIND = {
    "NTSMC1": "ntsmc",
    "NTSMC2": "ntsmc",
    "NTSMC3": "ntsmc",
    "AVNTSMC": "avntsmc",
}


# --------------------------------------------------------------------------
# Manipulator model, docs/equations.md §6 (paper (48))
# --------------------------------------------------------------------------

def mass_matrix(q, k):
    """Inertia matrix M(q) of (48); k = (k1, ..., k5)."""
    k1, k2, k3 = k[0], k[1], k[2]
    c2 = np.cos(q[1])
    return np.array([[k1 + 2.0 * k2 * c2, k3 + k2 * c2],
                     [k3 + k2 * c2, k3]], dtype=np.float64)


def coriolis_matrix(q, dq, k, coriolis="paper"):
    """Coriolis matrix C(q, q') of (48).

    ``"paper"``:       [[-h q2', -h q2'], [h q1', 0]]             (paper (48))
    ``"christoffel"``: [[-h q2', -h (q1' + q2')], [h q1', 0]]      (docs/equations.md §6 option)
    with h = k2 sin q2.
    """
    h = k[1] * np.sin(q[1])
    if coriolis == "paper":
        return np.array([[-h * dq[1], -h * dq[1]],
                         [h * dq[0], 0.0]], dtype=np.float64)
    if coriolis == "christoffel":
        return np.array([[-h * dq[1], -h * (dq[0] + dq[1])],
                         [h * dq[0], 0.0]], dtype=np.float64)
    raise ValueError(f"coriolis must be 'paper' or 'christoffel', got {coriolis!r}")


def gravity(q, k):
    """Gravity vector g(q) of (48)."""
    k4, k5 = k[3], k[4]
    s12 = np.sin(q[0] + q[1])
    return np.array([k4 * np.sin(q[0]) + k5 * s12, k5 * s12], dtype=np.float64)


def plant_acceleration(q, dq, tau, k, coriolis="paper"):
    """q'' from M(q) q'' + C(q, q') q' + g(q) = tau (48), friction D = 0."""
    M = mass_matrix(q, k)
    C = coriolis_matrix(q, dq, k, coriolis)
    rhs = tau - C @ dq - gravity(q, k)
    return np.linalg.solve(M, rhs)


def plant_rhs(x, tau, k, coriolis="paper"):
    """State derivative of x = [q1, q2, q1', q2'] with torque tau held."""
    q, dq = x[:2], x[2:]
    ddq = plant_acceleration(q, dq, tau, k, coriolis)
    return np.concatenate([dq, ddq])


def rk4_step(x, tau, h, k, coriolis="paper"):
    """One classical RK4 step of size h with tau held (zero-order hold)."""
    f1 = plant_rhs(x, tau, k, coriolis)
    f2 = plant_rhs(x + 0.5 * h * f1, tau, k, coriolis)
    f3 = plant_rhs(x + 0.5 * h * f2, tau, k, coriolis)
    f4 = plant_rhs(x + h * f3, tau, k, coriolis)
    return x + (h / 6.0) * (f1 + 2.0 * f2 + 2.0 * f3 + f4)


def euler_step(x, tau, h, k, coriolis="paper"):
    """One forward-Euler step of size h with tau held."""
    return x + h * plant_rhs(x, tau, k, coriolis)


def energy(q, dq, k):
    """Mechanical energy 1/2 q'^T M q' - k4 cos q1 - k5 cos(q1 + q2) (docs/equations.md §8)."""
    M = mass_matrix(q, k)
    return 0.5 * dq @ M @ dq - k[3] * np.cos(q[0]) - k[4] * np.cos(q[0] + q[1])


# --------------------------------------------------------------------------
# Reference trajectory, paper (52)
# --------------------------------------------------------------------------

def reference(t):
    """qd = [sin pi t, sin pi t] with analytic first and second derivatives."""
    pi = np.pi
    qd = np.array([np.sin(pi * t), np.sin(pi * t)], dtype=np.float64)
    dqd = np.array([pi * np.cos(pi * t), pi * np.cos(pi * t)], dtype=np.float64)
    ddqd = np.array([-pi * pi * np.sin(pi * t), -pi * pi * np.sin(pi * t)], dtype=np.float64)
    return qd, dqd, ddqd


# --------------------------------------------------------------------------
# Fractional powers, docs/equations.md §2
# --------------------------------------------------------------------------

def sig(x, a):
    """sig(x, a) = sign(x) |x|^a, elementwise; sig(0, a) = 0 for a > 0 (docs/equations.md §2)."""
    return np.sign(x) * np.abs(x) ** a


def abspow(x, a):
    """|x|^a, elementwise (the 'even' power eps'^(p/q - 1) of docs/equations.md §2)."""
    return np.abs(x) ** a


def _check_exponents(p, q):
    """p_i, q_i positive odd integers with 1 < p_i/q_i < 2 (docs/equations.md §2)."""
    for pi_, qi_ in zip(p, q):
        if float(pi_) != int(pi_) or float(qi_) != int(qi_):
            raise ValueError(f"p, q must be integers, got p={pi_}, q={qi_}")
        pi_, qi_ = int(pi_), int(qi_)
        if pi_ <= 0 or qi_ <= 0 or pi_ % 2 == 0 or qi_ % 2 == 0:
            raise ValueError(f"p, q must be positive odd integers, got p={pi_}, q={qi_}")
        if not (1.0 < pi_ / qi_ < 2.0):
            raise ValueError(f"need 1 < p/q < 2, got p/q = {pi_}/{qi_}")


def matrix_norm(A, norm="2"):
    """Matrix norm used for ||D J2||, ||D||, ||J2|| (docs/equations.md §4): spectral or Frobenius.

    A non-finite matrix (a run that has already diverged) gives NaN instead of
    letting the SVD raise, so a diverged run propagates NaN like the JAX code.
    """
    if not np.all(np.isfinite(A)):
        return np.nan
    if norm == "2":
        return np.linalg.norm(A, 2)
    if norm == "fro":
        return np.linalg.norm(A, "fro")
    raise ValueError(f"norm must be '2' or 'fro', got {norm!r}")


# --------------------------------------------------------------------------
# Controller, docs/equations.md §3-5, manipulator form of section 6
# --------------------------------------------------------------------------

def controller_step(controller, gains_arr, bhat, q, dq, qd, dqd, ddqd, k_model,
                    coriolis="paper", coriolis_velocity="measured", norm="2"):
    """One sample of NTSMC (12)+(47) or AVNTSMC (30)-(35)+(47).

    Returns (u, s, bhat_rate): the UNSATURATED control, the sliding variable
    and the rate b_hat' (3, 2) of the estimates (zero for NTSMC).
    """
    p, qq, lam, vs = gains_arr["p"], gains_arr["q"], gains_arr["lam"], gains_arr["varsigma"]
    r = p / qq                                   # Upsilon = diag(r)  (13)

    # Manipulator in the form of docs/equations.md §1: x1 = q, x2 = q', f1 = x2.
    x1, x2 = q, dq
    f1 = x2
    J1 = np.zeros((2, 2))                        # d f1 / d x1
    J2 = np.eye(2)                               # d f1 / d x2

    # Nominal model: G0 = M0^-1, f2_0 = -M0^-1 (C0 v + g0).
    M0 = mass_matrix(q, k_model)
    C0 = coriolis_matrix(q, dq, k_model, coriolis)
    if coriolis_velocity == "measured":
        cor_term = C0 @ dq                       # default (docs/equations.md §4): C0(q, q') q'
    elif coriolis_velocity == "desired":
        cor_term = C0 @ dqd                      # paper (50)-(51) literal: C0(q, q') qd'
    else:
        raise ValueError("coriolis_velocity must be 'measured' or 'desired', "
                         f"got {coriolis_velocity!r}")
    f2_0 = -np.linalg.solve(M0, cor_term + gravity(q, k_model))
    G0 = np.linalg.inv(M0)

    # Errors (10) and sliding surface (9)/(49), docs/equations.md §3.
    eps = x1 - qd
    deps = f1 - dqd
    s = eps + lam * sig(deps, r)
    xi = abspow(deps, r - 1.0)
    D = np.diag(xi)

    # Smoothed switching vector (47).
    sxi = s * xi
    Psi = sxi / (np.abs(sxi) + vs) ** 2

    norm_s = np.linalg.norm(s)
    norm_x1 = np.linalg.norm(x1)
    norm_x2 = np.linalg.norm(x2)

    # Common terms J1 f1 + J2 f2_0 + Upsilon^-1 Lambda^-1 sig(eps', 2 - r) - x1d''.
    rest = J1 @ f1 + J2 @ f2_0 + sig(deps, 2.0 - r) / (r * lam) - ddqd

    if controller == "ntsmc":
        b1, b2, b3 = bhat[0, 0], bhat[1, 0], bhat[2, 0]
        Gamma = b1 + b2 * norm_x1 + b3 * norm_x2 ** 2          # scalar bound (6)
        w = Psi * norm_s * matrix_norm(D @ J2, norm) * Gamma + rest
        rate = np.zeros((3, 2))
    elif controller == "avntsmc":
        Gamma_hat = bhat[0] + bhat[1] * norm_x1 + bhat[2] * norm_x2 ** 2   # (32)
        normD = matrix_norm(D, norm)
        normJ2 = matrix_norm(J2, norm)
        kappa = np.diag(Psi)
        w = kappa @ Gamma_hat * norm_s * normD * normJ2 + rest             # (30)
        common = r * lam * norm_s * normD * normJ2
        rate = np.stack([
            gains_arr["d1"] * common,                                       # (33)
            gains_arr["d2"] * common * norm_x1,                             # (34)
            gains_arr["d3"] * common * norm_x2 ** 2,                        # (35)
        ])
    else:
        raise ValueError(f"controller must be 'ntsmc' or 'avntsmc', got {controller!r}")

    # u = -(J2 G0)^+ w; J2 G0 is square and nonsingular, so solve (= -M0 w here).
    u = -np.linalg.solve(J2 @ G0, w)
    return u, s, rate


def _prepare_gains(controller, gains):
    """Convert the gains dict to float64 arrays and the initial b_hat (3, 2)."""
    g = {}
    for key in ("p", "q", "lam", "varsigma"):
        g[key] = np.asarray(gains[key], dtype=np.float64).reshape(2)
    _check_exponents(g["p"], g["q"])
    if controller == "ntsmc":
        b = np.array([float(gains["b1"]), float(gains["b2"]), float(gains["b3"])])
        bhat0 = np.stack([b, b], axis=1)                        # broadcast to both joints
    elif controller == "avntsmc":
        for key in ("d1", "d2", "d3"):
            g[key] = np.asarray(gains[key], dtype=np.float64).reshape(2)
        bhat0 = np.stack([np.asarray(gains[key], dtype=np.float64).reshape(2)
                          for key in ("b1_0", "b2_0", "b3_0")])
    else:
        raise ValueError(f"controller must be 'ntsmc' or 'avntsmc', got {controller!r}")
    return g, bhat0


# --------------------------------------------------------------------------
# Closed loop
# --------------------------------------------------------------------------

def simulate_reference(controller, gains, horizon, *, dt=5e-4, q0=(0.5, 0.5), dq0=(2.2, 0.0),
                       k_true=(8.77, 0.51, 0.76, 74.48, 6.174),
                       k_model=(8.77, 0.51, 0.76, 97.0, 6.174), saturation=80.0,
                       coriolis="paper", coriolis_velocity="measured", norm="2", substeps=1,
                       integrator="rk4"):
    """Returns dict of float64 numpy arrays: t (N,), q (N,2), dq (N,2), qd (N,2), e (N,2),
    s (N,2), tau (N,2), bhat (N,3,2)."""
    if integrator == "rk4":
        step = rk4_step
    elif integrator == "euler":
        step = euler_step
    else:
        raise ValueError(f"integrator must be 'rk4' or 'euler', got {integrator!r}")
    if coriolis not in ("paper", "christoffel"):
        raise ValueError(f"coriolis must be 'paper' or 'christoffel', got {coriolis!r}")
    substeps = int(substeps)
    if substeps < 1:
        raise ValueError("substeps must be >= 1")

    dt = float(dt)
    k_true = np.asarray(k_true, dtype=np.float64)
    k_model = np.asarray(k_model, dtype=np.float64)
    g, bhat = _prepare_gains(controller, gains)

    N = int(round(horizon / dt))
    out = {
        "t": np.zeros(N), "q": np.zeros((N, 2)), "dq": np.zeros((N, 2)),
        "qd": np.zeros((N, 2)), "e": np.zeros((N, 2)), "s": np.zeros((N, 2)),
        "tau": np.zeros((N, 2)), "bhat": np.zeros((N, 3, 2)),
    }

    x = np.concatenate([np.asarray(q0, dtype=np.float64), np.asarray(dq0, dtype=np.float64)])
    h = dt / substeps
    for kk in range(N):
        tk = kk * dt
        q, dq = x[:2].copy(), x[2:].copy()                     # 1. measure x(t_k)
        qd, dqd, ddqd = reference(tk)                          # 2. reference at t_k
        u, s, rate = controller_step(controller, g, bhat, q, dq, qd, dqd, ddqd, k_model,
                                     coriolis, coriolis_velocity, norm)   # 3. law with b_hat_k
        tau = np.clip(u, -saturation, saturation)              # 4. saturation

        out["t"][kk] = tk
        out["q"][kk] = q
        out["dq"][kk] = dq
        out["qd"][kk] = qd
        out["e"][kk] = q - qd
        out["s"][kk] = s
        out["tau"][kk] = tau
        out["bhat"][kk] = bhat

        bhat = bhat + dt * rate                                # 5. forward Euler on (33)-(35)
        for _ in range(substeps):                              # 6. true plant, ZOH
            x = step(x, tau, h, k_true, coriolis)
    return out


if __name__ == "__main__":
    horizon = 2.0
    for name, gains in PAPER_GAINS.items():
        t0 = time.perf_counter()
        res = simulate_reference(PAPER_CONTROLLER_KIND[name], gains, horizon)
        elapsed = time.perf_counter() - t0
        late = res["t"] >= 1.5
        max_e = np.max(np.abs(res["e"][late]), axis=0)
        peak_tau = np.max(np.abs(res["tau"]), axis=0)
        finite = all(np.all(np.isfinite(v)) for v in res.values())
        print(f"{name:8s} max|e|[1.5,2]s = ({max_e[0]:.3e}, {max_e[1]:.3e}) rad  "
              f"peak|tau| = ({peak_tau[0]:.3f}, {peak_tau[1]:.3f}) N m  "
              f"finite={finite}  runtime={elapsed:.2f} s")
