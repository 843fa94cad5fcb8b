"""Test-suite root: its folder is on sys.path (pytest's rootless conftest), so every test
module can import the shared helpers next to it (``process_table``).

The compiled kernels (numba, ``cache=True``) are compiled once per source version and
machine, on their first call, and cached next to their modules. On a fresh clone the
first call of every kernel costs seconds; a node process that made it inside a remote call
would run into the short call timeouts some fault tests use. So the session starts with
one coupled step in this process, which compiles (or loads) every kernel a run uses and
leaves the cache warm for the node processes the tests start.
"""

from pathlib import Path

import pytest


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """One Stokes step and one potential-flow step of a coarse pancake, in process."""
    from threadpoolctl import threadpool_limits

    from coordinator.run.scene import load_scene
    from coordinator.run.timeloop import run_coupled
    from fluid_node.component import FluidComponent
    from structure_node.component import StructureComponent

    for model in ("stokes", "potential"):
        scene = load_scene(None, ["geometry.elements=16", "run.t_end=0.44",
                                  f"fluid.model={model}", "output.checkpoint_every=0"])
        with threadpool_limits(1):
            summary = run_coupled(scene, StructureComponent(), FluidComponent())
        assert summary.status == "ok", summary.message


@pytest.fixture
def saved_figures(monkeypatch):
    """Every matplotlib figure the analysis saves during the test, by file name, so a test
    can check what was drawn (``figure_data.lines_of``), not only that a file exists."""
    from coordinator.analysis import plots

    figures = {}
    real_save = plots.save

    def save(figure, path):
        figures[Path(path).name] = figure
        real_save(figure, path)

    monkeypatch.setattr(plots, "save", save)
    return figures

