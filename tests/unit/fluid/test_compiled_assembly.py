"""The compiled Stokes assembly (fluid_node.kernels.stokes) against the numpy assembly it
replaced (stokes_reference.py, built from the numpy panel integrals of
fluid_node.panel_integrals), against the same formulas in extended precision, and against
facts of its own: quadrature, the symmetry of the Stokeslet, the translation identity and
the split columns."""

import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import quad
from stokes_reference import stokes_rows_reference

from fluid_node.kernels.stokes import CHUNK
from fluid_node.operators import stokes_collocation_system, stokes_operators
from fluid_node.panels import Panels

VISCOSITY = 0.3
TOLERANCE = 1e-12
"""Largest difference to the numpy assembly, relative to the largest entry."""


def _polygon(kind: str, n: int, seed: int) -> Panels:
    """Random polygons with n nodes: convex (an ellipse at jittered angles) or not (a star
    with random radii, simple because the angles increase). The angles are uniform up to
    +-40 % of their spacing: the closed forms lose digits as powers of r / h for short
    panels seen from far away (test_as_accurate_as_the_numpy_assembly_in_extended_precision),
    so that two faithful evaluations of them differ by more than round-off there."""
    rng = np.random.default_rng(seed)
    angle = 2.0 * np.pi * (np.arange(n) + rng.uniform(-0.4, 0.4, n)) / n
    if kind == "convex":
        points = np.column_stack((1.3 * np.cos(angle), 0.7 * np.sin(angle)))
    else:
        radius = 1.0 + 0.35 * rng.uniform(-1.0, 1.0, n)
        points = np.column_stack((radius * np.cos(angle), radius * np.sin(angle)))
    return Panels.from_polygon(points + rng.uniform(-1.0, 1.0, 2))


def _case(panels: Panels, seed: int, hinges: bool, points: bool, q: int, bubble: bool):
    """Rows, points, splits, velocity fields (n, 2, q) and bubbles of one comparison: with
    hinges the nodes 0 and n // 2 (a chunk boundary too when n > CHUNK) are split, their
    rows replaced by points inside their panels, as StokesFlow does."""
    rng = np.random.default_rng(seed)
    n = panels.n
    split = np.empty((0, 2), dtype=int)
    nodes = np.arange(n)
    panel, fraction = np.empty(0, dtype=int), np.empty(0)
    if hinges:
        corner = n // 2 if n <= CHUNK else CHUNK
        split = np.array([[0, n - 1], [corner, corner]])
        nodes = np.setdiff1d(nodes, split[:, 0])
        panel = np.array([0, n - 1, corner - 1, corner])
        fraction = np.full(4, 0.5)
    if points:
        extra = rng.choice(n, 5, replace=False)
        panel = np.concatenate((panel, extra))
        fraction = np.concatenate((fraction, rng.uniform(0.05, 0.95, 5)))
    velocity = rng.normal(size=(n, 2, q))
    amplitudes = rng.normal(size=(n, q)) if bubble else None
    return nodes, panel, fraction, split, velocity, amplitudes


def _compiled(panels, nodes, panel, fraction, split, velocity, bubble):
    return stokes_collocation_system(panels, VISCOSITY, velocity, nodes, panel, fraction,
                                     split, bubble)


def _relative(got: np.ndarray, expected: np.ndarray) -> float:
    return float(np.abs(got - expected).max() / np.abs(expected).max())


CASES = [
    # kind, n, hinges, points, q, bubble
    ("convex", 24, False, False, 1, False),
    ("convex", 57, True, True, 3, True),
    ("star", 40, False, True, 2, True),
    ("star", 61, True, False, 1, True),
    ("star", 96, True, True, 4, False),
    ("convex", CHUNK, True, False, 1, True),
    ("star", CHUNK + 37, True, True, 2, True),  # two chunks, a split node at the boundary
]


@pytest.mark.parametrize("kind, n, hinges, points, q, bubble", CASES)
def test_compiled_rows_equal_the_numpy_assembly(kind, n, hinges, points, q, bubble):
    panels = _polygon(kind, n, seed=n)
    nodes, panel, fraction, split, velocity, amplitudes = _case(panels, n + 1, hinges, points,
                                                                q, bubble)
    single, applied = _compiled(panels, nodes, panel, fraction, split, velocity, amplitudes)
    ref_single, ref_applied = stokes_rows_reference(panels, VISCOSITY, nodes, panel, fraction,
                                                    split, velocity, amplitudes)
    assert single.shape == ref_single.shape and applied.shape == ref_applied.shape
    assert _relative(single, ref_single) <= TOLERANCE
    assert _relative(applied, ref_applied) <= TOLERANCE


@pytest.mark.parametrize("blocks", [1, 2, 3, 7])
def test_threaded_rows_equal_the_serial_rows_bit_for_bit(blocks):
    """Every row is computed by the same operations whichever thread takes its block: two
    chunks, split nodes (one at the chunk boundary), panel points and bubbles."""
    from fluid_node import operators
    from fluid_node.kernels.stokes import stokes_rows, stokes_rows_threaded

    panels = _polygon("star", CHUNK + 37, seed=3)
    nodes, panel, fraction, split, velocity, amplitudes = _case(panels, 4, True, True, 2, True)
    split_node, split_panel = operators.split_topology(panels.n, split)
    count, n = len(nodes) + len(panel), panels.n
    columns = 2 * n + 2 * len(split_node)
    arguments = (panels.nodes, panels.tangents, panels.normals, panels.lengths,
                 nodes.astype(np.int64), panel.astype(np.int64), fraction, split_node,
                 split_panel, velocity, amplitudes, 0.25)
    serial = np.full((2 * count, columns), np.nan), np.full((2 * count, 2), np.nan)
    threaded = np.full((2 * count, columns), np.nan), np.full((2 * count, 2), np.nan)
    assert stokes_rows(*arguments, *serial) == 0
    assert stokes_rows_threaded(*arguments, *threaded, blocks) == 0
    for got, expected in zip(threaded, serial, strict=True):
        assert np.isfinite(expected).all()
        assert np.array_equal(got, expected)
    bad_nodes = nodes.astype(np.int64).copy()
    bad_nodes[3] = n
    assert stokes_rows_threaded(*arguments[:4], bad_nodes, *arguments[5:], *threaded,
                                blocks) == 1


def test_the_system_is_the_same_on_threads_or_not(monkeypatch):
    """stokes_collocation_system shares the rows among threads from THREADED_PAIRS on;
    the result does not depend on it."""
    from fluid_node import operators

    panels = _polygon("convex", 96, seed=8)
    nodes, panel, fraction, split, velocity, amplitudes = _case(panels, 9, True, True, 1, True)
    monkeypatch.setattr(operators, "THREADED_PAIRS", 0)
    threaded = _compiled(panels, nodes, panel, fraction, split, velocity, amplitudes)
    monkeypatch.setattr(operators, "THREADED_PAIRS", 10**12)
    serial = _compiled(panels, nodes, panel, fraction, split, velocity, amplitudes)
    for got, expected in zip(threaded, serial, strict=True):
        assert np.array_equal(got, expected)


def test_stokes_flow_makes_the_same_system_in_one_call_as_in_its_parts(monkeypatch):
    """StokesFlow makes its bordered system and right-hand side in one compiled call
    (kernels.stokes.stokes_system) below THREADED_PAIRS, and from the rows of
    stokes_collocation_system (on threads or not) and the border from there on: the
    systems, right-hand sides and tractions are the same bit for bit, for a wall closed
    by the inlet (bubbles, double nodes) and for a closed polygon (neither)."""
    from fluid_shapes import pancake_wall

    from fluid_node import load_model, operators
    from fluid_node.models import inlet, stokes

    X = pancake_wall(12)
    rng = np.random.default_rng(5)
    U = 0.02 * rng.normal(size=X.shape)
    U[[0, -1]] = 0.0
    panel_flux = 0.01 * rng.normal(size=len(X) - 1)
    solve_checked = stokes.solve_checked
    runs = []
    for fused_below, threads_from in ((10**12, 10**12), (0, 10**12), (0, 0)):
        monkeypatch.setattr(stokes, "THREADED_PAIRS", fused_below)
        monkeypatch.setattr(operators, "THREADED_PAIRS", threads_from)
        systems = []

        def capture(system, rhs, *args, systems=systems):
            systems.append((system.copy(), rhs.copy()))
            return solve_checked(system, rhs, *args)

        monkeypatch.setattr(stokes, "solve_checked", capture)
        model = load_model("stokes", {"viscosity": VISCOSITY})
        panels, V, _, _ = inlet.inlet_contour(X, U, 0.0, model.inlet_fractions)
        tractions = (model.solve(X, U, {"flux": 0.0}, panel_flux),
                     model.traction_on_closed_contour(panels.nodes, V))
        runs.append((systems, tractions))
    (fused, fused_tractions), *others = runs
    for systems, tractions in others:
        for (system, rhs), (expected_system, expected_rhs) in zip(systems, fused, strict=True):
            assert np.array_equal(system, expected_system) and np.array_equal(rhs, expected_rhs)
        for traction, expected in zip(tractions, fused_tractions, strict=True):
            assert np.array_equal(traction, expected)


def test_study_workersshare_the_cores():
    """A local study worker limits its numba threads so that the workers side by side ask
    for no more threads than there are cores."""
    import numba

    from coordinator.studies.cases import share_the_cores

    before = numba.get_num_threads()
    try:
        share_the_cores(1)
        assert numba.get_num_threads() == 1
        share_the_cores(10**6)
        assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS
    finally:
        numba.set_num_threads(before)


def test_single_field_and_bubble_vector_forms():
    """velocity (n, 2) and bubble (n,) give the (2r,) form of the (n, 2, 1) call."""
    panels = _polygon("star", 30, seed=5)
    nodes, panel, fraction, split, velocity, amplitudes = _case(panels, 6, True, True, 1, True)
    single, applied = _compiled(panels, nodes, panel, fraction, split, velocity[:, :, 0],
                                amplitudes[:, 0])
    wide_single, wide_applied = _compiled(panels, nodes, panel, fraction, split, velocity,
                                          amplitudes)
    assert applied.shape == (single.shape[0],)
    assert np.array_equal(single, wide_single) and np.array_equal(applied, wide_applied[:, 0])


def test_as_accurate_as_the_numpy_assembly_in_extended_precision():
    """Where the closed forms lose digits (short panels seen from far away: the hinge panels
    of the pancake, h / r ~ 1e-4) the numpy and the compiled assembly differ from the same
    formulas evaluated in long double by the same amount."""
    angle = np.linspace(-0.5 * np.pi, 0.5 * np.pi, 41)
    wall = np.column_stack((2.5 * np.cos(angle), np.sin(angle)))
    graded = np.concatenate(([0.0], 0.5 ** np.arange(10, 0, -1), [1.0]))
    inlet = np.column_stack((np.zeros(10), 1.0 - 2.0 * graded[1:-1]))
    panels = Panels.from_polygon(np.concatenate((wall, inlet)))
    nodes, panel, fraction, split, velocity, amplitudes = _case(panels, 3, True, True, 1, True)
    single, applied = _compiled(panels, nodes, panel, fraction, split, velocity, amplitudes)
    reference = stokes_rows_reference(panels, VISCOSITY, nodes, panel, fraction, split,
                                      velocity, amplitudes)
    long = np.longdouble
    extended = Panels(*(np.asarray(getattr(panels, name), dtype=long)
                        for name in ("nodes", "lengths", "tangents", "normals")))
    exact = stokes_rows_reference(extended, VISCOSITY, nodes, panel, fraction, split,
                                  velocity.astype(long), amplitudes.astype(long))
    for got, numpy_value, best in zip((single, applied), reference, exact, strict=True):
        numpy_error = float(np.abs(numpy_value - best).max())
        error = float(np.abs(got - best).max())
        assert error <= 2.0 * numpy_error + 1e-15 * float(np.abs(best).max())


def _stokeslet_by_quadrature(panels: Panels, target, j, shape, i, k):
    """int_panel j S_ik(target - y) N_shape ds by adaptive quadrature, 1/(4 pi mu) included."""
    start, t, h = panels.nodes[j], panels.tangents[j], panels.lengths[j]

    def integrand(s):
        r = target - (start + s * t)
        r_sq = r @ r
        if r_sq == 0.0:
            return 0.0
        weight = s / h if shape else 1.0 - s / h
        value = -0.5 * np.log(r_sq) * (i == k) + r[i] * r[k] / r_sq
        return value * weight / (4.0 * np.pi * VISCOSITY)

    along = float((target - start) @ t)
    points = [along] if 0.0 < along < h else None  # the log singularity on the panel
    return quad(integrand, 0.0, h, points=points, limit=200, epsabs=1e-14, epsrel=1e-12)[0]


@pytest.mark.filterwarnings("ignore::scipy.integrate.IntegrationWarning")
def test_nodal_and_split_columns_match_quadrature():
    """Entries of V_s far from and next to the target, in the nodal columns and the split
    columns, on two chunks (the split node at the chunk boundary)."""
    n = CHUNK + 9
    panels = _polygon("convex", n, seed=2)
    corner = CHUNK
    split = np.array([[0, n - 1], [corner, corner]])
    nodes = np.array([3, corner - 2, corner + 4])
    panel, fraction = np.array([corner, n - 1]), np.array([0.5, 0.25])
    single, _ = stokes_collocation_system(panels, VISCOSITY, np.zeros((n, 2)), nodes, panel,
                                          fraction, split)
    count = len(nodes) + len(panel)
    points = panels.nodes[panel] + (fraction * panels.lengths[panel])[:, None] * panels.tangents[
        panel]
    targets = np.concatenate((panels.nodes[nodes], points))
    for row in (0, 1, 2, 3, 4):
        for i, k in ((0, 0), (0, 1), (1, 1)):
            # a plain node column: the end of panel col - 1 plus the start of panel col
            for col in (2, corner - 1, corner + 3, n - 2):
                expected = (_stokeslet_by_quadrature(panels, targets[row], col - 1, 1, i, k)
                            + _stokeslet_by_quadrature(panels, targets[row], col, 0, i, k))
                got = single[i * count + row, k * n + col]
                assert got == pytest.approx(expected, rel=1e-9, abs=1e-12)
            # node 0 keeps panel 0's start, its split value is panel n - 1's end; the corner
            # keeps panel corner - 1's end, its split value is panel corner's start
            for column, j, shape in ((0, 0, 0), (corner, corner - 1, 1)):
                got = single[i * count + row, k * n + column]
                assert got == pytest.approx(
                    _stokeslet_by_quadrature(panels, targets[row], j, shape, i, k),
                    rel=1e-9, abs=1e-12)
            for e, (j, shape) in enumerate(((n - 1, 1), (corner, 0))):
                got = single[i * count + row, 2 * n + k * 2 + e]
                assert got == pytest.approx(
                    _stokeslet_by_quadrature(panels, targets[row], j, shape, i, k),
                    rel=1e-9, abs=1e-12)


def test_stokeslet_symmetry_translation_and_split_columns():
    """V_s (x, y) = (y, x) exactly; a uniform translation gives (c + K_s) u = 0 at the
    nodes and at the points; a split node's two columns add up to its nodal column."""
    n = CHUNK + 21
    panels = _polygon("star", n, seed=11)
    nodes, panel, fraction, split, _, _ = _case(panels, 12, True, True, 1, False)
    count = len(nodes) + len(panel)
    translation = np.tile([0.4, -1.7], (n, 1))
    single, applied = stokes_collocation_system(panels, VISCOSITY, translation, nodes, panel,
                                                fraction, split)
    assert np.array_equal(single[:count, n : 2 * n], single[count:, :n])
    assert np.abs(applied).max() < 1e-12
    merged, _ = stokes_collocation_system(panels, VISCOSITY, translation, nodes, panel,
                                          fraction)
    combined = single[:, : 2 * n].copy()
    k = len(split)
    combined[:, split[:, 0]] += single[:, 2 * n : 2 * n + k]
    combined[:, n + split[:, 0]] += single[:, 2 * n + k :]
    assert np.abs(combined - merged).max() <= 1e-14 * np.abs(merged).max()


def test_formed_double_layer_reproduces_the_applied_one():
    """stokes_operators (the kernel applied to the 2n unit velocities) against the applied
    form for a random velocity."""
    panels = _polygon("star", 33, seed=8)
    nodes, panel, fraction, split, velocity, _ = _case(panels, 9, True, True, 1, False)
    _, double = stokes_operators(panels, VISCOSITY, nodes, panel, fraction, split)
    _, applied = stokes_collocation_system(panels, VISCOSITY, velocity[:, :, 0], nodes, panel,
                                           fraction, split)
    exact = double @ velocity[:, :, 0].T.reshape(-1)
    assert np.abs(applied - exact).max() <= 1e-13 * np.abs(exact).max()


def test_rows_written_into_a_larger_matrix():
    """``out``: V_s in the leading block of a larger matrix, bit for bit the rows of the
    plain call, the other entries untouched; an out too small or not C-contiguous is
    rejected."""
    panels = _polygon("star", 41, seed=4)
    nodes, panel, fraction, split, velocity, amplitudes = _case(panels, 5, True, True, 1, True)
    single, applied = _compiled(panels, nodes, panel, fraction, split, velocity, amplitudes)
    rows, columns = single.shape
    out = np.full((rows + 3, columns + 3), 7.0)
    block, into = stokes_collocation_system(panels, VISCOSITY, velocity, nodes, panel,
                                            fraction, split, amplitudes, out=out)
    assert np.shares_memory(block, out) and np.array_equal(block, single)
    assert np.array_equal(into, applied)
    assert np.all(out[rows:] == 7.0) and np.all(out[:, columns:] == 7.0)
    for bad in (np.empty((rows, columns - 1)), np.empty((rows + 3, columns + 3), order="F")):
        expected = rf"out must be a writeable C-contiguous float64 array of at least \({rows}, "
        with pytest.raises(ValueError, match=expected):
            stokes_collocation_system(panels, VISCOSITY, velocity, nodes, panel, fraction,
                                      split, amplitudes, out=bad)


def test_partial_sums_equal_the_sum():
    """The partial sums of the free term (kernels.stokes._row_sum) are the sum: exact
    where every partial sum is (integers), to round-off otherwise, at every length mod 4."""
    import math

    from fluid_node.kernels.stokes import _row_sum

    rng = np.random.default_rng(3)
    for length in range(10):
        integers = rng.integers(-1000, 1000, length).astype(float)
        assert _row_sum(integers) == integers.sum()
        values = rng.normal(size=length + 40)
        assert abs(_row_sum(values) - math.fsum(values)) <= 1e-14 * np.abs(values).sum()


@pytest.mark.parametrize("argument, value", [("nodes", [0, 99]), ("panel", [-1])])
def test_indices_out_of_range_are_rejected(argument, value):
    panels = _polygon("convex", 12, seed=1)
    call = {"nodes": np.arange(12), "panel": (), "fraction": ()}
    call[argument] = value
    if argument == "panel":
        call["fraction"] = [0.5]
    with pytest.raises(ValueError, match=argument):
        stokes_collocation_system(panels, VISCOSITY, np.zeros((12, 2)), **call)


def test_importing_the_package_compiles_nothing():
    """numba (and the kernel) are imported on the first assembly, not with fluid_node."""
    code = ("import sys, fluid_node, fluid_node.models, fluid_node.component; "
            "print('numba' in sys.modules, 'fluid_node.kernels.stokes' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "False"]


def _numpy_border(panels, kept, point_panel, split, scale, length):
    """The border of StokesFlow's bordered system by the numpy expressions that
    kernels.stokes.stokes_border replaced (the rest of the system zero)."""
    n, k = panels.n, len(split)
    unknowns, half = 2 * (n + k), n + k
    system = np.zeros((unknowns + 3, unknowns + 3))
    row_normals = np.concatenate((panels.node_normals[kept], panels.normals[point_panel]))
    system[:unknowns, unknowns] = scale * row_normals.T.reshape(-1)
    system[:half, unknowns + 1] = scale
    system[half:unknowns, unknowns + 2] = scale
    node_weights = panels.node_weights.copy()
    normal_weights = panels.normal_weights.copy()
    extra_weights = 0.5 * panels.lengths[split[:, 1]]
    extra_normal = extra_weights[:, None] * panels.normals[split[:, 1]]
    node_weights[split[:, 0]] -= extra_weights
    normal_weights[split[:, 0]] -= extra_normal
    system[unknowns, :unknowns] = np.concatenate(
        (normal_weights.T.reshape(-1), extra_normal.T.reshape(-1))) / length
    system[unknowns + 1, :n] = node_weights / length
    system[unknowns + 1, 2 * n : 2 * n + k] = extra_weights / length
    system[unknowns + 2, n : 2 * n] = node_weights / length
    system[unknowns + 2, 2 * n + k : 2 * n + 2 * k] = extra_weights / length
    return system


@pytest.mark.parametrize("hinges", [False, True])
def test_border_equals_the_numpy_border(hinges):
    """kernels.stokes.stokes_border sets the border of StokesFlow's system bit for bit as
    the numpy expressions it replaced, over whatever the array held, and leaves V_s's
    block alone."""
    from fluid_node.kernels.stokes import stokes_border
    from fluid_node.models.stokes import collocation_layout

    panels = _polygon("star", 45, seed=7)
    n = panels.n
    split = np.array([[0, n - 1], [20, 20]]) if hinges else np.empty((0, 2), dtype=np.int64)
    if hinges:
        layout = collocation_layout(n, tuple(map(tuple, split.tolist())))
        point_panel, kept = layout.point_panel, layout.kept
    else:
        point_panel, kept = np.empty(0, dtype=np.int64), np.arange(n)
    scale, length = 3.7, panels.perimeter
    expected = _numpy_border(panels, kept, point_panel, split, scale, length)
    unknowns = len(expected) - 3
    system = np.full_like(expected, np.nan)
    stokes_border(system, kept, point_panel, panels.node_normals, panels.normals,
                  panels.lengths, panels.node_weights, panels.normal_weights,
                  split[:, 0].copy(), split[:, 1].copy(), scale, length)
    assert np.isnan(system[:unknowns, :unknowns]).all()
    system[:unknowns, :unknowns] = 0.0
    assert np.array_equal(system, expected)
