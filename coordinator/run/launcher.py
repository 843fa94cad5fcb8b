"""Start the node processes of a run, wait for them, and always stop them.

See docs/design.md#wire-protocol.

::

    from coordinator.run.claims import new_run_id
    from coordinator.run.launcher import launch_nodes

    with launch_nodes(new_run_id(), ["structure", "fluid"]) as nodes:
        run_coupled(scene, nodes["structure"], nodes["fluid"])

:func:`launch_nodes` opens the coordinator's zenoh session listening on a fresh unix
socket ``unixsock-stream//tmp/inflatables-<run_id>.sock``, starts one process per
requested component (``python -P -m <component>_node.node --run-id ID --connect
ENDPOINT``, :func:`node_command`: a node imports the installed package whatever the
current directory holds; only the components asked for, so the uniform fluid starts no
fluid process), and waits until every node's liveliness token is there. On leaving the block,
normally, with an exception or with Ctrl-C, it terminates every process it started
(SIGTERM, then SIGKILL after a grace period), closes the session and removes the socket
and its ``.lock`` file.

The run id is claimed first (``coordinator.run.claims.claim_run``: of two runs started
with the same id exactly one gets it, the other gets ``RunIdInUse``).

Nodes on another machine: ``launch_nodes(run_id, ["structure", "fluid"],
listen=["tcp/0.0.0.0:7447"], external=["fluid"])`` also listens on the given endpoints,
starts only the structure node, prints to standard error the command that starts the
fluid node by hand (:func:`external_command`, e.g. ``inflatables node fluid --run-id ID
--connect tcp/thishost:7447``) and waits for the fluid node's liveliness token like for
the others. Such a node is not the launcher's process: the launcher never signals it;
it leaves after ``terminate`` or when the coordinator's liveliness token disappears.
"""

from __future__ import annotations

import contextlib
import os
import shlex
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import inflatables
import inflatables.wire.node
from inflatables.wire import DEFAULT_CALL_TIMEOUT
from inflatables.wire.keys import COORDINATOR, alive_key, call_key
from inflatables.wire.proxy import RemoteComponent, messages_sent
from inflatables.wire.session import open_session

from .claims import RunClaim, claim_run, socket_path

__all__ = ["NodeProcess", "NodeStartError", "Nodes", "connect_endpoint", "external_command",
           "code_environment", "launch_nodes", "module_command", "node_command"]

STDERR_TAIL_CHARS = 4000
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


_UNSPECIFIED_HOSTS = ("0.0.0.0", "[::]")


class NodeStartError(RuntimeError):
    """A node process exited or stayed silent before its liveliness token appeared."""


def connect_endpoint(listen: str) -> str:
    """The endpoint a node on another machine connects to for a listen endpoint.

    An unspecified address (``tcp/0.0.0.0:7447``, ``tcp/[::]:7447``) becomes this
    machine's host name (``tcp/thishost:7447``); any other endpoint is unchanged.
    """
    protocol_name, sep, address = listen.partition("/")
    host, colon, port = address.rpartition(":")
    if sep and colon and host in _UNSPECIFIED_HOSTS:
        return f"{protocol_name}/{socket.gethostname()}:{port}"
    return listen


def external_command(name: str, run_id: str, listen: Sequence[str]) -> list[str]:
    """argv that starts the node of component ``name`` by hand for run ``run_id``.

    ``inflatables node NAME --run-id ID --connect EP ...`` with one ``--connect`` per
    listen endpoint of the coordinator (see :func:`connect_endpoint`).
    """
    argv = ["inflatables", "node", name, "--run-id", run_id]
    for endpoint in listen:
        argv += ["--connect", connect_endpoint(endpoint)]
    return argv


@dataclass
class NodeProcess:
    """One started node: component name, pid and the process object."""

    name: str
    pid: int
    popen: subprocess.Popen = field(repr=False)
    log: IO[bytes] = field(repr=False)

    def output_tail(self, chars: int = STDERR_TAIL_CHARS) -> str:
        """The last ``chars`` characters of the node's stdout and stderr."""
        self.log.flush()
        self.log.seek(0)
        return self.log.read().decode(errors="replace")[-chars:]


@dataclass
class Nodes:
    """What :func:`launch_nodes` yields: the proxies by component name, and the processes."""

    run_id: str
    endpoint: str
    session: Any
    components: dict[str, RemoteComponent]
    processes: list[NodeProcess]
    listen: list[str] = field(default_factory=list)
    external: list[str] = field(default_factory=list)
    _restart: Any = field(default=None, repr=False)
    restarts: list[dict] = field(default_factory=list)
    """Nodes started again because they were killed before they came alive: time 0,
    step 0, node, cause (``launch_nodes``' ``start_restarts``)."""

    def __getitem__(self, name: str) -> RemoteComponent:
        return self.components[name]

    def restart(self, name: str) -> RemoteComponent:
        """A new node for component ``name`` (the old one dead or hung): what is left of
        its process is killed, a new process started (an external node is waited for
        again, with the command printed) and its new proxy returned; NodeStartError if
        it does not come alive."""
        if self._restart is None:
            raise RuntimeError("these nodes cannot be restarted")
        return self._restart(name)

    def messages_sent(self) -> dict[str, int]:
        """Calls sent to each component of this run by this process."""
        return messages_sent(self.run_id)


def node_command(name: str) -> list[str]:
    """argv prefix of the node of component ``name``: ``python -P -m <name>_node.node``
    (:func:`module_command`)."""
    return module_command(f"{name}_node.node")


def module_command(module: str) -> list[str]:
    """argv that runs the project's ``module`` as a script: ``python -P -m <module>``.

    ``-P`` (Python 3.11+) leaves the current directory out of ``sys.path``: a directory
    holding packages of the same names (a user's own ``coordinator/``, a copy of
    ``structure_node/``) is not imported. The project's code comes from where this
    process's comes from (``PYTHONPATH``, :func:`code_environment`). On Python 3.10,
    which has no ``-P``, the same through ``runpy`` with the first entry of ``sys.path``
    (the current directory, for ``-c``) removed.
    """
    if sys.version_info >= (3, 11):
        return [sys.executable, "-P", "-m", module]
    return [sys.executable, "-c", "import runpy, sys; del sys.path[0]; "
            f"runpy.run_module({module!r}, run_name='__main__', alter_sys=True)"]


def code_environment(env: Mapping[str, str]) -> dict[str, str]:
    """``env`` with the folder this process's project code comes from first on
    ``PYTHONPATH``: a process started with :func:`module_command` imports the same code as
    this one, also from a source tree."""
    env = dict(env)
    source_root = str(Path(inflatables.__file__).resolve().parents[1])
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if source_root not in paths:
        paths.insert(0, source_root)
    env["PYTHONPATH"] = os.pathsep.join(paths)
    return env


def _child_environment() -> dict[str, str]:
    env = code_environment(os.environ)
    env.update({name: "1" for name in _THREAD_VARIABLES})
    # a started node leaves with this process, even before it could see its token
    env[inflatables.wire.node.COORDINATOR_PID_VARIABLE] = str(os.getpid())
    return env


def _stop(processes: Sequence[NodeProcess], grace: float) -> None:
    """SIGTERM every running node, SIGKILL those still running after ``grace`` s."""
    try:
        for node in processes:
            if node.popen.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    node.popen.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace
        for node in processes:
            with contextlib.suppress(subprocess.TimeoutExpired):
                node.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
    finally:  # also when interrupted while waiting
        for node in processes:
            if node.popen.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    node.popen.kill()
                node.popen.wait()


def _close_logs(processes: Sequence[NodeProcess]) -> None:
    for node in processes:
        node.log.close()


def _remove_socket(endpoint: str) -> None:
    prefix = "unixsock-stream/"
    if endpoint.startswith(prefix):
        path = endpoint[len(prefix) :]
        for leftover in (path, path + ".lock"):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(leftover)


def _check_options(
    run_id: str,
    names: list[str],
    timeout: float,
    grace: float,
    external: Sequence[str],
    listen: Sequence[str],
) -> None:
    if not names or len(set(names)) != len(names):
        raise ValueError(f"components must be a non-empty list of distinct names, got {names}")
    for name in names:
        call_key(run_id, name, "check")
    if not timeout > 0 or not grace >= 0:
        raise ValueError(f"timeout must be > 0 and grace >= 0, got {timeout!r}, {grace!r}")
    unknown = [name for name in external if name not in names]
    if unknown or len(set(external)) != len(external):
        raise ValueError(
            f"external components {list(external)} must be distinct names among the run's "
            f"components {names}"
        )
    if external and not listen:
        raise ValueError(
            f"external components {list(external)} need a listen endpoint that their nodes "
            "can reach, e.g. listen=['tcp/0.0.0.0:7447']"
        )


@contextlib.contextmanager
def launch_nodes(
    run_id: str,
    components: Sequence[str],
    endpoint: str | None = None,
    timeout: float = 30.0,
    call_timeout: float = DEFAULT_CALL_TIMEOUT,
    grace: float = 3.0,
    commands: Mapping[str, Sequence[str]] | None = None,
    listen: Sequence[str] = (),
    external: Sequence[str] = (),
    claim: RunClaim | None = None,
    meanwhile: Callable[[], object] | None = None,
    start_restarts: int = 0,
) -> Iterator[Nodes]:
    """Start one node process per component and yield their proxies; stop them on exit.

    Parameters
    ----------
    run_id : str
        The run's id (see :func:`new_run_id`), in every key expression.
    components : sequence of str
        Component names to start, e.g. ``["structure"]`` or ``["structure", "fluid"]``;
        component ``c`` runs ``python -P -m c_node.node`` (:func:`node_command`).
    endpoint : str, optional
        Endpoint the coordinator listens on and the nodes connect to. Default: the fresh
        unix socket ``unixsock-stream//tmp/inflatables-<run_id>.sock``.
    timeout : float
        Seconds to wait for every node's liveliness token (external nodes included).
    call_timeout : float
        Timeout of each remote call (:class:`~coordinator.RemoteComponent`).
    grace : float
        Seconds between SIGTERM and SIGKILL when stopping the nodes.
    commands : mapping, optional
        Command (argv prefix) per component instead of :func:`node_command`;
        ``--run-id`` and ``--connect`` are appended.
    listen : sequence of str
        More endpoints the coordinator listens on, for nodes on other machines, e.g.
        ``["tcp/0.0.0.0:7447"]``.
    external : sequence of str
        Components (a subset of ``components``) whose nodes the user starts by hand,
        elsewhere: not started here; the command that starts each is printed to
        standard error (:func:`external_command`), then the launcher waits for its
        token. Needs ``listen``.
    claim : RunClaim, optional
        The run id, already claimed by the caller (:func:`claim_run`); the launcher takes
        it over and releases it on return. Default: the launcher claims the run id itself
        (unless ``endpoint`` is given).
    meanwhile : callable, optional
        Called once the node processes are started, before the launcher waits for their
        tokens: work of the caller's that can overlap the nodes' start (the CLI imports its
        time loop there). ``timeout`` counts from its return. An exception from it stops
        the nodes and propagates.

    Raises
    ------
    ValueError
        For an empty or repeated component list, a bad run id, a non-positive timeout,
        or an external component that is not in ``components`` or without ``listen``.
    RunIdInUse
        If the run id is in use (claimed by a live process: :func:`claim_run`); a
        ``FileExistsError``.
    NodeStartError
        If a node exits before its liveliness token appears (with its output tail), or
        the token does not appear within ``timeout`` (for an external node, with the
        command to start it).
    """
    with contextlib.ExitStack() as cleanup:
        if claim is not None:  # ours now, whatever happens
            cleanup.callback(claim.release)
            if claim.run_id != run_id or not claim.held:
                raise ValueError(f"claim {claim!r} is not a held claim of run {run_id!r}")
        names, external, listen = list(components), list(external), list(listen)
        _check_options(run_id, names, timeout, grace, external, listen)
        if endpoint is None:
            if claim is None:
                claim = claim_run(run_id)
                cleanup.callback(claim.release)
            endpoint = f"unixsock-stream/{socket_path(run_id)}"
        commands = dict(commands or {})
        env = _child_environment()
        processes: list[NodeProcess] = []
        proxies: dict[str, RemoteComponent] = {}
        restarts: list[dict] = []
        # Clean-up runs in reverse order of registration, each step also when an earlier
        # one raised (e.g. a second Ctrl-C while _stop waits): stop the processes, close
        # the proxies, undeclare the token, close the session and the logs, remove the
        # sockets, and last of all release the claim. A socket is removed only when this
        # run listened on it (the claim's own socket: by the claim).
        cleanup.callback(_close_logs, processes)
        session = open_session(listen=[endpoint, *listen])
        for listened in (endpoint, *listen):
            cleanup.callback(_remove_socket, listened)
        cleanup.callback(session.close)
        token = session.liveliness().declare_token(alive_key(run_id, COORDINATOR))
        cleanup.callback(token.undeclare)
        closing_proxies = cleanup.enter_context(contextlib.ExitStack())
        cleanup.callback(_stop, processes, grace)
        def start(name: str) -> None:
            """A proxy for ``name`` and, unless it is external, its node process."""
            proxies[name] = RemoteComponent(session, run_id, name, timeout=call_timeout)
            closing_proxies.callback(proxies[name].close)
            if name in external:
                return
            argv = list(commands.get(name, node_command(name)))
            argv += ["--run-id", run_id, "--connect", endpoint]
            log = tempfile.TemporaryFile(prefix=f"inflatables-{run_id}-{name}-")
            try:
                popen = subprocess.Popen(
                    argv,
                    env=env,
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                )
            except BaseException:
                log.close()
                raise
            processes.append(NodeProcess(name, popen.pid, popen, log))

        def wait(started: Sequence[str]) -> None:
            """Until every node of ``started`` is alive (NodeStartError otherwise)."""
            deadline = time.monotonic() + timeout
            for name in started:
                if name not in external:
                    continue
                print(
                    f"inflatables: run {run_id}: waiting up to {timeout:g} s for the {name} "
                    f"node; start it (on any machine that reaches {', '.join(listen)}) with:\n"
                    f"  {shlex.join(external_command(name, run_id, listen))}",
                    file=sys.stderr,
                    flush=True,
                )
            # the newest process of each component (a restarted one has older ones)
            newest = {node.name: node for node in processes if node.name in started}
            for node in newest.values():
                while not proxies[node.name].wait_alive(0.02):
                    if node.popen.poll() is not None and (
                            node.popen.returncode < 0 and len(restarts) < start_restarts):
                        restarts.append({"time": 0.0, "step": 0, "node": node.name, "cause": (
                            f"{node.name} node (pid {node.pid}) was killed by signal "
                            f"{-node.popen.returncode} before it came alive")})
                        proxies[node.name].close()
                        start(node.name)
                        node = processes[-1]
                        continue
                    if node.popen.poll() is not None:
                        raise NodeStartError(
                            f"{node.name} node (pid {node.pid}) exited with status "
                            f"{node.popen.returncode} before it came alive; its output "
                            f"ends:\n{node.output_tail()}"
                        )
                    if time.monotonic() > deadline:
                        raise NodeStartError(
                            f"{node.name} node (pid {node.pid}) did not come alive within "
                            f"{timeout:g} s; its output ends:\n{node.output_tail()}"
                        )
            for name in [name for name in started if name in external]:
                while not proxies[name].wait_alive(
                        min(0.1, max(0.0, deadline - time.monotonic()))):
                    if time.monotonic() < deadline:
                        continue
                    raise NodeStartError(
                        f"external {name} node of run {run_id} did not come alive within "
                        f"{timeout:g} s (no liveliness token from any node on "
                        f"{', '.join(listen)}); start it with: "
                        f"{shlex.join(external_command(name, run_id, listen))} "
                        "(or allow more time: inflatables run --node-timeout SECONDS)"
                    )

        def restart(name: str) -> RemoteComponent:
            """Replace the node of ``name``: end what is left of its process, start a new
            one (or wait for an external one again) and return its new proxy."""
            old = proxies[name]
            _stop([node for node in processes if node.name == name], 0.0)
            # the old token must be gone before the new proxy watches the same key, or
            # its late removal would read as the new node's death
            old.wait_gone(timeout)
            old.close()
            start(name)
            wait([name])
            return proxies[name]

        for name in names:
            start(name)
        if meanwhile is not None:
            meanwhile()
        wait(names)
        yield Nodes(run_id, endpoint, session, proxies, processes, listen, external, restart,
                    restarts)
