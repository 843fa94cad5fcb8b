"""The command line's own messages: `scenes --show`, `--traceback` anywhere, the node's usage."""

import pytest
from test_cli import run_cli

from coordinator import cli
from coordinator.exits import CommandError
from coordinator.run.scene import load_scene, shipped_scenes


@pytest.mark.parametrize("name", list(shipped_scenes()))
def test_scenes_show_prints_a_scene_that_reads_back_the_same(capsys, tmp_path, name):
    """Every key with its value: the printed TOML loads to the very scene, key for key, and
    names every key of every section (defaults included, which the shipped file omits)."""
    code, out, err = run_cli(capsys, "scenes", "--show", name)
    assert code == 0 and err == ""
    copy = tmp_path / "copy.toml"
    copy.write_text(out)
    shipped, again = load_scene(name), load_scene(copy)
    assert again.sections == shipped.sections
    assert again.text == shipped.text
    for section, values in shipped.sections.items():
        for key in values:
            assert f"\n{key} = " in out, f"{section}.{key}"


def test_scenes_show_of_an_unknown_scene_is_one_line(capsys):
    code, _, err = run_cli(capsys, "scenes", "--show", "no-such-scene")
    assert code == 2
    assert err == ("inflatables: error: no shipped scene named 'no-such-scene'; shipped scenes: "
                   + ", ".join(sorted(shipped_scenes())) + "\n")


@pytest.mark.parametrize("where", ["before", "after"])
def test_traceback_is_accepted_before_and_after_the_command(capsys, tmp_path, where):
    """Without it the error is one line and exit 2; with it, anywhere, the error propagates."""
    missing = str(tmp_path / "missing.h5")
    code, _, err = run_cli(capsys, "info", missing)
    assert code == 2 and err == f"inflatables: error: results file {missing}: no such file\n"
    argv = ["--traceback", "info", missing] if where == "before" else ["info", missing,
                                                                        "--traceback"]
    with pytest.raises(CommandError, match="no such file"):
        cli.main(argv)


@pytest.mark.parametrize("component", ["structure", "fluid"])
def test_node_usage_names_the_inflatables_command(capsys, component):
    """`inflatables node fluid` (no run id, or no endpoint): exit 2 with the usage of
    `inflatables node fluid`, not of the module `fluid_node.node`."""
    for argv, reason in ((["node", component], "the following arguments are required: --run-id"),
                         (["node", component, "--run-id", "r1"], "give --connect ENDPOINT"),
                         (["node", component, "--run-id", "a b", "--connect", "tcp/h:1"],
                          "--run-id")):
        with pytest.raises(SystemExit) as exit_info:
            cli.main(argv)
        err = capsys.readouterr().err
        assert exit_info.value.code == 2
        assert err.startswith(f"usage: inflatables node {component} "), err
        assert f"inflatables node {component}: error: {reason}" in err
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["node", component, "--help"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: inflatables node {component} ")


def _free_port() -> int:
    """A TCP port of this machine nothing listens on (bound, then released)."""
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_an_unreachable_scheduler_fails_before_any_run_in_one_line(capsys, tmp_path):
    """A port nothing listens on: exit 2, one line naming the address, no run directory."""
    address = f"tcp://127.0.0.1:{_free_port()}"
    out = tmp_path / "study"
    code, _, err = run_cli(capsys, "study", "accuracy", "--elements", "8", "16",
                           "--scheduler", address, "--out", str(out))
    assert code == 2
    assert err == (f"inflatables: error: --scheduler {address}: no Dask scheduler answers "
                   "there (Connection refused); start one with `dask scheduler` or check "
                   "the address\n")
    assert not (out / "runs").exists()


def test_study_at_outside_the_runs_is_refused_before_any_run(capsys, tmp_path):
    """--at 1000 of runs to t = 2: exit 2, the time written as 1000 (not np.float64), and
    no run made."""
    out = tmp_path / "study"
    code, _, err = run_cli(capsys, "study", "accuracy", "--elements", "32", "64", "--workers",
                           "1", "--at", "1", "1000", "--set", "run.t_end=2", "--out", str(out))
    assert code == 2
    assert err == ("inflatables: error: --at 1000: outside the runs' time span [0, 2] "
                   "(run.t_end)\n")
    assert not (out / "runs").exists()
