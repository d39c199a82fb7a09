"""The paper's refinement (eq. 10-13) written again from the paper in Python and solved with
SciPy's MINPACK Levenberg-Marquardt, beside `monocatch estimate` on the same measurements.

Usage: estimator_vs_scipy.py MONOCATCH_BINARY [MEASUREMENTS.jsonl]

Without a measurement file, a throw is generated (seeded): the ball follows eq. 12 with the
paper's ball, seen at 140 fps from a camera that runs the initial 50 cm baseline and looks at it,
with 0.2 px of noise. Prints both solutions, their difference against the noise (the standard
deviations monocatch reports), and both times.
"""

import json
import math
import subprocess
import sys
import tempfile
import time

import numpy as np
from scipy.optimize import least_squares

# The paper's ball and camera (section VIII-A), world frame z up.
FOCAL_PX = 1550.0
PRINCIPAL_PX = (255.5, 183.5)
DIAMETER_M = 0.085
MASS_KG = 0.032
DRAG_COEFFICIENT = 0.45
AIR_DENSITY = 1.293
GRAVITY = np.array([0.0, 0.0, -9.81])
# k of eq. 12 with the cross-section pi*d^2/4: 1/2 * rho * c_w * A / m.
DRAG_PER_M = 0.5 * AIR_DENSITY * DRAG_COEFFICIENT * math.pi * DIAMETER_M**2 / 4.0 / MASS_KG
CONTACT_HEIGHT_M = DIAMETER_M / 2.0
BOUNCE_GAIN = np.array([0.55, 0.2, -0.785])
BOUNCE_OFFSET = np.zeros(3)
MAX_STEP_S = 0.01


def acceleration(v):
    """Eq. 12: g - k |v| v."""
    return GRAVITY - DRAG_PER_M * np.linalg.norm(v) * v


def rk4(p, v, h):
    a1 = acceleration(v)
    v2 = v + 0.5 * h * a1
    a2 = acceleration(v2)
    v3 = v + 0.5 * h * a2
    a3 = acceleration(v3)
    v4 = v + h * a3
    a4 = acceleration(v4)
    return p + h / 6.0 * (v + 2 * v2 + 2 * v3 + v4), v + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)


def advance(p, v, h):
    """Integrates over h in equal steps of at most MAX_STEP_S, bouncing (eq. 13) on the floor."""
    steps = max(1, math.ceil(h / MAX_STEP_S))
    dt = h / steps
    for _ in range(steps):
        q, w = rk4(p, v, dt)
        if p[2] >= CONTACT_HEIGHT_M > q[2]:
            lo, hi = 0.0, dt
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if rk4(p, v, mid)[0][2] >= CONTACT_HEIGHT_M:
                    lo = mid
                else:
                    hi = mid
            p, v = rk4(p, v, lo)
            p[2] = CONTACT_HEIGHT_M
            v = BOUNCE_GAIN * v + BOUNCE_OFFSET
            q, w = rk4(p, v, dt - lo)
        p, v = q, w
    return p, v


def positions(p0, v0, times):
    """The ball at each measurement time, integrated one interval after the other."""
    p, v, t = np.array(p0, float), np.array(v0, float), 0.0
    out = []
    for tk in times:
        if tk > t:
            p, v = advance(p, v, tk - t)
            t = tk
        out.append(p.copy())
    return out


def quaternion_xyzw(r):
    """The unit quaternion [x, y, z, w] of a rotation matrix."""
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2.0, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2.0, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2.0, r[1, 0] - r[0, 1])
    return [x, y, z, w]


def rotation_of(q):
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def generate(path, seed=3):
    """A flying throw seen from the moving camera, written as a measurement file."""
    rng = np.random.default_rng(seed)
    p0, v0 = np.array([6.5, 0.1, 1.8]), np.array([-6.2, -0.15, 2.6])
    times = [k / 140.0 for k in range(int(0.7 * 140) + 1)]
    truth = positions(p0, v0, times)
    aims = positions(p0, v0, [max(0.0, t - 0.02) for t in times])
    with open(path, "w") as f:
        for t, ball, aim in zip(times, truth, aims):
            centre = np.array([0.2, -0.25 + 0.5 * min(t / 0.5, 1.0), 1.1])
            zc = (aim - centre) / np.linalg.norm(aim - centre)
            xc = np.cross(zc, [0.0, 0.0, 1.0])
            xc /= np.linalg.norm(xc)
            yc = np.cross(zc, xc)
            r = np.column_stack([xc, yc, zc])
            pc = r.T @ (ball - centre)
            u = PRINCIPAL_PX[0] + FOCAL_PX * pc[0] / pc[2] + rng.normal(0.0, 0.2)
            w = PRINCIPAL_PX[1] + FOCAL_PX * pc[1] / pc[2] + rng.normal(0.0, 0.2)
            line = {
                "time_s": t,
                "centre_x_px": u,
                "centre_y_px": w,
                "radius_px": FOCAL_PX * DIAMETER_M / 2.0 / pc[2],
                "camera_position_m": centre.tolist(),
                "camera_rotation_xyzw": quaternion_xyzw(r),
            }
            f.write(json.dumps(line) + "\n")
    return np.concatenate([p0, v0])


def load(path):
    rows = [json.loads(l) for l in open(path) if l.strip() and not l.startswith("#")]
    times = np.array([r["time_s"] for r in rows])
    s = np.array([[(r["centre_x_px"] - PRINCIPAL_PX[0]) / FOCAL_PX,
                   (r["centre_y_px"] - PRINCIPAL_PX[1]) / FOCAL_PX] for r in rows])
    centres = np.array([r["camera_position_m"] for r in rows])
    rotations = [rotation_of(r["camera_rotation_xyzw"]) for r in rows]
    return times, s, centres, rotations


def linear_start(times, s, centres, rotations):
    """Eq. 8-9: two planes per ray, the drag-free parabola, least squares."""
    a, b = [], []
    for t, sk, c, r in zip(times, s, centres, rotations):
        for n in (r @ [1.0, 0.0, -sk[0]], r @ [0.0, 1.0, -sk[1]]):
            n = n / np.linalg.norm(n)
            a.append(np.concatenate([n, n * t]))
            b.append(n @ (c - 0.5 * GRAVITY * t * t))
    return np.linalg.lstsq(np.array(a), np.array(b), rcond=None)[0]


def residuals(x, times, s, centres, rotations):
    """Eq. 10-11: predicted minus measured normalised image coordinates."""
    out = []
    for p, sk, c, r in zip(positions(x[:3], x[3:], times), s, centres, rotations):
        pc = r.T @ (p - c)
        z = max(pc[2], 0.01)
        out.extend([pc[0] / z - sk[0], pc[1] / z - sk[1]])
    return np.array(out)


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    binary = sys.argv[1]
    truth = None
    if len(sys.argv) > 2:
        path = sys.argv[2]
    else:
        path = tempfile.NamedTemporaryFile(suffix=".jsonl", delete=False).name
        truth = generate(path)
        print(f"generated {path}")

    data = load(path)
    started = time.perf_counter()
    start = linear_start(*data)
    fit = least_squares(residuals, start, method="lm", args=data, xtol=1e-10, ftol=1e-10)
    scipy_secs = time.perf_counter() - started

    # The covariance (beyond the paper, off by default) says what "within the noise" means; the
    # spin (beyond the paper, on by default) is left out, so that both solve eq. 10 as printed.
    config = tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False)
    config.write("[paper]\ncovariance = true\n[paper.refine.spin]\nenabled = false\n")
    config.close()
    run = subprocess.run([binary, "estimate", path, "--impl", "paper", "--config", config.name],
                         capture_output=True, text=True, check=True)
    ours = json.loads(run.stdout)
    x_ours = np.array(ours["p0_m"] + ours["v0_mps"])
    sigma = None
    if ours.get("covariance"):
        sigma = np.sqrt(np.diag(np.array(ours["covariance"]["p0_v0"])))

    names = ["p0.x (m)", "p0.y (m)", "p0.z (m)", "v0.x (m/s)", "v0.y (m/s)", "v0.z (m/s)"]
    header = f"{'':12} {'scipy lm':>12} {'monocatch':>12} {'difference':>12} {'diff/sigma':>10}"
    if truth is not None:
        header += f" {'truth':>10}"
    print(header)
    for i, name in enumerate(names):
        diff = x_ours[i] - fit.x[i]
        row = f"{name:12} {fit.x[i]:12.6f} {x_ours[i]:12.6f} {diff:12.2e}"
        row += f" {diff / sigma[i]:10.3f}" if sigma is not None else f" {'-':>10}"
        if truth is not None:
            row += f" {truth[i]:10.4f}"
        print(row)
    # RMS of the residual's norm per measurement, as monocatch reports it.
    rms_px = math.sqrt(2.0 * np.mean(fit.fun**2)) * FOCAL_PX
    print(f"measurements {len(data[0])}; residual norm RMS: scipy {rms_px:.3f} px (all), "
          f"monocatch {ours['residual_rms'] * FOCAL_PX:.3f} px "
          f"({ours['measurements_used']} used, {ours['measurements_rejected']} rejected)")
    print(f"time: scipy {scipy_secs * 1e3:.1f} ms (linear start and LM, {fit.nfev} evaluations "
          f"besides the Jacobian's), "
          f"monocatch {ours['solve_secs'] * 1e3:.2f} ms "
          f"(linear start, refinement, reliability test, rolling test, covariance): "
          f"{scipy_secs / ours['solve_secs']:.0f}x faster")


if __name__ == "__main__":
    main()
