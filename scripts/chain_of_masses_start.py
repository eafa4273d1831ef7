#!/usr/bin/env python3
"""Rest position and perturbed start of examples/chain_of_masses.toml (pure Python, no numpy).

The chain of acados' examples/acados_python/chain_mass with n_mass = 5: a mass fixed at the origin,
M = 3 free masses, and an end mass whose velocity is the input. Rest: the free masses' static
equilibrium (springs and gravity) with the end at (L (M + 1) 6, 0, 0), by Newton's method; start:
the rest driven for 1 s at u = (-1, 1, 1) (acados: 5 integrator steps of 0.2 s at u_init), by RK4
with 40000 steps (halving the step changes it by about 3e-12). Prints both as TOML arrays.
"""
import math

M = 3
m, D, L, g = 0.033, 1.0, 0.033, 9.81
END_REST = [L * (M + 1) * 6, 0.0, 0.0]


def accelerations(points):
    """The M free masses' accelerations; points: the M + 1 moving points, end last."""
    forces, prev = [], [0.0, 0.0, 0.0]
    for p in points:
        d = [p[a] - prev[a] for a in range(3)]
        stretch = D / m * (1.0 - L / math.sqrt(sum(c * c for c in d)))
        forces.append([stretch * c for c in d])
        prev = p
    return [[forces[j + 1][a] - forces[j][a] - (g if a == 2 else 0.0) for a in range(3)] for j in range(M)]


def gauss_solve(A, b):
    n = len(b)
    A = [row[:] + [b[i]] for i, row in enumerate(A)]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(A[r][c]))
        A[c], A[p] = A[p], A[c]
        for r in range(c + 1, n):
            f = A[r][c] / A[c][c]
            for k in range(c, n + 1):
                A[r][k] -= f * A[c][k]
    x = [0.0] * n
    for r in reversed(range(n)):
        x[r] = (A[r][n] - sum(A[r][k] * x[k] for k in range(r + 1, n))) / A[r][r]
    return x


def rest_residual(w):
    return [c for a in accelerations([w[3 * j:3 * j + 3] for j in range(M)] + [END_REST]) for c in a]


def rest_state():
    w = []
    for j in range(M):  # evenly spaced on the line to the end, as acados' initial guess
        w += [END_REST[0] * (j + 1) / (M + 1), 0.0, 0.0]
    for _ in range(50):
        r = rest_residual(w)
        if max(abs(c) for c in r) < 1e-13:
            break
        h, J = 1e-7, [[0.0] * len(w) for _ in w]
        for k in range(len(w)):
            wp, wm = w[:], w[:]
            wp[k] += h
            wm[k] -= h
            rp, rm = rest_residual(wp), rest_residual(wm)
            for i in range(len(w)):
                J[i][k] = (rp[i] - rm[i]) / (2 * h)
        w = [a + b for a, b in zip(w, gauss_solve(J, [-c for c in r]))]
    assert max(abs(c) for c in rest_residual(w)) < 1e-12
    return w + END_REST + [0.0] * (3 * M)


def ode(x, u):
    points = [x[3 * j:3 * j + 3] for j in range(M + 1)]
    return x[3 * (M + 1):] + list(u) + [c for a in accelerations(points) for c in a]


def rk4(x, u, T, n):
    h = T / n
    for _ in range(n):
        k1 = ode(x, u)
        k2 = ode([a + h / 2 * b for a, b in zip(x, k1)], u)
        k3 = ode([a + h / 2 * b for a, b in zip(x, k2)], u)
        k4 = ode([a + h * b for a, b in zip(x, k3)], u)
        x = [a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
    return x


def toml(v):
    return "[" + ", ".join("%.12g" % c for c in v) + "]"


if __name__ == "__main__":
    rest = rest_state()
    print("xs =", toml(rest))
    print("x0 =", toml(rk4(rest, [-1.0, 1.0, 1.0], 1.0, 40000)))
