"""Closed-form panel integrals and the rigid-mode identities of the operators.

Identities asserted to near machine precision (they hold exactly on a polygon, so the
closed forms must reproduce them up to round-off), at the nodes and at points in the
middle of a thin gap (aspect ratio 100, the gap a fraction of a panel):

- Laplace: int dG/dn_y dy = -1 inside, 0 outside (double layer of a constant);
- Stokes: (1/pi) int r_i r_j (r . n)/r^4 dy = -delta_ij inside, 0 outside (double layer
  of a uniform translation); the same for a rigid rotation w x y: -w x x inside;
- Stokes: int S(x - y) n(y) dy = 0 for EVERY x (the normal is in the null space of the
  single layer): with S_ij(r) symmetric and divergence free, int_{dOmega} S n dy =
  int_Omega div_y S dy = 0, exactly on a polygon with its piecewise constant normals.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from fluid_shapes import ellipse, stadium
from scipy.integrate import quad

from fluid_node.operators import laplace_operators, stokes_operators
from fluid_node.panel_integrals import (
    DOUBLE_FACTORS,
    laplace_integrals,
    panel_moments,
    shape_function_integrals,
    stokes_moments,
    stokes_single_integrals,
)
from fluid_node.panels import Panels

START = np.array([0.3, -0.2])
TANGENT = np.array([np.cos(0.7), np.sin(0.7)])
NORMAL = np.array([TANGENT[1], -TANGENT[0]])
LENGTH = 0.8


def _stokes_integrals(m) -> SimpleNamespace:
    """Stokeslet (without 1/(4 pi mu)) and stresslet (with its factors) integrals of P1
    densities, each a pair (N0, N1), in the panel frame parts of fluid_node.panel_integrals."""
    single, double = stokes_moments(m)
    parts = dict(zip(("log", "tt", "tn", "nn"), stokes_single_integrals(m, single), strict=True))
    ints = {f"single_{kind}": value for kind, value in parts.items()}
    for kind, factor in DOUBLE_FACTORS.items():
        ints[f"double_{kind}"] = tuple(
            factor * c for c in shape_function_integrals(m, *double[kind]))
    return SimpleNamespace(**ints)


def _local_target(a: float, b: float) -> np.ndarray:
    return START + a * TANGENT + b * NORMAL


def _reference(kernel, x: np.ndarray, shape: int) -> float:
    """Adaptive quadrature of kernel(r) * N_shape over the panel, split at the foot point."""

    def integrand(s):
        y = START + s * TANGENT
        weight = (1.0 - s / LENGTH) if shape == 0 else s / LENGTH
        return kernel(x - y) * weight

    # Break points graded geometrically towards the foot point resolve the near-singular
    # peak of width |b| (plain adaptive quadrature misses it for tiny |b|).
    a = float(np.dot(x - START, TANGENT))
    b = abs(float(np.dot(x - START, NORMAL)))
    foot = float(np.clip(a, 0.0, LENGTH))
    offsets = max(b, 1e-12) * np.logspace(0, 12, 25)
    breaks = np.unique(
        np.clip(np.concatenate(([0.0, LENGTH, foot], foot - offsets, foot + offsets)), 0.0, LENGTH)
    )
    return sum(
        quad(integrand, lo, hi, limit=200, epsabs=1e-15, epsrel=1e-13)[0]
        for lo, hi in zip(breaks[:-1], breaks[1:], strict=True)
    )


def _kernels():
    n = NORMAL
    inv_pi = 1.0 / np.pi
    return {
        "laplace_single": lambda r: -np.log(np.hypot(*r)) / (2 * np.pi),
        "laplace_double": lambda r: np.dot(r, n) / np.dot(r, r) / (2 * np.pi),
        "stokes_single_00": lambda r: -np.log(np.hypot(*r)) + r[0] ** 2 / np.dot(r, r),
        "stokes_single_01": lambda r: r[0] * r[1] / np.dot(r, r),
        "stokes_single_11": lambda r: -np.log(np.hypot(*r)) + r[1] ** 2 / np.dot(r, r),
        "stokes_double_00": lambda r: inv_pi * r[0] ** 2 * np.dot(r, n) / np.dot(r, r) ** 2,
        "stokes_double_01": lambda r: inv_pi * r[0] * r[1] * np.dot(r, n) / np.dot(r, r) ** 2,
        "stokes_double_11": lambda r: inv_pi * r[1] ** 2 * np.dot(r, n) / np.dot(r, r) ** 2,
    }


def _closed_forms(x: np.ndarray) -> dict[str, tuple[float, float]]:
    m = panel_moments(
        x[None, :], START[None, :], TANGENT[None, :], NORMAL[None, :], np.array([LENGTH])
    )
    s0, s1, d0, d1 = (float(v[0, 0]) for v in laplace_integrals(m))
    ints = _stokes_integrals(m)
    frames = {
        "tt": np.outer(TANGENT, TANGENT),
        "tn": np.outer(TANGENT, NORMAL) + np.outer(NORMAL, TANGENT),
        "nn": np.outer(NORMAL, NORMAL),
    }
    out = {"laplace_single": (s0, s1), "laplace_double": (d0, d1)}
    for i, j in ((0, 0), (0, 1), (1, 1)):
        for kind in ("single", "double"):
            values = []
            for k in (0, 1):
                v = sum(
                    float(getattr(ints, f"{kind}_{key}")[k][0, 0]) * frames[key][i, j]
                    for key in frames
                )
                if kind == "single" and i == j:
                    v += float(ints.single_log[k][0, 0])
                values.append(v)
            out[f"stokes_{kind}_{i}{j}"] = tuple(values)
    return out


# (a, b) in panel coordinates: far, near the interior (thin gap), near and at the end
# points, on the panel line outside the panel, and on the panel itself (principal value).
TARGETS = [
    (2.0, 1.5),
    (-1.0, -0.3),
    (0.35, 1e-3),
    (0.35, -1e-6),
    (0.0, 1e-4),
    (LENGTH + 1e-5, -2e-5),
    (-0.4, 0.0),
    (LENGTH + 0.3, 0.0),
]


@pytest.mark.filterwarnings("ignore::scipy.integrate.IntegrationWarning")
@pytest.mark.parametrize("a, b", TARGETS)
def test_closed_forms_match_adaptive_quadrature(a, b):
    x = _local_target(a, b)
    closed = _closed_forms(x)
    for name, kernel in _kernels().items():
        for shape in (0, 1):
            expected = _reference(kernel, x, shape)
            assert closed[name][shape] == pytest.approx(expected, abs=1e-11, rel=1e-10), name


@pytest.mark.parametrize("a", [0.0, 0.35, LENGTH])
def test_on_panel_values_are_the_principal_value(a):
    """On its own panel line (b = 0 exactly) the double layers vanish; the log is integrable."""
    m = panel_moments(
        np.array([[a, 0.0]]),
        np.zeros((1, 2)),
        np.array([[1.0, 0.0]]),
        np.array([[0.0, -1.0]]),
        np.array([LENGTH]),
    )
    s0, s1, d0, d1 = (float(v[0, 0]) for v in laplace_integrals(m))
    assert (d0, d1) == (0.0, 0.0)
    ints = _stokes_integrals(m)
    for key in ("tt", "tn", "nn"):
        assert np.all(np.concatenate(getattr(ints, f"double_{key}")) == 0.0)
    u0, u1 = -a, LENGTH - a

    def log_moment(u):  # int log|u| du, the exact antiderivative, 0 log 0 = 0
        return u * np.log(abs(u)) - u if u != 0.0 else 0.0

    exact = -(log_moment(u1) - log_moment(u0)) / (2 * np.pi)
    assert s0 + s1 == pytest.approx(exact, rel=1e-13)


def _polygons():
    thin = stadium(n_side=200, length=1.0, half_gap=0.005, n_end=6)  # aspect 100
    return {
        "ellipse": ellipse(48, 1.0, 0.4),
        "square": np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) * 1.7,
        "thin stadium": thin,
        "L-shape": np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float),
    }


def _probe_points(name: str, polygon: np.ndarray):
    """Interior and exterior points, for the thin stadium in the middle of the gap."""
    if name == "thin stadium":
        inside = np.array([[0.5, 0.0], [0.25, 0.004], [0.731, -0.0049]])
        outside = np.array([[0.5, 0.0051], [0.2, -0.006], [1.2, 0.0]])
    elif name == "L-shape":
        inside = np.array([[0.5, 1.5], [1.5, 0.5], [0.999, 0.999]])
        outside = np.array([[1.5, 1.5], [1.001, 1.001], [-0.1, 1.0]])
    else:
        centre = polygon.mean(axis=0)
        inside = centre + 0.05 * np.array([[1.0, 0.3], [-0.2, 0.5], [0.0, 0.0]])
        outside = centre + np.array([[5.0, 0.1], [-3.0, 2.0], [0.2, 9.0]])
    return inside, outside


def _potentials(panels: Panels, points: np.ndarray):
    m = panel_moments(points, panels.nodes, panels.tangents, panels.normals, panels.lengths)
    return laplace_integrals(m), _stokes_integrals(m)


@pytest.mark.parametrize("name", list(_polygons()))
def test_double_layer_of_constant_and_translation(name):
    polygon = _polygons()[name]
    panels = Panels.from_polygon(polygon)
    inside, outside = _probe_points(name, polygon)
    for points, expected in ((inside, -1.0), (outside, 0.0)):
        (_, _, d0, d1), ints = _potentials(panels, points)
        assert np.sum(d0 + d1, axis=1) == pytest.approx(expected, abs=1e-12)
        t, n = panels.tangents, panels.normals
        for i in range(2):
            for j in range(2):
                frame = {
                    "tt": t[:, i] * t[:, j],
                    "tn": t[:, i] * n[:, j] + n[:, i] * t[:, j],
                    "nn": n[:, i] * n[:, j],
                }
                total = sum(
                    np.sum(
                        (getattr(ints, f"double_{k}")[0] + getattr(ints, f"double_{k}")[1]) * f,
                        axis=1,
                    )
                    for k, f in frame.items()
                )
                assert total == pytest.approx(expected * (i == j), abs=1e-12)
    # At the nodes: the free terms make c + K annihilate constants and translations.
    _, _, double, _ = laplace_operators(panels)
    assert np.abs(double.sum(axis=1)).max() < 1e-13
    _, stokes_double = stokes_operators(panels, 1.0)
    translation = np.repeat([0.3, -1.1], panels.n)  # component-major
    assert np.abs(stokes_double @ translation).max() < 1e-13


@pytest.mark.parametrize("name", list(_polygons()))
def test_double_layer_of_rigid_rotation(name):
    """(c + K_s) u = 0 for u = w x y at the nodes; -(w x x) at interior points."""
    polygon = _polygons()[name]
    panels = Panels.from_polygon(polygon)
    rotation = np.column_stack((-polygon[:, 1], polygon[:, 0]))
    _, stokes_double = stokes_operators(panels, 1.0)
    scale = np.abs(rotation).max()
    assert np.abs(stokes_double @ rotation.T.reshape(-1)).max() < 1e-12 * scale


@pytest.mark.parametrize("name", list(_polygons()))
def test_normal_is_in_the_null_space_of_the_stokes_single_layer(name):
    polygon = _polygons()[name]
    panels = Panels.from_polygon(polygon)
    inside, outside = _probe_points(name, polygon)
    points = np.concatenate((inside, outside, polygon))
    index = np.concatenate((np.full(len(inside) + len(outside), -1), np.arange(panels.n)))
    for pts, idx in ((points[index < 0], None), (polygon, np.arange(panels.n))):
        m = panel_moments(
            pts, panels.nodes, panels.tangents, panels.normals, panels.lengths, target_index=idx
        )
        ints = _stokes_integrals(m)
        t, n = panels.tangents, panels.normals
        for i in range(2):
            # sum over j of int S_ij n_j: frames contracted with n_j
            tn_j = {
                "tt": t[:, i] * np.sum(t * n, axis=1),
                "nn": n[:, i],
                "tn": t[:, i],
            }  # (t_i n_j + n_i t_j) n_j = t_i
            log_part = (ints.single_log[0] + ints.single_log[1]) * n[:, i]
            total = np.sum(log_part, axis=1) + sum(
                np.sum(
                    (getattr(ints, f"single_{k}")[0] + getattr(ints, f"single_{k}")[1]) * f, axis=1
                )
                for k, f in tn_j.items()
            )
            assert np.abs(total).max() < 1e-12 * panels.perimeter


def test_stokes_panel_points_reproduce_translation_and_split_columns_sum_to_nodal():
    """Rows collocated inside panels: (c + K_s) of a uniform translation vanishes (the
    free term acts on the interpolated velocity); a split node's two columns add up to
    its nodal column, at the nodes and at the points."""
    panels = Panels.from_polygon(np.array([[0.0, 0.0], [2.0, 0.0], [1.5, 1.0], [0.2, 0.8]]))
    n = panels.n
    split = ((0, n - 1), (2, 2))
    panel, fraction = np.array([0, 3, 1, 2]), np.array([0.5, 0.5, 0.25, 0.75])
    single, double = stokes_operators(panels, 1.0, (), panel, fraction, split)
    for e in (np.array([1.0, -2.0]), np.array([0.3, 0.7])):
        translation = np.tile(e, (n, 1)).T.reshape(-1)
        assert np.abs(double @ translation).max() < 1e-13
    plain_single, _ = stokes_operators(panels, 1.0, (), panel, fraction)
    nodal_single, _ = stokes_operators(panels, 1.0)
    split_single, _ = stokes_operators(panels, 1.0, split=split)
    for merged, parts in ((nodal_single, split_single), (plain_single, single)):
        combined = parts[:, : 2 * n].copy()
        combined[:, [0, 2]] += parts[:, 2 * n : 2 * n + 2]
        combined[:, [n, n + 2]] += parts[:, 2 * n + 2 :]
        assert np.allclose(combined, merged, rtol=0, atol=1e-14)
