"""What a module or a run loads: the codec, the message checks and the keys load without
zenoh (docs/design.md#wire-protocol); the coordinator of a three-process run loads no numba.

Each import runs in a fresh interpreter, so modules that the test session has loaded
already do not hide what the imported module pulls in.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
HEAVY = ("zenoh", "scipy", "h5py", "matplotlib", "threadpoolctl")
OURS = ("coordinator", "structure_node", "fluid_node")


def loaded_after(statement: str) -> set[str]:
    """Top-level names of the modules loaded by ``statement`` in a fresh interpreter."""
    code = (
        "import json, sys\n"
        f"{statement}\n"
        "print(json.dumps(sorted({name.split('.')[0] for name in sys.modules})))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    return set(json.loads(done.stdout.splitlines()[-1]))


@pytest.mark.parametrize(
    "statement",
    [
        "import inflatables.wire",
        "import inflatables.wire.codec",
        "import inflatables.wire.keys",
        "from inflatables.wire.codec import encode, decode, parse_request, reply_result",
    ],
)
def test_the_zenoh_free_parts_import_no_zenoh(statement: str) -> None:
    loaded = loaded_after(statement + "\nimport inflatables.wire.codec as c; assert c.__file__")
    assert "zenoh" not in loaded
    assert not loaded & {*HEAVY, *OURS}, sorted(loaded & {*HEAVY, *OURS})


def test_the_codec_round_trips_without_zenoh() -> None:
    loaded = loaded_after(
        "import numpy as np\n"
        "from inflatables.wire.codec import decode, encode\n"
        "x = np.arange(6.0).reshape(3, 2)\n"
        "assert decode(encode({'x': x}))['x'].tobytes() == x.tobytes()"
    )
    assert "zenoh" not in loaded and "inflatables" in loaded


def test_the_proxy_does_import_zenoh() -> None:
    """The check above can fail: the modules with a session do load zenoh."""
    assert "zenoh" in loaded_after("import inflatables.wire.proxy")


def test_the_coordinator_of_a_three_process_run_loads_no_numba_and_starts_before_scipy(
        tmp_path) -> None:
    """The kernels are the nodes' business: importing numba (and through it llvmlite)
    cost the coordinator 0.16-0.2 s of its start, before it launched the nodes. Loading
    the scene and opening the results file need no scipy either (0.3 s to import, most of
    it scipy's own imports): the coordinator imports it with its time loop, once the
    nodes run and load their kernels, not before it has started them."""
    out = tmp_path / "run.h5"
    loaded = loaded_after(
        "import subprocess\n"
        "scipy_at_launch = []\n"
        "class Spy(subprocess.Popen):\n"
        "    def __init__(self, args, *rest, **options):\n"
        "        if any(str(a).endswith('_node.node') for a in args):\n"
        "            scipy_at_launch.append('scipy' in sys.modules)\n"
        "        super().__init__(args, *rest, **options)\n"
        "subprocess.Popen = Spy\n"
        "from coordinator.cli import main\n"
        f"assert main(['run', '--out', {str(out)!r}, '--quiet', '--set', 'run.t_end=2']) == 0\n"
        "assert scipy_at_launch == [False, False], scipy_at_launch"
    )
    assert "zenoh" in loaded and "h5py" in loaded  # it did run, three-process
    assert "numba" not in loaded and "llvmlite" not in loaded
    assert "scipy" in loaded  # the time loop's coupling did load it, after the launch


def test_the_structure_node_loads_no_scipy_sparse() -> None:
    """Only HermiteMesh.assemble_sparse (tests, studies) needs scipy.sparse (0.1 s to
    import): the structure node's component does not load it. (numba itself loads the
    scipy package, so the full module name is checked.)"""
    loaded_after("import structure_node.component, structure_node.node\n"
                 "assert 'scipy.sparse' not in sys.modules, 'scipy.sparse loaded'")
