"""``run.error_estimate``: a real run with its four companion runs estimates its own global
error, checked against the error measured against a run converged in time and space.

The case is the arc scene (string, uniform pressure, inertia): backward Euler at dt =
0.625, whose companions at dt = 1.25 and 2.5 are not yet in the asymptotic range in time
(the differences do not fall from one to the next): the estimate must say so and still
bound the error within the factor 3 that issue 24 asks of it. The reference is
generalized-alpha at dt = 0.0390625 on 256 elements (against dt = 0.078125 on 128
elements it differs by 4.4e-4 in shape and 2.2e-4 in pressure, so its own error is some
1e-4: 1.5 % of the run's largest error in shape, 30 % in pressure, where the ratios below
change by less than 0.1 from one reference to the other).
"""

from __future__ import annotations

import subprocess
import sys
import threading

import numpy as np
import pytest

from coordinator.analysis.compare import curve_distance, trajectory
from coordinator.analysis.error_estimate import estimate_from
from coordinator.run.companions import CompanionRuns
from coordinator.run.launcher import module_command
from coordinator.run.results import read_results
from coordinator.run.scene import load_scene

pytestmark = pytest.mark.integration

RUN = ["run.dt=0.625", "run.error_estimate=true"]
REFERENCE = ["run.dt=0.0390625", "geometry.elements=256",
             "structure.time_scheme=generalized-alpha"]


def _run(out, settings):
    command = [sys.executable, "-m", "coordinator.cli", "run", "arc-uniform", "--in-process",
               "--quiet", "--out", str(out)]
    for setting in settings:
        command += ["--set", setting]
    return subprocess.run(command, capture_output=True, text=True, check=True)


def test_the_estimate_bounds_the_measured_error_within_a_factor_3(tmp_path):
    done = _run(tmp_path / "run.h5", RUN)
    _run(tmp_path / "reference.h5", REFERENCE)
    assert "error estimate (time + space, from companion runs (4 runs, " in done.stdout
    assert not (tmp_path / "run.h5.companions").exists()  # the companions' files are gone
    results = read_results(tmp_path / "run.h5")
    found = estimate_from(results.error_estimate)
    assert {name: entry["status"] for name, entry in found.companions.items()} == {
        "time-1": "ok", "time-2": "ok", "space-1": "ok", "space-2": "ok"}
    assert found.companions["time-2"]["overrides"] == ["run.dt=2.5"]
    run, reference = trajectory(results), trajectory(read_results(tmp_path / "reference.h5"))
    shape = np.array([curve_distance(run.node_parameters, run.at(t)[0],
                                     reference.node_parameters, reference.at(t)[0])
                      for t in found.shape_times])
    pressure = np.array([abs(run.at(t)[1] - reference.at(t)[1])
                         for t in found.pressure_times])
    assert 1.0 / 3.0 <= found.shape.max() / shape.max() <= 3.0
    assert 1.0 / 3.0 <= found.pressure.max() / pressure.max() <= 3.0
    # and over windows of +-10 after the ramp (measured: 2.3, 2.2, 1.4 in shape and 1.4,
    # 1.5, 1.1 in pressure; at t = 25, within the ramp, 3.2 in shape: not asserted)
    for mark in (50.0, 75.0, 95.0):
        window = np.abs(found.shape_times - mark) <= 10.0
        assert 1.0 / 3.0 <= found.shape[window].max() / shape[window].max() <= 3.0, mark
        window = np.abs(found.pressure_times - mark) <= 10.0
        assert 1.0 / 3.0 <= found.pressure[window].max() / pressure[window].max() <= 3.0
    assert any("shape in time: the differences do not fall" in note for note in found.notes)


def test_stopping_ends_the_companion_and_removes_its_files(tmp_path):
    """A run that fails or is interrupted stops its companions: their process is
    terminated (here a stand-in that would sleep a minute) and the directory removed."""
    started = []
    launched = threading.Event()

    def launch(command, **options):
        started.append(command)
        launched.set()
        return subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
                                **options)

    runs = CompanionRuns(load_scene("arc-uniform"), tmp_path / "run.h5", launch=launch)
    runs.start()
    assert launched.wait(timeout=60)  # a guard against hanging, not a timing
    assert (tmp_path / "run.h5.companions" / "scene.toml").exists()
    runs.stop()
    assert not (tmp_path / "run.h5.companions").exists()
    assert len(started) == 1  # one process for the four
    # isolated from the current directory (issue 26): python -P -m ...
    assert started[0][:-1] == module_command("coordinator.run.companion_runner")
    assert [c.status for c in runs.companions] == ["stopped"] * 4
