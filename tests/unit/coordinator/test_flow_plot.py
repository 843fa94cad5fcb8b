"""The flow inside the enclosure from a results file: the rebuilt boundary data are the
run's own (the re-solved traction gives back the recorded coupling residual), and
`inflatables plot --flow` writes the figure or fails in one line."""

from __future__ import annotations

import numpy as np
import pytest
from figure_data import lines_of, panel_titled
from test_cli import TINY_RUN, run_cli

from coordinator import cli
from coordinator.analysis.compare import hermite_curve, trajectory
from coordinator.analysis.flow import FlowRun
from coordinator.analysis.plots import SAMPLES_PER_ELEMENT
from coordinator.run.results import read_results

COARSE_PANCAKE = ["--set", "geometry.elements=24", "--set", "geometry.hinge_refinement=2",
                  "--set", "run.t_end=2.0", "--set", "run.dt=0.5"]


@pytest.fixture(scope="module")
def pancake_runs(tmp_path_factory):
    """Coarse Stokes pancake runs to t = 2 (4 steps), in process, by time scheme."""
    folder = tmp_path_factory.mktemp("flow")
    paths = {}
    for scheme in ("backward-euler", "bdf2"):
        paths[scheme] = folder / f"pancake-{scheme}.h5"
        code = cli.main(["run", "--in-process", "--quiet", "--out", str(paths[scheme]),
                         *COARSE_PANCAKE, "--set", f"structure.time_scheme={scheme}", "pancake"])
        assert code == 0
    return paths


@pytest.fixture
def pancake_run(pancake_runs):
    return pancake_runs["backward-euler"]


@pytest.mark.parametrize("scheme", ["backward-euler", "bdf2"])
def test_rebuilt_boundary_data_are_the_runs_own(pancake_runs, scheme):
    """Re-solving every step from the file: the relative coupling residual of the recorded
    traction against the re-solved one is the recorded residual (measured to 1e-7 of it,
    i.e. the traction to about 1e-15), and below the coupling tolerance."""
    run = read_results(pancake_runs[scheme])
    source = FlowRun(run)
    for index in range(run.n_steps):
        data = source.step(index)
        field = source.field(data, np.array([[1.0, 0.0]]))
        residual = source.residual(data, field["traction"])
        assert residual == pytest.approx(data.residual, rel=1e-5)
        assert residual < run.scene["coupling"]["tolerance"]
        assert np.isfinite(field["velocity"]).all()


def test_plot_flow_writes_one_figure(capsys, pancake_run, tmp_path, saved_figures):
    """One panel per requested time, at the recorded step nearest to it (0.6 -> t = 0.5,
    step 1; 2 -> t = 2, step 4): its membrane line is the Hermite curve of that step's
    recorded dofs, and its colour scale lies within the pressure drawn."""
    code, out, err = run_cli(capsys, "plot", str(pancake_run), "--flow", "--times", "0.6", "2",
                             "--out", str(tmp_path))
    assert code == 0, err
    name = f"{pancake_run.stem}_flow.png"
    assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "flow:" in out and "(t = 0.5)" in out and "(t = 2)" in out
    run = read_results(pancake_run)
    nodes = trajectory(run).node_parameters
    s = np.linspace(nodes[0], nodes[-1], SAMPLES_PER_ELEMENT * (len(nodes) - 1) + 1)
    figure = saved_figures[name]
    for title, step in (("t = 0.5 (step 1, nearest to 0.6)", 1), ("t = 2 (step 4)", 4)):
        panel = panel_titled(figure, title)
        membrane = hermite_curve(nodes, run.steps["dofs"][step - 1], s)
        x, y = lines_of(panel)[0]
        np.testing.assert_allclose(np.column_stack((x, y)), membrane, rtol=0, atol=1e-14)
        (mesh,) = panel.collections[:1]
        pressure = mesh.get_array()
        low, high = mesh.get_clim()
        assert pressure.min() <= low < high <= pressure.max()


def _one_line_error(capsys, *argv):
    code, out, err = run_cli(capsys, *argv)
    assert code == cli.EXIT_BAD_INPUT and out == ""
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    return err


def test_plot_flow_errors_are_one_line(capsys, pancake_run, tmp_path):
    err = _one_line_error(capsys, "plot", str(pancake_run), "--flow", "--times", "7",
                          "--out", str(tmp_path))
    assert "outside the run's time span" in err
    err = _one_line_error(capsys, "plot", str(pancake_run), str(pancake_run), "--flow",
                          "--out", str(tmp_path))
    assert "--flow draws one run" in err
    uniform = tmp_path / "uniform.h5"
    assert cli.main(["run", "--in-process", "--quiet", "--out", str(uniform), *TINY_RUN]) == 0
    capsys.readouterr()
    err = _one_line_error(capsys, "plot", str(uniform), "--flow", "--out", str(tmp_path))
    assert "'uniform' has no flow field" in err
    partial = tmp_path / "partial.h5"
    assert cli.main(["run", "--in-process", "--quiet", "--out", str(partial), *COARSE_PANCAKE,
                     "--set", 'output.fields=["X", "U", "traction"]', "pancake"]) == 0
    capsys.readouterr()
    err = _one_line_error(capsys, "plot", str(partial), "--flow", "--out", str(tmp_path))
    assert "dofs" in err
    assert not list(tmp_path.glob("*.png"))


def test_the_flow_reads_the_fluid_inputs_from_the_file(pancake_runs):
    """A step's fluid inputs are the arrays the file records (X, U, flux, panel_flux):
    nothing of the structure is rebuilt, its solver not even imported."""
    import subprocess
    import sys

    run = read_results(pancake_runs["bdf2"])
    source = FlowRun(run)
    for index in range(run.n_steps):
        inputs = source.step(index).inputs
        assert inputs["flux"] == run.steps["flux"][index]
        for name in ("X", "U", "panel_flux"):
            np.testing.assert_array_equal(inputs[name], run.steps[name][index])
    script = ("import sys\n"
              "from coordinator.analysis.flow import FlowRun\n"
              "from coordinator.run.results import read_results\n"
              f"source = FlowRun(read_results({str(pancake_runs['bdf2'])!r}))\n"
              "source.field(source.step(2), [[1.0, 0.0]])\n"
              "assert 'structure_node.solver' not in sys.modules, 'a solver was loaded'\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
