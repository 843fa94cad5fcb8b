"""The command runs the project's own code whatever the current directory holds, and keeps
numba's cache out of the package (issue 26, "Install and start").

A user's directory may hold packages of the project's names (``transport/``,
``coordinator/``, ``structure_node/``, ...): the coordinator (started as the ``inflatables``
entry point or ``python -P``) and the nodes it starts (``python -P -m ...``,
``coordinator.run.launcher.node_command``) import none of them. The whole install sequence
of the README, on a fresh clone and a fresh environment, is ``.ci/run``'s.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from process_table import processes_of

from coordinator.run.results import read_results
from inflatables.numba_cache import kernel_cache_folder

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
DECOYS = ("transport", "coordinator", "structure_node", "fluid_node", "inflatables")


def _decoy_directory(where: Path) -> Path:
    """A folder of packages named as the project's, each failing loudly when imported."""
    for name in DECOYS:
        package = where / name
        package.mkdir(parents=True)
        (package / "__init__.py").write_text(
            f"raise ImportError('the decoy {name} package of {where} was imported')\n")
    return where


def _cli(cwd: Path, *argv: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-P", "-m", "coordinator.cli", *argv], cwd=cwd,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **env},
                          capture_output=True, text=True, timeout=600)


def test_a_three_process_run_from_a_directory_of_decoy_packages(tmp_path):
    decoys = _decoy_directory(tmp_path / "work")
    run_id = f"decoy{os.getpid()}"
    done = _cli(decoys, "run", "--quiet", "--run-id", run_id, "--out", "pancake.h5",
                "--set", "geometry.elements=16", "--set", "run.t_end=0.88")
    assert done.returncode == 0, done.stderr
    assert "decoy" not in done.stderr
    assert read_results(decoys / "pancake.h5").status == "ok"
    assert sorted(path.name for path in decoys.iterdir()) == sorted([*DECOYS, "pancake.h5"])
    assert processes_of(run_id) == []
    fluids = _cli(decoys, "fluids")
    assert fluids.returncode == 0, fluids.stderr
    assert {"stokes", "potential", "uniform"} <= {line.split()[0] for line in
                                                  fluids.stdout.splitlines() if line.strip()}


def test_the_kernels_compile_into_the_per_user_cache_not_into_the_package(tmp_path):
    """A process with its own XDG_CACHE_HOME compiles the dense kernel (the smallest) into
    XDG_CACHE_HOME/inflatables/numba/<kernels folder>, and leaves no numba file in the
    package's __pycache__."""
    import fluid_node.kernels.dense as dense

    package_cache = Path(dense.__file__).parent / "__pycache__"
    before = set(package_cache.glob("*.nb[ic]"))
    env = {key: value for key, value in os.environ.items() if key != "NUMBA_CACHE_DIR"}
    code = ("import numpy as np; from fluid_node.kernels import dense; "
            "dense.max_row_sum(np.eye(3)); import numba.core.config as c; "
            "print(c.CACHE_DIR)")
    done = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True,
                          env={**env, "PYTHONPATH": str(ROOT),
                               "XDG_CACHE_HOME": str(tmp_path)}, timeout=600)
    assert done.returncode == 0, done.stderr
    expected = tmp_path / "inflatables" / "numba"
    assert done.stdout.strip() == str(expected)
    folder = expected / kernel_cache_folder(dense.__file__).name
    assert list(folder.glob("dense.max_row_sum-*.nbi")), sorted(expected.rglob("*"))
    assert set(package_cache.glob("*.nb[ic]")) == before
