"""The ``inflatables`` command: listings, one-line errors, info, an in-process run."""

import io
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from process_table import processes_of

from coordinator import cli
from coordinator.run import command, compose
from coordinator.run.progress import ProgressBar
from coordinator.run.results import ResultWriter, read_results
from coordinator.run.scene import shipped_scenes, to_toml

TINY_RUN = [
    "--set",
    "fluid.model=uniform",
    "--set",
    "geometry.kind=arc",
    "--set",
    "geometry.elements=8",
    "--set",
    "run.dt=0.5",
    "--set",
    "run.t_end=2.0",
    "--set",
    "inflow.t1=1.0",
    "--set",
    "inflow.t2=1.0",
    "--set",
    "inflow.final_volume=3.3",
    "--set",
    "output.checkpoint_every=2",
]


def run_cli(capsys, *argv):
    code = cli.main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_scenes_lists_every_shipped_scene_with_its_description(capsys):
    code, out, err = run_cli(capsys, "scenes")
    assert code == 0 and err == ""
    lines = out.splitlines()
    assert [line.split()[0] for line in lines] == list(shipped_scenes())
    assert "pancake" in shipped_scenes()
    for line, description in zip(lines, shipped_scenes().values(), strict=True):
        assert line.endswith(description)


def test_version_prints_the_package_version(capsys):
    from inflatables import __version__

    with pytest.raises(SystemExit) as stop:  # argparse's version action, as --help
        cli.main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out == f"inflatables {__version__}\n"


def test_scenes_keys_prints_the_table_of_every_scene_key(capsys):
    """One markdown table per section in scene order, [fluid] once per shipped model; a row
    per key with its default as TOML writes it, the accepted values and the meaning."""
    from coordinator.run.scene import SCHEMA, SHIPPED_FLUID_MODELS, keys_table, scene_schema

    code, out, err = run_cli(capsys, "scenes", "--keys")
    assert code == 0 and err == "" and out == keys_table()
    headings = [line for line in out.splitlines() if line.startswith("#### ")]
    assert headings == [f'#### [fluid] with model = "{model}"' if name == "fluid"
                        else f"#### [{name}]"
                        for name in SCHEMA for model in (
                            SHIPPED_FLUID_MODELS if name == "fluid" else [None])]
    assert out.startswith("#### [run]\n\n| key | default | accepted | meaning |\n"
                          "|---|---|---|---|\n"
                          "| `t_end` | `500.0` | > 0 | end of the simulated time interval |\n")
    assert "| `output` | `\"pancake.h5\"` | a non-empty file name | HDF5 results file |" in out
    assert "| `nodes_at_joins` | `true` | true or false |" in out
    assert '| `fields` | `["X", "U", "traction", ' in out
    assert "small-strain band \\|nu - 1\\| of the membrane models" in out  # | escaped
    rows = [line.split(" | ")[0].removeprefix("| `").removesuffix("`")
            for line in out.splitlines() if line.startswith("| `")]
    expected = [key for name, keys in SCHEMA.items() if name != "fluid" for key in keys]
    expected += [key for model in SHIPPED_FLUID_MODELS for key in scene_schema(model)["fluid"]]
    assert sorted(rows) == sorted(expected)


def test_fluids_lists_the_built_in_models_with_their_settings(capsys):
    code, out, _ = run_cli(capsys, "fluids")
    assert code == 0
    names = [line.split()[0] for line in out.splitlines()]
    assert {"uniform", "potential", "stokes"} <= set(names)
    stokes = next(line for line in out.splitlines() if line.startswith("stokes"))
    assert "viscosity=0.005" in stokes


@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("run.dtt=0.1", "run.dtt"),
        ("run.dt=-1", "run.dt"),
        ("geometry.elements=many", "geometry.elements"),
        ("nonsense", "nonsense"),
    ],
)
def test_bad_override_is_a_one_line_error_naming_the_key(capsys, tmp_path, override, named):
    code, out, err = run_cli(capsys, "run", "--out", str(tmp_path / "x.h5"), "--set", override)
    assert code == cli.EXIT_BAD_INPUT
    assert out == ""
    assert len(err.strip().splitlines()) == 1
    assert err.startswith("inflatables: error: ") and named in err
    assert "Traceback" not in err
    assert not (tmp_path / "x.h5").exists()


def test_unknown_scene_is_a_one_line_error(capsys):
    code, _, err = run_cli(capsys, "run", "no-such-scene")
    assert code == cli.EXIT_BAD_INPUT
    assert "no shipped scene named 'no-such-scene'" in err
    assert len(err.strip().splitlines()) == 1


def test_an_existing_results_file_is_not_replaced(capsys, tmp_path):
    out_file = tmp_path / "old.h5"
    out_file.write_bytes(b"an earlier run")
    code, _, err = run_cli(capsys, "run", "pancake-uniform", "--out", str(out_file))
    assert code == cli.EXIT_BAD_INPUT
    assert "exists; pass --overwrite" in err
    assert out_file.read_bytes() == b"an earlier run"


def test_info_summarises_a_results_file(capsys, tmp_path):
    path = tmp_path / "run.h5"
    text = to_toml(
        {
            "geometry": {"kind": "pancake", "elements": 4, "hinge_refinement": 2},
            "structure": {"model": "string"},
            "fluid": {"model": "uniform"},
        }
    )
    scene = SimpleNamespace(text=text, sections={})
    writer = ResultWriter(path, scene, fields=["volume", "target_volume"])
    writer.record_initial({"X": np.zeros((5, 2))}, {})
    for step in (1, 2):
        writer.record_step(
            {
                "step": step,
                "time": 0.5 * step,
                "dt": 0.5,
                "volume": 1.0 + step,
                "target_volume": 1.0 + step,
            }
        )
    writer.close({"status": "ok", "message": "", "wall_time": 0.25})
    code, out, err = run_cli(capsys, "info", str(path))
    assert code == 0 and err == ""
    assert "status:    ok" in out
    assert ("structure string, fluid uniform, geometry pancake with 4 elements "
            "(+ 4 at the hinges)") in out
    assert "steps:     2 committed, t = 0.5 .. 1" in out
    assert "max relative error 0.00e+00" in out
    assert "wall time: 0.25 s" in out


def test_info_on_a_file_that_is_not_a_results_file(capsys, tmp_path):
    (tmp_path / "a.h5").write_text("text")
    code, _, err = run_cli(capsys, "info", str(tmp_path / "a.h5"))
    assert code == cli.EXIT_BAD_INPUT
    assert "not a readable HDF5 file" in err and len(err.strip().splitlines()) == 1


def test_run_in_process_writes_a_results_file(capsys, tmp_path):
    out_file = tmp_path / "tiny.h5"
    code, out, err = run_cli(
        capsys, "run", "--in-process", "--quiet", "--out", str(out_file), *TINY_RUN
    )
    assert code == 0, err
    assert f"results: {out_file}" in out
    assert f"inflatables info {out_file}" in out
    results = read_results(out_file)
    assert results.status == "ok"
    assert results.scene["fluid"]["model"] == "uniform"
    assert results.scene["geometry"]["elements"] == 8
    n_steps = results.n_steps
    assert n_steps == results.attrs["steps"] >= 4
    np.testing.assert_allclose(results.steps["time"][-1], 2.0, rtol=0, atol=1e-12)
    nodes = 8 + 2 * results.scene["geometry"]["hinge_refinement"] + 1
    assert results.steps["X"].shape == (n_steps, nodes, 2)
    assert results.steps["dofs"].shape == (n_steps, nodes, 4)
    assert results.initial["X"].shape == (nodes, 2)
    np.testing.assert_allclose(results.steps["volume"], results.steps["target_volume"], rtol=1e-8)
    assert (results.steps["traction"] == 0).all()
    assert (results.steps["coupling_iterations"] == 1).all()
    assert results.checkpoints, "checkpoint_every = 2 over >= 4 steps gives checkpoints"
    # run again to the same file: refused, then allowed with --overwrite
    code, _, err = run_cli(capsys, "run", "--in-process", "--out", str(out_file), *TINY_RUN)
    assert code == cli.EXIT_BAD_INPUT and "exists" in err
    code, _, _ = run_cli(
        capsys,
        "run",
        "--in-process",
        "--quiet",
        "--overwrite",
        "--out",
        str(out_file),
        *TINY_RUN,
    )
    assert code == 0


@pytest.mark.parametrize("in_process", [True, False], ids=["in-process", "three-process"])
def test_runs_use_one_blas_thread_and_restore_the_limit(capsys, tmp_path, monkeypatch,
                                                        in_process):
    """One BLAS thread during the run, whatever the process had before
    (docs/design.md#linear-algebra-and-threads)."""
    import threadpoolctl

    import coordinator.run.timeloop

    seen = []

    def blas_threads():
        return {p["num_threads"] for p in threadpoolctl.threadpool_info()
                if p["user_api"] == "blas"}

    def run_coupled(scene, structure, fluid, recorder=None, progress=None, **more):
        seen.append(blas_threads())
        structure.instantiate({"geometry": dict(scene["geometry"]),
                               "structure": dict(scene["structure"])})
        structure.terminate()
        raise RuntimeError("stopped after the check")

    monkeypatch.setattr(coordinator.run.timeloop, "run_coupled", run_coupled)
    argv = ["--in-process"] if in_process else []
    with threadpoolctl.threadpool_limits(2, user_api="blas"):
        before = blas_threads()
        code, _, err = run_cli(capsys, "run", "--quiet", "--out", str(tmp_path / "x.h5"),
                               *argv, *TINY_RUN)
        after = blas_threads()
    assert "stopped after the check" in err and code == cli.EXIT_FAILED
    assert seen == [{1}]
    assert before == after == {2}


def _fake_run_components(summary_status=None, error=None):
    """A stand-in for the time loop: records one step, then fails or raises."""

    def run_components(scene, in_process, writer, progress, nodes=None, resume=None):
        writer.record_initial({"X": np.zeros((3, 2))}, {})
        writer.record_step(
            {name: 0.0 for name in writer.fields}
            | {
                "X": np.zeros((3, 2)),
                "U": np.zeros((3, 2)),
                "traction": np.zeros((3, 2)),
                "dofs": np.zeros((3, 4)),
                "panel_flux": np.zeros(2),
                "step": 1,
            }
        )
        if error is not None:
            raise error
        from coordinator.run.summary import RunSummary

        summary = RunSummary(
            status=summary_status,
            message="step at t = 0.5 failed: structure discard",
            steps=1,
            rejected_steps=11,
            mean_coupling_iterations=1.0,
            wall_time=0.1,
            final_time=0.5,
            final_volume=1.0,
            target_volume=1.1,
        )
        writer.close(summary)
        return summary

    return run_components


@pytest.mark.parametrize(
    ("fake", "message"),
    [
        (_fake_run_components("failed"), "run failed: step at t = 0.5 failed"),
        (
            _fake_run_components(error=RuntimeError("fluid node died")),
            "run aborted: RuntimeError: fluid node died",
        ),
        (
            _fake_run_components(error=RuntimeError("fluid node exited\nits output ends:\nboom")),
            "run aborted: RuntimeError: fluid node exited [...; --traceback shows all]",
        ),
    ],
)
def test_a_failed_run_exits_non_zero_and_keeps_its_file(
    capsys, tmp_path, monkeypatch, fake, message
):
    from coordinator.run.claims import claim_path, new_run_id

    monkeypatch.setattr(compose, "run_components", fake)
    out_file = tmp_path / "failed.h5"
    run_id = new_run_id()
    code, out, err = run_cli(capsys, "run", "pancake-uniform", "--quiet", "--out", str(out_file),
                             "--run-id", run_id)
    assert code == cli.EXIT_FAILED
    assert len(err.strip().splitlines()) == 1 and message in err
    results = read_results(out_file)
    assert results.status == "failed"
    assert results.n_steps == 1
    # the claim of the run id is released, not left to the garbage collector (the
    # stand-in never hands it to a launcher, and the raised error, kept by the test's
    # parameters, keeps the run's frames alive)
    assert not claim_path(run_id).exists()


def test_ctrl_c_then_a_clean_up_error_is_an_interruption(capsys, tmp_path, monkeypatch):

    def interrupted_run(scene, in_process, writer, progress, nodes=None, resume=None):
        try:
            raise KeyboardInterrupt
        finally:
            raise RuntimeError("structure node is gone")  # noqa: B012 - what a finally does

    monkeypatch.setattr(compose, "run_components", interrupted_run)
    out_file = tmp_path / "int.h5"
    code, _, err = run_cli(capsys, "run", "pancake-uniform", "--quiet", "--out", str(out_file))
    assert code == cli.EXIT_INTERRUPTED
    assert err == "inflatables: interrupted\n"
    assert read_results(out_file).status == "failed"


def test_node_delegates_to_the_node_main(monkeypatch):
    calls = []
    module = type(sys)("structure_node.node")
    module.main = lambda argv: calls.append(argv) or 0
    monkeypatch.setitem(sys.modules, "structure_node.node", module)
    code = cli.main(
        [
            "node",
            "structure",
            "--run-id",
            "abc",
            "--connect",
            "tcp/10.0.0.2:7447",
            "--listen",
            "tcp/0.0.0.0:7448",
            "--connect",
            "tcp/10.0.0.3:7447",
        ]
    )
    assert code == 0
    assert calls == [
        [
            "--run-id",
            "abc",
            "--connect",
            "tcp/10.0.0.2:7447",
            "--connect",
            "tcp/10.0.0.3:7447",
            "--listen",
            "tcp/0.0.0.0:7448",
        ]
    ]


def test_bar_shows_time_dt_iterations_and_volume_error():
    stream = io.StringIO()
    with ProgressBar(10.0, stream=stream) as bar:
        for step in (1, 2):
            bar(
                {
                    "time": 2.5 * step,
                    "dt": 2.5,
                    "t_end": 10.0,
                    "coupling_iterations": 3,
                    "volume_error": 1.5e-9,
                    "step": step,
                }
            )
    text = stream.getvalue()
    assert "t=5/10" in text
    assert "dt=2.5 it=3 vol.err=1.5e-09" in text


@pytest.mark.parametrize(("stdout_tty", "stderr_tty"), [(True, False), (False, True)])
def test_the_bar_follows_whether_standard_error_is_a_terminal(
    capsys, tmp_path, monkeypatch, stdout_tty, stderr_tty
):
    enabled = []
    fake = _fake_run_components("ok")

    def run_components(scene, in_process, writer, progress, nodes=None, resume=None):
        enabled.append(not progress._bar.disable)
        return fake(scene, in_process, writer, progress, nodes)

    monkeypatch.setattr(compose, "run_components", run_components)
    monkeypatch.setattr(sys.stdout, "isatty", lambda: stdout_tty, raising=False)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: stderr_tty, raising=False)
    code, _, err = run_cli(capsys, "run", "pancake-uniform", "--out", str(tmp_path / "a.h5"))
    assert code == cli.EXIT_OK, err
    assert enabled == [stderr_tty]


def test_disabled_bar_prints_nothing():
    stream = io.StringIO()
    with ProgressBar(10.0, enabled=False, stream=stream) as bar:
        bar(
            {
                "time": 5.0,
                "dt": 2.5,
                "t_end": 10.0,
                "coupling_iterations": 1,
                "volume_error": 0.0,
                "step": 1,
            }
        )
    assert stream.getvalue() == ""


@pytest.mark.integration
def test_three_process_run_equals_the_in_process_run(capsys, tmp_path, monkeypatch):
    import coordinator.run.claims

    run_id = "clitest" + coordinator.run.claims.new_run_id()[:5]
    monkeypatch.setattr(coordinator.run.claims, "new_run_id", lambda: run_id)
    three = tmp_path / "three.h5"
    code, out, err = run_cli(capsys, "run", "--quiet", "--out", str(three), *TINY_RUN)
    assert code == 0, err
    assert processes_of(run_id) == []
    in_process = tmp_path / "in.h5"
    code, _, err = run_cli(capsys, "run", "--in-process", "--quiet", "--out", str(in_process),
                           *TINY_RUN)
    assert code == 0, err
    _assert_same_results(three, in_process)


def test_run_a_scene_file_writes_its_run_output_in_the_current_directory(
    capsys, tmp_path, monkeypatch
):
    scene_file = tmp_path / "tiny.toml"
    scene_file.write_text(
        '[run]\nt_end = 1.0\ndt = 0.5\noutput = "tiny-run.h5"\n\n'
        '[geometry]\nkind = "arc"\nelements = 8\n\n[fluid]\nmodel = "uniform"\n\n'
        "[inflow]\nt1 = 0.5\nt2 = 0.5\nfinal_volume = 3.3\n"
    )
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(capsys, "run", str(scene_file), "--in-process", "--quiet")
    assert code == 0, err
    assert "results: tiny-run.h5" in out
    results = read_results(tmp_path / "tiny-run.h5")
    assert results.scene["run"]["output"] == "tiny-run.h5"
    assert results.n_steps == 2


def test_an_unwritable_output_is_a_one_line_error(capsys, tmp_path):
    code, _, err = run_cli(capsys, "run", "pancake-uniform", "--out",
                           str(tmp_path / "missing" / "x.h5"))
    assert code == cli.EXIT_BAD_INPUT
    assert "cannot write results file" in err and len(err.strip().splitlines()) == 1


STOKES_RUN = [
    "--set", "fluid.model=stokes",
    "--set", "geometry.elements=16",
    "--set", "run.t_end=2.2",
    "--set", "inflow.t1=1.0",
    "--set", "inflow.t2=2.0",
    "--set", "output.checkpoint_every=2",
]  # fmt: skip


def _free_loopback_port():
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _start_fluid_node_by_hand(run_id, endpoint):
    """`python -m fluid_node.node --run-id ID --connect EP`, as a user elsewhere would."""
    import os
    import subprocess
    from pathlib import Path

    import coordinator

    root = str(Path(coordinator.__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]))
    return subprocess.Popen(
        [sys.executable, "-m", "fluid_node.node", "--run-id", run_id, "--connect", endpoint],
        env=env,
        stdin=subprocess.DEVNULL,
    )


def _assert_same_results(got, expected):
    remote, local = read_results(got), read_results(expected)
    assert remote.n_steps == local.n_steps > 0
    for name, values in local.steps.items():
        if name != "wall_time":
            np.testing.assert_array_equal(remote.steps[name], values, err_msg=name)
    assert remote.checkpoints.keys() == local.checkpoints.keys()
    for step, checkpoint in local.checkpoints.items():
        assert remote.checkpoints[step]["states"] == checkpoint["states"]


@pytest.mark.integration
def test_an_external_fluid_node_gives_the_fully_local_results(capsys, tmp_path):
    """--listen/--run-id/--external on tcp loopback: the user starts the fluid node."""
    import coordinator.run.claims

    run_id = "ext" + coordinator.run.claims.new_run_id()
    endpoint = f"tcp/127.0.0.1:{_free_loopback_port()}"
    node = _start_fluid_node_by_hand(run_id, endpoint)  # before the coordinator: it retries
    try:
        external = tmp_path / "external.h5"
        code, out, err = run_cli(
            capsys, "run", "--quiet", "--out", str(external), "--listen", endpoint,
            "--run-id", run_id, "--external", "fluid", *STOKES_RUN,
        )  # fmt: skip
        assert code == 0, err
        assert f"inflatables node fluid --run-id {run_id} --connect {endpoint}" in err
        assert "waiting up to 120 s for the fluid node" in err
        assert node.wait(10.0) == 0  # terminate ends it; the launcher never signals it
    finally:
        if node.poll() is None:
            node.kill()
            node.wait()
    assert processes_of(run_id) == []
    local = tmp_path / "local.h5"
    code, _, err = run_cli(capsys, "run", "--quiet", "--out", str(local), *STOKES_RUN)
    assert code == 0, err
    assert read_results(external).status == "ok"
    _assert_same_results(external, local)


@pytest.mark.integration
def test_an_external_node_that_never_comes_is_a_clear_timeout(capsys, tmp_path):
    """Both nodes external and none started: the first awaited, the structure's, is named
    with the command that starts it. (With a local structure node the 1.5 s node timeout
    covered its start too, which a loaded machine exceeded: a timing, not the fact.)"""
    import coordinator.run.claims

    run_id = "ext" + coordinator.run.claims.new_run_id()
    endpoint = f"tcp/127.0.0.1:{_free_loopback_port()}"
    out_file = tmp_path / "x.h5"
    code, _, err = run_cli(
        capsys, "run", "--quiet", "--out", str(out_file), "--listen", endpoint,
        "--run-id", run_id, "--external", "structure", "--external", "fluid",
        "--node-timeout", "1.5", *STOKES_RUN,
    )  # fmt: skip
    assert code == 1
    last = err.strip().splitlines()[-1]
    assert f"external structure node of run {run_id} did not come alive within 1.5 s" in last
    assert (f"start it with: inflatables node structure --run-id {run_id} --connect {endpoint}"
            in last)
    assert "--node-timeout" in last
    assert read_results(out_file).status == "failed"
    assert processes_of(run_id) == []


@pytest.mark.integration
def test_a_call_longer_than_the_call_timeout_is_a_clear_error(capsys, tmp_path):
    """The node's first call builds a structure of 4000 elements (tens of ms), far longer
    than the 2 ms allowed here. (Not the warm-up: the node declares itself alive after it,
    so no call waits for it.)"""
    import coordinator.run.claims

    run_id = "calltimeout" + coordinator.run.claims.new_run_id()[:6]
    out_file = tmp_path / "x.h5"
    code, _, err = run_cli(capsys, "run", "--quiet", "--out", str(out_file), "--run-id",
                           run_id, "--call-timeout", "0.002", *TINY_RUN,
                           "--set", "geometry.elements=4000")
    assert code == cli.EXIT_FAILED
    last = err.strip().splitlines()[-1]
    assert f"NodeTimeout: structure.instantiate of run {run_id}: no answer within 0.002 s" in last
    assert "wants a larger --call-timeout" in last
    assert read_results(out_file).status == "failed"
    assert processes_of(run_id) == []


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--external", "fluid", *STOKES_RUN], "--external needs --listen ENDPOINT"),
        (
            ["--listen", "tcp/127.0.0.1:1", "--external", "fluid", *TINY_RUN],
            "--external fluid: this scene runs no fluid node (fluid.model = 'uniform'); "
            "accepted: structure",
        ),
        (["--in-process", "--listen", "tcp/127.0.0.1:1", *TINY_RUN],
         "--in-process runs no nodes: --listen does not apply"),
        (["--run-id", "a/b", *TINY_RUN], "--run-id: run_id must be a non-empty string"),
        (["--node-timeout", "0", *TINY_RUN], "--node-timeout must be > 0 seconds, got 0"),
        (["--call-timeout", "-1", *TINY_RUN], "--call-timeout must be > 0 seconds, got -1"),
        (["--in-process", "--call-timeout", "5", "--run-id", "x", *TINY_RUN],
         "--in-process runs no nodes: --run-id, --call-timeout do not apply"),
        (["--listen", "7447", *TINY_RUN], "--listen '7447': a zenoh endpoint is PROTOCOL/"),
    ],
    ids=["no-listen", "no-such-node", "in-process", "bad-run-id", "timeout", "call-timeout",
         "in-process-two", "endpoint"],
)
def test_bad_node_options_are_one_line_errors(capsys, tmp_path, argv, message):
    out_file = tmp_path / "x.h5"
    code, out, err = run_cli(capsys, "run", "--quiet", "--out", str(out_file), *argv)
    assert code == cli.EXIT_BAD_INPUT
    assert err.startswith("inflatables: error: ") and message in err
    assert len(err.strip().splitlines()) == 1
    assert not out_file.exists()


def test_the_first_run_says_that_the_kernels_compile(capsys, tmp_path, monkeypatch):
    """After the session's warm-up every kernel module has numba index files; a module
    without them reads as not compiled, and a run then says so before it starts (the
    first run after an installation pauses while the kernels compile)."""
    assert command.kernels_cached()
    monkeypatch.setattr(command, "COMPILED_MODULES",
                        (*command.COMPILED_MODULES, "coordinator.run.scene"))
    assert not command.kernels_cached()
    code, _, err = run_cli(capsys, "run", "--in-process", "--out", str(tmp_path / "a.h5"),
                           *TINY_RUN)
    assert code == 0, err
    assert "first run after an installation: the components compile their numba kernels" in err
    monkeypatch.undo()
    code, _, err = run_cli(capsys, "run", "--in-process", "--out", str(tmp_path / "b.h5"),
                           *TINY_RUN)
    assert code == 0 and "compile" not in err

