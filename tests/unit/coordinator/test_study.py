"""Studies end to end on tiny configurations: the files they promise, their numbers equal
to what the results files give, the observed orders of the methods, and the Dask path."""

import csv
import json
import math

import numpy as np
import pytest

from coordinator import cli
from coordinator.analysis.compare import compare_runs, l2_difference, trajectory
from coordinator.run.results import read_results
from coordinator.studies.accuracy import Reference, accuracy_study, errors
from coordinator.studies.cases import Case, run_cases
from coordinator.studies.paper import discretisation, paper_study
from coordinator.studies.paper_cases import FLUID_DENSITIES, INFLOW_SLOWDOWNS

# A short, fast inflation of the circular arc (uniform pressure: no fluid solve): smooth
# in time once the inflow starts (t1 = 2), so the time schemes show their orders.
FAST_ARC = ("run.t_end=2", "inflow.t1=2", "inflow.t2=4", "geometry.elements=32",
            "run.dt=0.0125")


def _quiet(_message):
    pass


def test_accuracy_study_writes_its_files_with_the_numbers_of_the_runs(tmp_path):
    study = accuracy_study("arc-uniform", {"elements": [8, 16], "dt": [0.05, 0.025]},
                           tmp_path, overrides=["run.t_end=1", "geometry.elements=16",
                                                "run.dt=0.025"], workers=2, log=_quiet)
    for name in ("accuracy.md", "accuracy.csv", "accuracy_front.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    # (elements 16, dt 0.025) is the base scene: one run serves both sweeps, and it is the
    # reference (the finest of each setting): 3 distinct runs
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [
        "uniform-dt-0.05.h5", "uniform-elements-16.h5", "uniform-elements-8.h5"]
    reference = Reference(trajectory(read_results(tmp_path / "runs/uniform-elements-16.h5")),
                          "finest")
    with open(tmp_path / "accuracy.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4
    for row, run in zip(rows, study.runs, strict=True):
        results = read_results(run.path)
        assert float(row["wall_s"]) == pytest.approx(results.attrs["wall_time"], rel=1e-12)
        assert int(row["steps"]) == results.n_steps
        recomputed = errors(trajectory(results), reference, study.times, "largest")
        assert float(row["l2_max"]) == pytest.approx(recomputed["l2"].max(), rel=1e-12)
        assert float(row["distance_final"]) == pytest.approx(recomputed["distance"][-1],
                                                             rel=1e-12)
    # the coarse runs differ from the reference, the reference not from itself
    by_name = {run.case.name: run for run in study.runs}
    assert by_name["uniform-elements-8"].worst("l2") > 0
    assert by_name["uniform-elements-16"].worst("l2") == 0.0
    report = (tmp_path / "accuracy.md").read_text()
    assert f"{by_name['uniform-elements-8'].worst('l2'):.2e}" in report


@pytest.mark.parametrize(("scheme", "order"), [("backward-euler", 1.0), ("bdf2", 2.0)])
def test_observed_orders_match_the_methods(tmp_path, scheme, order):
    """Reference-free orders from successive runs. Measured (2026-12-16): space 3.86 / 3.77
    (8, 16, 32 elements; cubic Hermite: 4); time 0.92, 0.95 (backward Euler) and 1.71,
    1.85 (BDF2) for dt 0.1 .. 0.0125. Bands: +-0.25 for first order, +-0.4 for the others
    (the pre-asymptotic approach from below of the measured values)."""
    study = accuracy_study("arc-uniform", {"elements": [8, 16, 32],
                                           "dt": [0.1, 0.05, 0.025, 0.0125]}, tmp_path,
                           overrides=[*FAST_ARC, f"structure.time_scheme={scheme}"],
                           workers=2, log=_quiet)
    space = [o["self"] for o in study.orders if o["setting"] == "elements"
             and math.isfinite(o["self"])]
    time = [o["self"] for o in study.orders if o["setting"] == "dt"
            and math.isfinite(o["self"])]
    assert len(space) == 1 and len(time) == 2
    assert 3.6 <= space[0] <= 4.4, space
    band = 0.25 if order == 1.0 else 0.4
    assert all(abs(p - order) <= band for p in time), time


def test_a_finished_run_is_reused_and_a_changed_one_rerun_with_overwrite(tmp_path):
    case = Case("arc", "arc-uniform", ("run.t_end=10",))
    messages = []
    first = run_cases([case], tmp_path, workers=1, log=messages.append)["arc"]
    stamp = first.stat().st_mtime_ns
    run_cases([case], tmp_path, workers=1, log=messages.append)
    assert first.stat().st_mtime_ns == stamp and "reusing" in messages[-1]
    changed = Case("arc", "arc-uniform", ("run.t_end=15",))
    with pytest.raises(ValueError, match="pass --overwrite to replace it"):
        run_cases([changed], tmp_path, workers=1, log=messages.append)  # issue 26
    assert first.stat().st_mtime_ns == stamp
    run_cases([changed], tmp_path, workers=1, log=messages.append, overwrite=True)
    assert read_results(first).steps["time"][-1] == 15.0


def test_the_dask_path_gives_the_local_results(tmp_path):
    import distributed  # a test dependency: the Dask path is always exercised
    cases = [Case(f"arc-{n}", "arc-uniform", ("run.t_end=20", f"geometry.elements={n}"))
             for n in (8, 16)]
    local = run_cases(cases, tmp_path / "local", workers=2, log=_quiet)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = run_cases(cases, tmp_path / "dask", scheduler=cluster.scheduler_address,
                           log=_quiet)
    for case in cases:
        a, b = read_results(local[case.name]), read_results(remote[case.name])
        assert a.scene_text == b.scene_text
        assert set(a.steps) == set(b.steps)
        for name in a.steps:
            if name != "wall_time":
                np.testing.assert_array_equal(a.steps[name], b.steps[name], err_msg=name)


def test_paper_study_writes_every_promised_file_with_the_numbers_of_the_runs(tmp_path):
    report = paper_study(tmp_path, overrides=["run.t_end=3", "geometry.elements=16",
                                              "inflow.t1=1", "inflow.t2=2",
                                              "output.checkpoint_every=10"], workers=2,
                         log=_quiet)
    for name in ("report.md", "paper.json", "structure_difference.png",
                 "structure_snapshots.png", "structure_steady.png", "fluid_difference.png",
                 "fluid_snapshots.png",
                 "fluid_snapshots_late.png", "potential_suction.png", "w20_difference.png",
                 "w20_snapshots.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    facts = json.loads((tmp_path / "paper.json").read_text())
    text = report.read_text()
    runs = {path.stem: read_results(path) for path in (tmp_path / "runs").glob("*.h5")}
    assert set(runs) == set(facts["runs"])
    for name, run in runs.items():
        assert facts["runs"][name]["steps"] == run.attrs["steps"]
        assert facts["runs"][name]["wall_time"] == run.attrs["wall_time"]
        assert (f"| {name} | {discretisation(run)} | {run.status} | {run.attrs['steps']} |"
                in text)
    string, kl = trajectory(runs["string-stokes"]), trajectory(runs["kl-stokes"])
    difference = compare_runs(string, kl)
    assert facts["structure_models"]["max"] == float(difference.l2.max())
    assert f"{difference.l2.max():.3e}" in text
    final = string.times[-1]
    assert facts["structure_models"]["final"] == pytest.approx(
        l2_difference(string.node_parameters, string.at(final)[0], kl.node_parameters,
                      kl.at(final)[0]), rel=1e-12)
    scales = facts["fluid_models"]["inflow_scales"]
    assert [s["slowdown"] for s in scales] == [1, *INFLOW_SLOWDOWNS]
    assert [d["density"] for d in facts["fluid_models"]["densities"]] == [1, *FLUID_DENSITIES]
    assert f"{scales[0]['peak_suction']:.3g}" in text
    # the steady states: the same arc for both models (the paper: closer than 1e-6; on
    # this tiny, short run the difference is still of the meshes' order)
    steady = facts["structure_models"]["steady_difference"]
    assert 0 < steady < facts["structure_models"]["max"]
    assert f"{steady:.2e}" in text
    # the w = 20 runs of every fluid, with the gap between the walls (at t = 0 it is 2 r:
    # no run here is long enough to squeeze it much)
    health = facts["w20"]["health"]
    assert set(health) == {"stokes", "potential", "uniform"}
    for name, h in health.items():
        run = runs[f"w20-{name}"]
        assert h["smallest_dt"] == float(run.steps["dt"].min())
        assert h["max_coupling"] == int(run.steps["coupling_iterations"].max())
        assert 0.0 < h["smallest_gap"] <= 2.0 / 3.0 + 1e-3


@pytest.mark.parametrize(("argv", "message"), [
    (["study", "accuracy"], "nothing to sweep"),
    (["study", "accuracy", "--elements", "8", "--workers", "0"], "--workers 0"),
    (["study", "accuracy", "--elements", "8", "--scheduler", "localhost:8786"],
     "expected a Dask scheduler address"),
    (["study", "accuracy", "--elements", "8", "--workers", "2", "--scheduler",
      "tcp://localhost:8786"], "exclude each other"),
    (["study", "accuracy", "--elements", "8", "--set", "geometry.nonsense=1"], "nonsense"),
])
def test_study_command_errors_are_one_line(tmp_path, capsys, argv, message):
    assert cli.main([*argv, "--out", str(tmp_path / "out")]) == cli.EXIT_BAD_INPUT
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1, error


def test_study_out_must_be_a_directory(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("")
    assert cli.main(["study", "paper", "--out", str(target)]) == cli.EXIT_BAD_INPUT
    assert "not a directory" in capsys.readouterr().err


TOLERANCE_STUDY = ["study", "accuracy", "arc-uniform", "--workers", "1", "--set",
                   "fluid.model=stokes", "--set", "geometry.elements=8", "--set", "run.t_end=1",
                   "--set", "run.dt=0.5"]


def test_a_study_whose_reference_run_fails(capsys, tmp_path):
    """The sweep's reference (every setting at its finest) is the coupling tolerance 1e-16,
    below round-off: the coupling cannot converge and that run fails, the other (1e-6)
    finishes. Nothing can be measured against a failed reference: exit 1, one line naming
    the reference run and its reason, no report; both runs' files are kept with their
    status. A given reference file that did not finish is bad input, refused before any
    run (exit 2; it was checked only after every run had finished)."""
    out = tmp_path / "study"
    code = cli.main([*TOLERANCE_STUDY, "--tolerance", "1e-6", "1e-16", "--out", str(out),
                     "--set", "run.max_halvings=1", "--set", "coupling.max_iterations=5"])
    err = capsys.readouterr().err
    assert code == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        "inflatables: error: the reference run stokes-tolerance-1e-16 failed: "), err
    assert "coupling not converged in 5 iterations" in lines[0]
    assert not (out / "accuracy.md").exists() and not (out / "accuracy.csv").exists()
    failed = read_results(out / "runs" / "stokes-tolerance-1e-16.h5")
    assert (failed.status, failed.n_steps) == ("failed", 0)
    assert read_results(out / "runs" / "stokes-tolerance-1e-06.h5").status == "ok"
    again = tmp_path / "again"
    code = cli.main([*TOLERANCE_STUDY, "--tolerance", "1e-6", "--out", str(again),
                     "--reference", str(out / "runs" / "stokes-tolerance-1e-16.h5")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.strip().endswith("the reference run did not finish (status failed)")
    assert not again.exists()
