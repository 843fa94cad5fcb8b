"""The shipped paper case as a user runs it: `inflatables run` (three processes) to t = 500.

Facts at t = 500, each derived rather than copied from a run:

- exit status 0, status "ok", ceil(500 / 0.44) = 1137 steps (the last one clipped to
  t = 500), no rejection;
- the volume of every step is the inflow schedule's integral, v(t) = A_h + (A_final - A_h)
  Theta(t) with Theta the primitive of docs/design.md#pancake's theta (written out here),
  and at t = 500 the final area (1.05 (L + r))^2 / (4 pi) = 35.37;
- the membrane's static equilibrium at the final volume (the studies' steady state, one
  quasi-static step from the last checkpoint) is the circle of that area with the inlet
  chord cut off, and its pressure level is Laplace's N / R with the string's tension
  N = nu - 1 at the circle's stretch nu (0.015155; the studies log's converged run gives
  0.01515);
- the pressure at the last full step, t = 499.84, is within the default discretisation's
  documented error of the 512-element reference's value there (docs/measurements/
  accuracy.md: at most 18.9 % of the reference's largest lambda over t > 20), the stored
  reference being ``bench/data/pancake_converged.npz`` (its last sample is t = 499.84).
"""

from __future__ import annotations

import math
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest
from process_table import processes_of
from scipy.optimize import brentq

from coordinator.run.claims import claim_path, socket_path
from coordinator.run.results import read_results
from coordinator.studies.paper_measures import steady_state

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
R_PAPER, W_PAPER, T1, T2, DT, T_END = 1.0 / 3.0, 9.0, 100.0, 200.0, 0.44, 500.0
LENGTH = 2.0 * W_PAPER + 5.0 * math.pi * R_PAPER / 3.0
FINAL_AREA = (1.05 * (LENGTH + R_PAPER)) ** 2 / (4.0 * math.pi)
REFERENCE = ROOT / "bench" / "data" / "pancake_converged.npz"
DEFAULT_PRESSURE_ERROR = 0.189
"""accuracy.md, 2026-12-22: backward Euler at dt = 0.44, 64 elements, p max 18.9 % of max
lambda of the 512-element reference."""


def theta_primitive(t: np.ndarray) -> np.ndarray:
    """Theta(t) = int_0^t theta, theta(t) = (1/t2) {(1 - cos(pi t/t1))/2 on (0, t1]; 1 on
    (t1, t2]; (1 + cos(pi (t - t2)/t1))/2 on (t2, t1 + t2]; 0 after}: Theta(t1 + t2) = 1."""
    t = np.asarray(t, dtype=float)
    ramp_up = (t - T1 / math.pi * np.sin(math.pi * t / T1)) / (2.0 * T2)
    level = T1 / (2.0 * T2) + (t - T1) / T2
    tau = t - T2
    ramp_down = 1.0 - T1 / (2.0 * T2) + (tau + T1 / math.pi * np.sin(math.pi * tau / T1)) / (
        2.0 * T2)
    return np.select([t <= T1, t <= T2, t <= T1 + T2], [ramp_up, level, ramp_down], 1.0)


def laplace_pressure(area: float, chord: float, length: float) -> float:
    """lambda = N / R of the string (N = nu - 1) on the circle of ``area`` whose chord
    ``chord`` is cut off: R from pi R^2 - R^2 (phi - sin phi) / 2 = area with phi =
    2 asin(chord / 2R), the membrane's length on it (2 pi - phi) R, nu = that / length."""

    def enclosed(radius: float) -> float:
        phi = 2.0 * math.asin(chord / (2.0 * radius))
        return math.pi * radius**2 - 0.5 * radius**2 * (phi - math.sin(phi))

    radius = brentq(lambda value: enclosed(value) - area, chord, 100.0)
    phi = 2.0 * math.asin(chord / (2.0 * radius))
    stretch = (2.0 * math.pi - phi) * radius / length
    return (stretch - 1.0) / radius


def test_the_paper_case_to_t_500(tmp_path):
    run_id = f"paper{uuid.uuid4().hex[:10]}"
    out = tmp_path / "pancake.h5"
    done = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", "--quiet",
                           "--run-id", run_id, "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr
    assert processes_of(run_id) == []
    assert not socket_path(run_id).exists() and not claim_path(run_id).exists()
    run = read_results(out)
    assert run.attrs["status"] == "ok", run.attrs["message"]
    assert run.n_steps == math.ceil(T_END / DT) == 1137
    assert run.steps["time"][-1] == T_END
    assert int(run.steps["rejected"].sum()) == 0
    initial = float(run.initial["volume"])
    schedule = initial + (FINAL_AREA - initial) * theta_primitive(run.steps["time"])
    np.testing.assert_allclose(run.steps["volume"], schedule, rtol=1e-10, atol=0)
    assert run.steps["volume"][-1] == pytest.approx(FINAL_AREA, rel=1e-12)
    reference = np.load(REFERENCE)
    last = float(reference["times"][-1])
    assert last == pytest.approx(1136 * DT, abs=1e-9)
    step = int(np.flatnonzero(np.isclose(run.steps["time"], last, rtol=0, atol=1e-9))[0])
    steady = steady_state(run)[2]
    laplace = laplace_pressure(FINAL_AREA, R_PAPER, LENGTH)
    pressure, reference_pressure = run.steps["pressure"][step], reference["pressure"][-1]
    # measured 2026-12-22: at t = 499.84 0.0158196 against 0.0170533, 5.5 % of the
    # reference's largest lambda 0.0225; steady state 0.0151548 = Laplace to six digits
    # (the 64-element Hermite circle is exact to O(h^4)); tolerance 1e-4
    print(f"pressure at t = {last:g}: {pressure:.6g}, reference {reference_pressure:.6g}; "
          f"steady {steady:.6g}, Laplace {laplace:.6g}")
    assert steady == pytest.approx(laplace, rel=1e-4)
    bound = DEFAULT_PRESSURE_ERROR * float(reference["pressure"].max())
    assert abs(pressure - reference_pressure) < bound
