"""Coupling schemes for the implicit structure-fluid iteration of one time step.

The serial (Gauss-Seidel) coupling (docs/design.md#coupling) is a fixed-point problem on the
interface traction. With the structure S (traction -> interface X, U) and the fluid F
(interface -> traction), the fluid-side map is

    x_out = H(x_in) = F(S(x_in)),     x = the traction (n_nodes, 2) flattened,

and a step is converged when the residual r = x_out - x_in is small. This module holds
the small, swappable parts of that iteration, each chosen by name in the scene's
``[coupling]`` section (the preCICE / CoCoNuT shape):

- a *coupling scheme* (``make_scheme``, ``COUPLING_SCHEMES``): the iteration of one step
  itself, from the step's checkpoint to its committed outputs or a failure reason
  (``SerialScheme``: structure, then fluid, Gauss-Seidel; ``ParallelScheme``: both at
  once, Jacobi, accelerated on the joint vector); the time loop only calls
  ``scheme.solve_step`` and gets a ``StepResult``;
- an *acceleration* (``make_acceleration``): the rule that turns (x_in, x_out) into the
  next x_in: constant under-relaxation, Aitken's dynamic relaxation, or IQN-ILS
  (interface quasi-Newton with an inverse Jacobian from least squares, Degroote et al.
  2009) with columns reused from previous time steps and QR filtering;
- a *convergence criterion* (``RelativeTractionResidual``);
- a *predictor* (``make_predictor``): the first traction guess of a new step, kept by
  the time loop (it learns from the committed steps) and handed to the scheme.

Every acceleration has the same life cycle, driven by the scheme (``SerialScheme``)::

    accel.begin_step(dt)
    x_in = traction_guess          # predictor.predict(dt), by the time loop
    while True:
        x_out = fluid(structure(x_in))
        if converged: break
        x_in = accel.update(x_in, x_out)
    accel.end_step(converged, x_in, x_out)

Everything is deterministic (no randomness, fixed operation order; the parallel scheme's
second thread only carries the fluid's call, whose inputs are fixed before it starts), so
the same inputs give bit-identical iterates whether the components run in process or over
the bus (with the coordinator's BLAS on one thread, as for every process of a run).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import lapack

from .scene import SCHEMA

__all__ = [
    "ACCELERATIONS",
    "COUPLING_SCHEMES",
    "PREDICTORS",
    "Acceleration",
    "AitkenRelaxation",
    "CoupledComponents",
    "CouplingScheme",
    "ConstantPredictor",
    "ConstantRelaxation",
    "InterfaceQuasiNewtonILS",
    "LinearPredictor",
    "ParallelScheme",
    "QuadraticPredictor",
    "RelativeTractionResidual",
    "SerialScheme",
    "StepResult",
    "checked_scene_key",
    "make_acceleration",
    "make_predictor",
    "make_scheme",
    "qr_filtered",
    "status_outcome",
]


class Acceleration:
    """Base of the acceleration schemes: the life cycle shared by all of them.

    ``update`` returns the next input guess from the last input ``x_in`` and the output
    ``x_out = H(x_in)`` of the coupled solvers; the arrays are 1-D float64 and are never
    modified in place.
    """

    name = ""

    def begin_step(self, dt: float | None = None) -> None:
        """Start the iteration of a new time step (or of a retried one) of size ``dt``.

        ``dt`` None: the step size is unknown (a scheme then assumes it unchanged).
        """

    def update(self, x_in: np.ndarray, x_out: np.ndarray) -> np.ndarray:
        """The next input guess; subclasses implement it."""
        raise NotImplementedError

    def end_step(
        self,
        converged: bool,
        x_in: np.ndarray | None = None,
        x_out: np.ndarray | None = None,
    ) -> None:
        """Finish the step: ``converged`` False means the step is rolled back.

        On convergence the time loop passes the final pair (x_in, x_out), for which no
        ``update`` was asked: a scheme that learns across steps (IQN-ILS) keeps it.
        """

    def restart(self) -> bool:
        """Start the step's iteration afresh, forgetting what was learnt (a stagnating
        iteration); False when there is nothing to forget."""
        return False

    def state(self) -> dict[str, Any]:
        """What the scheme carries from one step to the next (between steps), as plain
        values and arrays: a checkpoint of the run restores it with ``restore``."""
        return {}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Continue from ``state()`` of a scheme built from the same keys."""


class ConstantRelaxation(Acceleration):
    """Constant under-relaxation x_next = x_in + omega (x_out - x_in).

    On a linear map H(x) = A x + b the error contracts by the spectral radius of
    (1 - omega) I + omega A per iteration.

    Parameters
    ----------
    relaxation : float
        omega, in (0, 1] in scenes (a plain fixed-point iteration for 1).
    """

    name = "constant"

    def __init__(self, relaxation: float) -> None:
        self.relaxation = float(relaxation)

    def update(self, x_in: np.ndarray, x_out: np.ndarray) -> np.ndarray:
        return x_in + self.relaxation * (x_out - x_in)


class AitkenRelaxation(Acceleration):
    """Aitken's dynamic relaxation (Irons-Tuck form, as in preCICE and Kuettler-Wall).

    With r_k = x_out,k - x_in,k,

        omega_k = -omega_{k-1} r_{k-1} . (r_k - r_{k-1}) / |r_k - r_{k-1}|^2,

    x_next = x_in + omega_k r_k. The first iteration of every step uses omega_0 =
    ``relaxation``. omega is kept inside [OMEGA_MIN, OMEGA_MAX] in magnitude (its sign is
    kept: a negative omega is the right answer for a map with an eigenvalue above one),
    so a nearly repeated residual cannot produce a huge or vanishing factor; when
    r_k = r_{k-1} exactly the previous omega is kept.

    Parameters
    ----------
    relaxation : float
        The initial factor of each step.
    """

    name = "aitken"
    OMEGA_MIN = 1e-3
    OMEGA_MAX = 2.0

    def __init__(self, relaxation: float) -> None:
        self.relaxation = float(relaxation)
        self.omega = self.relaxation
        self._previous_residual: np.ndarray | None = None

    def begin_step(self, dt: float | None = None) -> None:
        self.omega = self.relaxation
        self._previous_residual = None

    def update(self, x_in: np.ndarray, x_out: np.ndarray) -> np.ndarray:
        residual = x_out - x_in
        if self._previous_residual is not None:
            change = residual - self._previous_residual
            change_norm2 = float(change @ change)
            if change_norm2 > 0.0:
                omega = -self.omega * float(self._previous_residual @ change) / change_norm2
                magnitude = min(max(abs(omega), self.OMEGA_MIN), self.OMEGA_MAX)
                self.omega = magnitude if omega >= 0.0 else -magnitude
        self._previous_residual = residual
        return x_in + self.omega * residual


class InterfaceQuasiNewtonILS(Acceleration):
    """IQN-ILS: quasi-Newton on the residual with a least-squares inverse Jacobian.

    Within a step, the differences between consecutive iterations give the columns

        V = [dr_k, dr_{k-1}, ...],   dr_i = r_{i+1} - r_i,   r = x_out - x_in
        W = [dx_k, dx_{k-1}, ...],   dx_i = x_out,i+1 - x_out,i

    (newest first), followed by the columns of the previous ``reuse`` converged steps
    (newest step first). The next guess is

        x_next = x_out + W c,   c = argmin |V c + r|,

    i.e. the residual change V c that cancels r is assumed to come with the output
    change W c. On an affine map H this is exact as soon as V spans the residual
    directions: a problem of dimension m converges after at most m + 1 updates (m + 2
    evaluations of H), and a later step of the same linear map with reused columns after
    one update.

    Columns are filtered by a QR decomposition (Gram-Schmidt, newest column first,
    reorthogonalised once): a column whose part orthogonal to the newer kept columns is
    below ``filter`` times its own norm is dropped (the QR2 filter of Haelterman et al.
    2016), so duplicated or nearly dependent columns never make the least-squares problem
    singular. A zero difference column (a repeated residual) is never stored, and a zero
    residual is returned unchanged (there is nothing to correct).

    Reused columns are kept only while dt stays the same: the map H of a step depends on
    dt (the structure's inertia and the fluid's velocities scale with it), so columns of
    steps of another dt describe a different map and mislead the least squares (the
    paper's case run to t = 2.36: the clipped last step, dt = 0.16 after steps of 0.44,
    needed 8 iterations with them and 6 without; the steps before it needed 4).
    ``begin_step(dt)`` with a dt other than that of the stored columns clears them; the
    columns of the step's own iterations are always kept.

    Without any column (the first iteration of a run, or of every step when
    ``reuse = 0``, or after a rejected step or a change of dt) the update is constant
    relaxation.

    Parameters
    ----------
    relaxation : float
        omega of the first update without columns.
    reuse : int
        Number of previous converged time steps whose columns are kept (0: none).
    filter : float
        Relative QR filter threshold in [0, 1).
    """

    name = "iqn-ils"

    def __init__(self, relaxation: float, reuse: int, filter: float) -> None:
        self.relaxation = float(relaxation)
        self.reuse = int(reuse)
        self.filter = float(filter)
        # columns of previous converged steps, newest step first: list of (V, W) with
        # shape (n, k) each
        self._history: list[tuple[np.ndarray, np.ndarray]] = []
        self._step_residuals: list[np.ndarray] = []
        self._step_outputs: list[np.ndarray] = []
        self.columns_used = 0
        self._history_dt: float | None = None  # the dt of the steps in _history
        self._step_dt: float | None = None

    def begin_step(self, dt: float | None = None) -> None:
        self._step_residuals = []
        self._step_outputs = []
        self._step_dt = self._history_dt if dt is None else float(dt)
        if self._step_dt != self._history_dt:
            self._history = []  # columns of another dt: another map

    def end_step(
        self,
        converged: bool,
        x_in: np.ndarray | None = None,
        x_out: np.ndarray | None = None,
    ) -> None:
        # A rejected step is retried with a different dt: its columns and those of the
        # steps before it describe a different map, and keeping them risks repeating the
        # failure, so the memory starts afresh.
        if not converged:
            self._history = []
        elif self.reuse > 0:
            if x_in is not None and x_out is not None and np.any(x_out - x_in):
                # the converged iterate gives the step's newest column (as in preCICE)
                self._step_residuals.append(x_out - x_in)
                self._step_outputs.append(np.array(x_out, dtype=float))
            columns = self._step_columns()
            if columns[0].shape[1] > 0:
                self._history = [columns, *self._history][: self.reuse]
            self._history_dt = self._step_dt
        self._step_residuals = []
        self._step_outputs = []

    def restart(self) -> bool:
        """Drop every column, the reused ones and this step's: the next update is a
        relaxation step, and the least squares are rebuilt from the iterates after it."""
        if not self._history and len(self._step_residuals) < 2:
            return False
        self._history = []
        self._step_residuals = []
        self._step_outputs = []
        return True

    def state(self) -> dict[str, Any]:
        """The reused columns of previous steps (newest first) and their dt."""
        return {"history": [[v, w] for v, w in self._history],
                "history_dt": self._history_dt}

    def restore(self, state: Mapping[str, Any]) -> None:
        self._history = [(np.array(v, dtype=float), np.array(w, dtype=float))
                         for v, w in state["history"]]
        self._history_dt = None if state["history_dt"] is None else float(state["history_dt"])

    def _step_columns(self) -> tuple[np.ndarray, np.ndarray]:
        """This step's difference columns (newest first), zero differences skipped."""
        residuals = self._step_residuals[::-1]
        outputs = self._step_outputs[::-1]
        v_columns, w_columns = [], []
        for newer_r, older_r, newer_x, older_x in zip(
            residuals[:-1], residuals[1:], outputs[:-1], outputs[1:], strict=True
        ):
            dr = newer_r - older_r
            if np.any(dr):
                v_columns.append(dr)
                w_columns.append(newer_x - older_x)
        size = residuals[0].size if residuals else 0
        if not v_columns:
            return np.empty((size, 0)), np.empty((size, 0))
        return np.stack(v_columns, axis=1), np.stack(w_columns, axis=1)

    def _columns(self) -> tuple[np.ndarray, np.ndarray]:
        step_v, step_w = self._step_columns()
        v_blocks = [step_v] + [v for v, _ in self._history]
        w_blocks = [step_w] + [w for _, w in self._history]
        return np.concatenate(v_blocks, axis=1), np.concatenate(w_blocks, axis=1)

    def update(self, x_in: np.ndarray, x_out: np.ndarray) -> np.ndarray:
        residual = x_out - x_in
        if not np.any(residual):
            self.columns_used = 0
            return x_out.copy()
        self._step_residuals.append(residual)
        self._step_outputs.append(x_out.copy())
        v, w = self._columns()
        if v.shape[1] and v.shape[0] != residual.size:
            raise ValueError(
                f"IQN-ILS: interface size changed from {v.shape[0]} to {residual.size}; "
                "reuse needs a fixed interface"
            )
        q, r, kept = qr_filtered(v, self.filter)
        self.columns_used = len(kept)
        if not kept:
            return x_in + self.relaxation * residual
        coefficients, _ = lapack.dtrtrs(r, -(q.T @ residual))  # r c = -q^T r
        return x_out + w[:, kept] @ coefficients


def checked_scene_key(section: str, key: str, values: Mapping[str, Any]) -> Any:
    """``values[key]`` (else the scene schema's default), checked against the schema.

    For the classes and factories here (and the time loop), which can be used with a
    plain dict that no scene validation has seen: the range and its description come
    from ``coordinator.scene.SCHEMA``, so they are written down once.

    Raises
    ------
    ValueError
        ``"<section>.<key> = <value> is out of range: accepted <range>"``.
    """
    spec = SCHEMA[section][key]
    value = values.get(key, spec.default)
    ok = True
    if spec.kind is int:
        ok = not isinstance(value, bool) and int(value) == value
    elif spec.kind is float:
        ok = not isinstance(value, bool) and isinstance(value, int | float)
    if ok and spec.check is not None:
        ok = bool(spec.check(value))
    if not ok:
        raise ValueError(f"{section}.{key} = {value!r} is out of range: accepted {spec.accepted}")
    return spec.kind(value) if spec.kind in (int, float) else value


def qr_filtered(columns: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Thin QR of ``columns`` dropping nearly dependent ones, left to right.

    A column c is kept when its part orthogonal to the columns already kept is at least
    ``threshold`` |c| (and |c| > 0). That part's norm is |R_jj| of the QR decomposition of
    the kept columns and c, so one Householder QR (LAPACK, orthogonal to round-off) of
    the candidates decides all of them; when a column fails, the first failing one is
    dropped and the rest decomposed again (rare: most updates keep every column).

    Returns
    -------
    q : (n, k) orthonormal columns
    r : (k, k) upper triangular with a positive diagonal, columns[:, kept] = q @ r
    kept : list of int, the indices of the kept columns in their original order
    """
    rows = columns.shape[0]
    norms = np.linalg.norm(columns, axis=0)
    candidates = [index for index in range(columns.shape[1]) if norms[index] > 0.0]
    while candidates:
        # n independent columns span the space: any later one has no orthogonal part
        kept = candidates[:rows]
        # LAPACK's QR called directly (geqrf, then orgqr for the thin Q): numpy's and
        # scipy's wrappers cost more than the decomposition of these few columns
        factors, tau, _, _ = lapack.dgeqrf(columns[:, kept])
        diagonal = np.diagonal(factors).copy()
        orthogonal = np.abs(diagonal)
        failing = np.flatnonzero((orthogonal < threshold * norms[kept]) | (orthogonal == 0.0))
        if not failing.size:
            signs = np.where(diagonal < 0.0, -1.0, 1.0)
            r = np.triu(factors[: len(kept)])
            q, _, _ = lapack.dorgqr(factors, tau, overwrite_a=True)
            return q * signs, r * signs[:, None], kept
        del candidates[int(failing[0])]
    return np.empty((rows, 0)), np.empty((0, 0)), []


class RelativeTractionResidual:
    """Convergence of the coupling iteration on the relative traction residual.

        converged  <=>  |x_out - x_in| <= tolerance * max(|x_out|, sqrt(m) * scale)

    with the Euclidean norm over the m entries of the flattened traction, and the
    traction scale

        scale = max(|pressure|, ABSOLUTE_FLOOR).

    Why the floor: the fluid's traction has its mean normal part removed
    (docs/design.md#coupling); the structure carries the uniform pressure level lambda
    itself, so the load it sees is (lambda n + T). When the traction is tiny (the fluid at
    rest, zero flux, a settled structure) a tolerance relative to |T| alone would ask for
    digits below round-off and never converge. Measuring it against the pressure level as
    well asks the traction to be correct to ``tolerance`` of the load the wall actually
    carries.
    ABSOLUTE_FLOOR (1e-12, in the scenes' dimensionless traction units) handles a problem
    with zero pressure and zero traction: there both sides are zero and the test (with
    <=) passes at the first iteration.

    Parameters
    ----------
    tolerance : float
        The scene's ``coupling.tolerance``.
    """

    ABSOLUTE_FLOOR = 1e-12

    def __init__(self, tolerance: float) -> None:
        self.tolerance = checked_scene_key("coupling", "tolerance", {"tolerance": tolerance})

    def relative_residual(
        self, x_in: np.ndarray, x_out: np.ndarray, pressure: float = 0.0
    ) -> float:
        """|x_out - x_in| / max(|x_out|, sqrt(m) * scale)."""
        scale = np.sqrt(x_out.size) * max(abs(float(pressure)), self.ABSOLUTE_FLOOR)
        reference = max(float(np.linalg.norm(x_out)), scale)
        return float(np.linalg.norm(x_out - x_in)) / reference

    def converged(self, relative_residual: float) -> bool:
        """True when the relative residual is at most the tolerance."""
        return relative_residual <= self.tolerance


class ConstantPredictor:
    """First guess of a step: the last committed traction, T_{n+1}^0 = T_n."""

    name = "constant"

    def __init__(self, initial: np.ndarray) -> None:
        self._last = np.array(initial, dtype=float)

    def predict(self, dt: float) -> np.ndarray:
        return self._last.copy()

    def commit(self, traction: np.ndarray, dt: float) -> None:
        """Record the traction of an accepted step of size ``dt``."""
        self._last = np.array(traction, dtype=float)

    def state(self) -> dict[str, Any]:
        """The committed traction it predicts from (a run's checkpoint)."""
        return {"last": self._last}

    def restore(self, state: Mapping[str, Any]) -> None:
        self._last = np.array(state["last"], dtype=float)


class LinearPredictor:
    """First guess by linear extrapolation in time through the last two committed steps.

        T_{n+1}^0 = T_n + (dt_{n+1} / dt_n) (T_n - T_{n-1}),

    with the step sizes taken into account (after a halving or a doubling). Before two
    tractions are committed it is the constant predictor. Its error is O(dt^2) on a
    smooth traction history against O(dt) for the constant one, which is what the first
    coupling iteration of each step pays for.
    """

    name = "linear"

    def __init__(self, initial: np.ndarray) -> None:
        self._last = np.array(initial, dtype=float)
        self._previous: np.ndarray | None = None
        self._last_dt = 0.0

    def predict(self, dt: float) -> np.ndarray:
        if self._previous is None:
            return self._last.copy()
        return self._last + (dt / self._last_dt) * (self._last - self._previous)

    def commit(self, traction: np.ndarray, dt: float) -> None:
        """Record the traction of an accepted step of size ``dt``."""
        self._previous = self._last
        self._last = np.array(traction, dtype=float)
        self._last_dt = float(dt)

    def state(self) -> dict[str, Any]:
        """The last two committed tractions and the last step size (a run's checkpoint)."""
        return {"last": self._last, "previous": self._previous, "last_dt": self._last_dt}

    def restore(self, state: Mapping[str, Any]) -> None:
        self._last = np.array(state["last"], dtype=float)
        previous = state["previous"]
        self._previous = None if previous is None else np.array(previous, dtype=float)
        self._last_dt = float(state["last_dt"])


class QuadraticPredictor(LinearPredictor):
    """First guess by quadratic extrapolation in time through the last three committed steps.

    With the committed tractions T_{n-2}, T_{n-1}, T_n at the times -(h_1 + h_0), -h_0
    and 0 (h_0 the last step, h_1 the one before) the guess at dt is the value of their
    interpolating parabola (Lagrange form):

        T_{n+1}^0 = l_0 T_{n-2} + l_1 T_{n-1} + l_2 T_n,
        l_0 = dt (dt + h_0) / (h_1 (h_1 + h_0)),
        l_1 = -dt (dt + h_0 + h_1) / (h_0 h_1),
        l_2 = (dt + h_0) (dt + h_0 + h_1) / (h_0 (h_0 + h_1)),

    (l_0 + l_1 + l_2 = 1; with equal steps 3 T_n - 3 T_{n-1} + T_{n-2}). Before three
    tractions are committed it is the linear predictor. Its error is O(dt^3) on a smooth
    traction history: on the paper's case the first coupling iteration of 50 of the 1137
    steps converges, on w = 20 (dt = 0.065) of 658 in 2308 (to t = 150), against none
    with the linear guess (docs/design.md#performance).
    """

    name = "quadratic"

    def __init__(self, initial: np.ndarray) -> None:
        super().__init__(initial)
        self._older: np.ndarray | None = None
        self._previous_dt = 0.0

    def predict(self, dt: float) -> np.ndarray:
        if self._older is None:
            return super().predict(dt)
        h0, h1 = self._last_dt, self._previous_dt
        l0 = dt * (dt + h0) / (h1 * (h1 + h0))
        l1 = -dt * (dt + h0 + h1) / (h0 * h1)
        l2 = (dt + h0) * (dt + h0 + h1) / (h0 * (h0 + h1))
        return l0 * self._older + l1 * self._previous + l2 * self._last

    def commit(self, traction: np.ndarray, dt: float) -> None:
        """Record the traction of an accepted step of size ``dt``."""
        self._older = self._previous
        self._previous_dt = self._last_dt
        super().commit(traction, dt)

    def state(self) -> dict[str, Any]:
        """The last three committed tractions and the last two step sizes."""
        return {**super().state(), "older": self._older, "previous_dt": self._previous_dt}

    def restore(self, state: Mapping[str, Any]) -> None:
        super().restore(state)
        older = state.get("older")  # absent in the state of a linear predictor
        self._older = None if older is None else np.array(older, dtype=float)
        self._previous_dt = float(state.get("previous_dt", 0.0))


ACCELERATIONS: dict[str, Callable[[Mapping[str, Any]], Acceleration]] = {
    "constant": lambda cfg: ConstantRelaxation(cfg["relaxation"]),
    "aitken": lambda cfg: AitkenRelaxation(cfg["relaxation"]),
    "iqn-ils": lambda cfg: InterfaceQuasiNewtonILS(cfg["relaxation"], cfg["reuse"], cfg["filter"]),
}
"""Acceleration schemes by the name used in ``coupling.acceleration``."""

PREDICTORS: dict[str, type] = {"constant": ConstantPredictor, "linear": LinearPredictor,
                               "quadratic": QuadraticPredictor}
"""Predictors by the name used in ``coupling.predictor``."""

DEFAULT_PREDICTOR = SCHEMA["coupling"]["predictor"].default


def make_acceleration(coupling: Mapping[str, Any]) -> Acceleration:
    """Build the acceleration named by ``coupling["acceleration"]``.

    Parameters
    ----------
    coupling : mapping
        The scene's ``[coupling]`` section: acceleration, relaxation and, for IQN-ILS,
        reuse and filter (a missing key takes the scene schema's default).

    Raises
    ------
    ValueError
        An unknown name or a parameter out of range, naming the key.
    """
    name = coupling["acceleration"]
    if name not in ACCELERATIONS:
        raise ValueError(
            f"coupling.acceleration = {name!r} is unknown: accepted one of "
            + ", ".join(repr(n) for n in ACCELERATIONS)
        )
    keys = ("relaxation", "reuse", "filter") if name == "iqn-ils" else ("relaxation",)
    return ACCELERATIONS[name]({key: checked_scene_key("coupling", key, coupling) for key in keys})


def make_predictor(
    coupling: Mapping[str, Any], initial: np.ndarray
) -> ConstantPredictor | LinearPredictor:
    """Build the predictor named by ``coupling["predictor"]`` (the scene's default:
    ``DEFAULT_PREDICTOR``).

    Parameters
    ----------
    coupling : mapping
        The scene's ``[coupling]`` section.
    initial : ndarray
        The traction at the initial time (flattened).
    """
    name = coupling.get("predictor", DEFAULT_PREDICTOR)
    if name not in PREDICTORS:
        raise ValueError(
            f"coupling.predictor = {name!r} is unknown: accepted one of "
            + ", ".join(repr(n) for n in PREDICTORS)
        )
    return PREDICTORS[name](initial)


# ----------------------------------------------------------------------- coupling schemes


@dataclass
class StepResult:
    """What one attempt at a time step gives the time loop.

    ``outcome`` "ok": the step is done and its outputs are committed as they stand:
    ``structure_out`` the structure's do_step answer (its state is the components'
    current one), ``traction`` (n, 2) the load that state is in equilibrium with,
    ``fluid_diagnostics`` the fluid's, the iteration counts and the final ``residual``.
    "reject": the components are rolled back to the step's checkpoint, to be retried
    with a shorter step; "fatal": the run ends (nothing rolled back). ``reason`` says why.
    ``adaptations``: what the scheme changed to converge (e.g. a restarted acceleration).
    """

    outcome: str  # "ok", "reject" (retry smaller) or "fatal" (end the run)
    reason: str = ""
    structure_out: dict | None = None
    traction: np.ndarray | None = None
    fluid_diagnostics: dict | None = None
    coupling_iterations: int = 0
    newton_iterations: int = 0
    residual: float = 0.0
    adaptations: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class CoupledComponents:
    """The two instantiated components a coupling scheme drives (FMU-style life cycle,
    docs/design.md#components), and what the scheme needs to know about them.

    ``fluid_rolls_back``: the fluid has a state to checkpoint and restore (not stateless);
    ``traction_shape``: (n_nodes, 2), the interface traction's shape.
    """

    structure: Any
    fluid: Any
    fluid_rolls_back: bool
    traction_shape: tuple[int, int]


def status_outcome(status: str) -> str:
    """The step's outcome for a component status other than ok (FMI 3.0 semantics):
    ``discard`` rejects the step, to be retried shorter; anything else ends the run."""
    return "reject" if status == "discard" else "fatal"


def _checked_traction(traction: Any, shape: tuple[int, int]) -> tuple[np.ndarray, str]:
    """The fluid's traction flattened, and what is wrong with it ("" when nothing).

    A plugin may return anything: a traction that is not a finite float array of the
    interface's shape (n, 2) is treated as a discard of the step.
    """
    try:
        array = np.asarray(traction, dtype=float)
    except (TypeError, ValueError) as error:
        return np.empty(0), f"the fluid's traction is not a float array ({error})"
    if array.shape != shape:
        return array, (f"the fluid's traction has shape {array.shape}, the interface needs {shape}")
    if not np.all(np.isfinite(array)):
        return array, "the fluid returned a non-finite traction"
    return array.ravel(), ""


class CouplingScheme:
    """Base of the coupling schemes: how the structure and the fluid are solved together
    within one time step t -> t + dt.

    A scheme is built from the scene's ``[coupling]`` section (its own keys: tolerance,
    iteration limit, acceleration, ...) and keeps what it learns across steps (e.g. the
    IQN-ILS columns). ``solve_step`` receives the components, the step, the structure's
    target volume, the fluid's flux and the first traction guess (the predictor's); it
    checkpoints the components itself, iterates, and returns a ``StepResult``: the
    committed outputs, or a failure with the components rolled back to the checkpoint
    ("reject") or left as they are ("fatal").
    """

    name = ""

    def solve_step(
        self,
        components: CoupledComponents,
        t: float,
        dt: float,
        target_volume: float,
        flux: float,
        traction_guess: np.ndarray,
    ) -> StepResult:
        """One step's coupled solution; subclasses implement it."""
        raise NotImplementedError

    def state(self) -> dict[str, Any]:
        """What the scheme carries across steps (a run's checkpoint restores it)."""
        return {}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Continue from ``state()`` of a scheme built from the same keys."""


class _Attempt:
    """One attempt at a step: the components' checkpoint, and the ways it ends (shared by
    the schemes)."""

    def __init__(self, components: CoupledComponents, acceleration: Acceleration) -> None:
        self.structure, self.fluid = components.structure, components.fluid
        self.rolls_back = components.fluid_rolls_back
        self.acceleration = acceleration
        self.token = self.structure.get_state()
        self.fluid_token = self.fluid.get_state() if self.rolls_back else None

    def back_to_checkpoint(self) -> None:
        """Restore both components to the step's start (before a further iteration)."""
        self.structure.set_state(self.token)
        if self.rolls_back:
            self.fluid.set_state(self.fluid_token)

    def rollback(self, outcome: str, reason: str) -> StepResult:
        """End a failed attempt: roll back for a retry ("reject"), not when "fatal".

        After a fatal outcome (a component reported "error") the run ends and nothing
        is retried, so no set_state is sent: a component that cannot go on is not
        asked to restore a state, and over the wire that deferred command would
        travel with terminate and, failing, keep terminate from being executed.
        """
        if outcome != "fatal":
            self.back_to_checkpoint()
        self.acceleration.end_step(False)
        return StepResult(outcome, reason)

    def failed(self, name: str, out: dict, iteration: int) -> StepResult:
        """Roll back after component ``name`` answered a status other than ok."""
        status = out["status"]
        return self.rollback(
            status_outcome(status),
            f"{name} {status} in coupling iteration {iteration}: {out.get('message', '')}",
        )

    @staticmethod
    def committed(out: dict, traction: np.ndarray, fluid_out: dict, iteration: int,
                  newton_iterations: int, residual: float, adaptations: list[str]) -> StepResult:
        """The converged attempt: the step committed as it stands, the structure's answer
        ``out`` to ``traction`` with the fluid's diagnostics and the counts."""
        return StepResult(
            "ok",
            structure_out=out,
            traction=traction,
            fluid_diagnostics=fluid_out.get("diagnostics", {}),
            coupling_iterations=iteration,
            newton_iterations=newton_iterations,
            residual=residual,
            adaptations=adaptations,
        )

    def not_converged(self, max_iterations: int, residual: float, tolerance: float,
                      adaptations: list[str]) -> StepResult:
        restarts = sum(action.startswith(f"{self.acceleration.name} restarted")
                       for action in adaptations)
        return self.rollback(
            "reject",
            f"coupling not converged in {max_iterations} iterations "
            f"(relative residual {residual:.3e}, tolerance {tolerance:g}"
            + (f"; {restarts} restart(s) of {self.acceleration.name}" if restarts else "") + ")",
        )


def _interface(out: dict, flux: float) -> dict:
    """The fluid's inputs from the structure's do_step answer ``out``."""
    interface = {"X": out["X"], "U": out["U"], "flux": flux}
    if "panel_flux" in out:  # the membrane's flux between the interface points
        interface["panel_flux"] = out["panel_flux"]
    return interface


class SerialScheme(CouplingScheme):
    """Serial (Gauss-Seidel) implicit coupling: structure, then fluid, until converged.

    Iteration k = 1, 2, ... of a step: the structure solves the step from its checkpoint
    with the traction T_k and the target volume; the fluid returns the traction T_fluid
    on that interface (with the flux); converged when the criterion
    (``RelativeTractionResidual``) accepts |T_fluid - T_k|; else the acceleration forms
    T_{k+1} and the structure (and a stateful fluid) rolls back to its checkpoint. On
    convergence the step is committed as it stands: the structure's state is the one it
    computed with T_k, and T_k is the recorded traction (no extra structure solve). A
    component's discard, a fluid traction that is not a finite (n, 2) array, or
    ``max_iterations`` without convergence reject the step; a component's error ends
    the run.

    Parameters
    ----------
    coupling : mapping
        The scene's ``[coupling]`` section: tolerance, max_iterations and the
        acceleration's keys (``make_acceleration``).
    """

    name = "serial"

    def __init__(self, coupling: Mapping[str, Any]) -> None:
        self.criterion = RelativeTractionResidual(coupling["tolerance"])
        self.max_iterations = checked_scene_key("coupling", "max_iterations", coupling)
        self.acceleration = make_acceleration(coupling)

    def state(self) -> dict[str, Any]:
        return {"acceleration": self.acceleration.state()}

    def restore(self, state: Mapping[str, Any]) -> None:
        self.acceleration.restore(state["acceleration"])

    def solve_step(
        self,
        components: CoupledComponents,
        t: float,
        dt: float,
        target_volume: float,
        flux: float,
        traction_guess: np.ndarray,
    ) -> StepResult:
        structure, fluid, shape = components.structure, components.fluid, components.traction_shape
        attempt = _Attempt(components, self.acceleration)
        self.acceleration.begin_step(dt)
        traction_in = traction_guess
        newton_iterations = 0
        residual = math.inf
        residuals: list[float] = []
        adaptations: list[str] = []
        for iteration in range(1, self.max_iterations + 1):
            if iteration > 1:
                attempt.back_to_checkpoint()
            out = structure.do_step(
                t,
                dt,
                {"traction": traction_in.reshape(shape).copy(), "target_volume": target_volume},
            )
            if out["status"] != "ok":
                return attempt.failed("structure", out, iteration)
            newton_iterations += int(out["newton_iterations"])
            fluid_out = fluid.do_step(t, dt, _interface(out, flux))
            if fluid_out["status"] != "ok":
                return attempt.failed("fluid", fluid_out, iteration)
            traction_out, problem = _checked_traction(fluid_out.get("traction"), shape)
            if problem:
                return attempt.rollback(
                    "reject", f"fluid discard in coupling iteration {iteration}: {problem}"
                )
            residual = self.criterion.relative_residual(traction_in, traction_out, out["pressure"])
            if self.criterion.converged(residual):
                self.acceleration.end_step(True, traction_in, traction_out)
                return attempt.committed(out, traction_in.reshape(shape), fluid_out, iteration,
                                         newton_iterations, residual, adaptations)
            residuals.append(residual)
            _restart_if_stagnating(self.acceleration, residuals, iteration, residual, adaptations)
            traction_in = self.acceleration.update(traction_in, traction_out)
        return attempt.not_converged(self.max_iterations, residual, self.criterion.tolerance,
                                     adaptations)


class ParallelScheme(SerialScheme):
    """Parallel (Jacobi) implicit coupling: structure and fluid solve at the same time.

    Iteration k of a step hands the structure the traction T_k and, at the same time,
    the fluid the interface Y_k = (X, U, panel_flux), and gets back the structure's
    interface S(T_k) and the fluid's traction F(Y_k). With the components in their own
    processes both solve at once (the fluid's call runs on a second thread of the
    coordinator, which only waits for the answers); in one process they take turns,
    with the same iterates. The acceleration (IQN-ILS, as in preCICE's parallel
    schemes) acts on the joint vector
    z = (T / s_T, w X / L, w U dt / L, w panel_flux dt / L^2) of both inputs, each block
    scaled to be dimensionless: s_T the traction scale of ``RelativeTractionResidual``, L
    the interface's extent (its largest coordinate range), dt the step, and w the weight
    that balances the two residuals (:meth:`_rebalance`). A step is converged when the traction
    residual |F(Y_k) - T_k| passes the serial criterion and the positions' residual
    |X(S(T_k)) - X_k| / (sqrt(m) L) is at most the same tolerance: the committed state
    is the structure's answer to T_k, with a fluid traction that belongs to that
    interface to the tolerance.

    The first interface of a step, Y_1, is predicted from the last committed step
    (X + dt U, U, and panel_flux scaled by the ratio of the fluxes, so that the fluid's
    flux check passes). Without a prediction (the first step, a flux starting from 0,
    the retry of a step that did not converge) the first iteration is serial: the
    structure first, then the fluid on the structure's interface.

    Parameters
    ----------
    coupling : mapping
        As :class:`SerialScheme`.
    """

    name = "parallel"

    def __init__(self, coupling: Mapping[str, Any]) -> None:
        super().__init__(coupling)
        self._last: dict[str, Any] | None = None  # the last committed interface
        self._balance: float | None = None  # weight of the interface blocks in z
        self._pool: ThreadPoolExecutor | None = None

    def state(self) -> dict[str, Any]:
        return {**super().state(), "last_interface": self._last, "balance": self._balance}

    def restore(self, state: Mapping[str, Any]) -> None:
        super().restore(state)
        self._balance = state.get("balance")
        last = state.get("last_interface")
        self._last = None if last is None else {
            key: (float(value) if key == "flux" else np.array(value, dtype=float))
            for key, value in last.items()}

    def _predicted(self, dt: float, flux: float) -> dict | None:
        """Y_1 from the last committed interface, or None (module docstring)."""
        last = self._last
        if last is None:
            return None
        if last["flux"] == 0.0:
            ratio = 1.0 if flux == 0.0 else None
        else:
            ratio = flux / last["flux"]
        if ratio is None or not 0.0 <= ratio <= 2.0:
            return None
        predicted = {"X": last["X"] + dt * last["U"], "U": last["U"].copy(), "flux": flux}
        if "panel_flux" in last:
            predicted["panel_flux"] = ratio * last["panel_flux"]
        return predicted

    def _rebalance(self, blocks: _JointVector, traction_in, traction_out, interface_in,
                   interface_out) -> None:
        """Weigh the interface blocks of z so that their residual is as large as the
        traction's (preCICE's residual-sum preconditioning, frozen): the structure answers
        a traction change with a tiny interface change, the fluid a tiny interface change
        with a large traction change, and unweighted the least squares of IQN-ILS see the
        interface part as round-off. The weight is kept across steps and set afresh
        (dropping the acceleration's columns, which are in the old weights) only when the
        balance it gives is off by more than REBALANCE."""
        traction_part = np.linalg.norm(blocks.traction(traction_out)
                                       - blocks.traction(traction_in))
        interface_part = np.linalg.norm(blocks.interface(interface_out, 1.0)
                                        - blocks.interface(interface_in, 1.0))
        if traction_part == 0.0 or interface_part == 0.0:
            return
        wanted = float(traction_part / interface_part)
        if self._balance is None or not (
                1.0 / REBALANCE <= wanted / self._balance <= REBALANCE):
            self._balance = wanted
            self.acceleration.restart()

    def _both(self, structure_call: Callable[[], dict], fluid_call: Callable[[], dict]):
        """Run the two calls at once (the fluid's on the pool's thread); both are waited
        for, whatever happens to either."""
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="fluid-call")
        pending = self._pool.submit(fluid_call)
        try:
            out = structure_call()
        finally:
            fluid_out = pending.result()
        return out, fluid_out

    def solve_step(
        self,
        components: CoupledComponents,
        t: float,
        dt: float,
        target_volume: float,
        flux: float,
        traction_guess: np.ndarray,
    ) -> StepResult:
        structure, fluid, shape = components.structure, components.fluid, components.traction_shape
        attempt = _Attempt(components, self.acceleration)
        self.acceleration.begin_step(dt)
        interface_in = self._predicted(dt, flux)
        traction_in = traction_guess
        newton_iterations = 0
        residual = math.inf
        residuals: list[float] = []
        adaptations: list[str] = []
        blocks: _JointVector | None = None
        balanced = False  # the weights are checked once per step, before the first update

        def structure_call() -> dict:
            return structure.do_step(
                t, dt,
                {"traction": traction_in.reshape(shape).copy(), "target_volume": target_volume})

        for iteration in range(1, self.max_iterations + 1):
            if iteration > 1:
                attempt.back_to_checkpoint()
            if interface_in is None:  # no prediction: a serial first iteration
                out = structure_call()
                if out["status"] != "ok":
                    return attempt.failed("structure", out, iteration)
                fluid_out = fluid.do_step(t, dt, _interface(out, flux))
            else:
                fluid_in = interface_in
                out, fluid_out = self._both(structure_call,
                                            lambda inputs=fluid_in: fluid.do_step(t, dt, inputs))
                if out["status"] != "ok":
                    return attempt.failed("structure", out, iteration)
            newton_iterations += int(out["newton_iterations"])
            interface_out = _interface(out, flux)
            if interface_in is None:
                interface_in = interface_out  # the serial first iteration
            elif fluid_out["status"] == "discard":
                # the fluid refused a predicted or accelerated interface (e.g. one whose
                # flux is too far from the inflow): this iteration goes serial, the fluid
                # on the structure's own answer, which always carries the inflow
                adaptations.append(f"serial coupling iteration {iteration} (the fluid "
                                   f"discarded the predicted interface: "
                                   f"{fluid_out.get('message', '')})")
                interface_in = interface_out
                fluid_out = fluid.do_step(t, dt, interface_in)
            if fluid_out["status"] != "ok":
                return attempt.failed("fluid", fluid_out, iteration)
            traction_out, problem = _checked_traction(fluid_out.get("traction"), shape)
            if problem:
                return attempt.rollback(
                    "reject", f"fluid discard in coupling iteration {iteration}: {problem}"
                )
            if blocks is None:
                blocks = _JointVector(interface_out, dt, traction_out, out["pressure"])
            traction_residual = self.criterion.relative_residual(
                traction_in, traction_out, out["pressure"])
            position_residual = blocks.position_residual(interface_in, interface_out)
            residual = max(traction_residual, position_residual)
            if not balanced:
                self._rebalance(blocks, traction_in, traction_out, interface_in, interface_out)
            balanced = balanced or position_residual > 0.0
            z_in = blocks.join(traction_in, interface_in, self._balance or 1.0)
            z_out = blocks.join(traction_out, interface_out, self._balance or 1.0)
            if self.criterion.converged(residual):
                self.acceleration.end_step(True, z_in, z_out)
                self._last = {key: (value if key == "flux" else np.array(value, dtype=float))
                              for key, value in interface_out.items()}
                return attempt.committed(out, traction_in.reshape(shape), fluid_out, iteration,
                                         newton_iterations, residual, adaptations)
            residuals.append(residual)
            _restart_if_stagnating(self.acceleration, residuals, iteration, residual, adaptations)
            traction_in, interface_in = blocks.split(self.acceleration.update(z_in, z_out), flux,
                                                     self._balance or 1.0)
        self._last = None
        return attempt.not_converged(self.max_iterations, residual, self.criterion.tolerance,
                                     adaptations)


class _JointVector:
    """The parallel scheme's joint vector of a step: the traction and the interface
    blocks, scaled (:class:`ParallelScheme`), as one flat array and back."""

    def __init__(self, interface: dict, dt: float, traction: np.ndarray,
                 pressure: float) -> None:
        floor = RelativeTractionResidual.ABSOLUTE_FLOOR
        X = np.asarray(interface["X"], dtype=float)
        self.shape = X.shape
        self.extent = max(float(np.ptp(X, axis=0).max()), floor)
        self.traction_scale = max(float(np.linalg.norm(traction)) / np.sqrt(traction.size),
                                  abs(float(pressure)), floor)
        self.scales = {"X": self.extent, "U": self.extent / dt,
                       "panel_flux": self.extent**2 / dt}
        self.keys = [key for key in ("X", "U", "panel_flux") if key in interface]
        self.sizes = [np.asarray(interface[key]).size for key in self.keys]

    def traction(self, traction: np.ndarray) -> np.ndarray:
        """The traction block of z: the traction over its scale."""
        return np.ravel(traction) / self.traction_scale

    def interface(self, interface: dict, weight: float) -> np.ndarray:
        """The interface blocks of z: each over its scale, times ``weight``."""
        return np.concatenate([np.ravel(interface[key]) * (weight / self.scales[key])
                               for key in self.keys])

    def join(self, traction: np.ndarray, interface: dict, weight: float) -> np.ndarray:
        """z: the traction block, then the interface blocks."""
        return np.concatenate((self.traction(traction), self.interface(interface, weight)))

    def split(self, z: np.ndarray, flux: float, weight: float) -> tuple[np.ndarray, dict]:
        """The traction and the interface (with ``flux``) of a joint vector ``z``."""
        size = int(np.prod(self.shape))
        traction = z[:size] * self.traction_scale
        interface: dict[str, Any] = {"flux": flux}
        offset = size
        for key, count in zip(self.keys, self.sizes, strict=True):
            block = z[offset : offset + count] * (self.scales[key] / weight)
            interface[key] = block.reshape(self.shape) if key != "panel_flux" else block
            offset += count
        return traction, interface

    def position_residual(self, interface_in: dict, interface_out: dict) -> float:
        """|X_out - X_in| / (sqrt(m) L), m the number of coordinates."""
        difference = np.asarray(interface_out["X"]) - np.asarray(interface_in["X"])
        return float(np.linalg.norm(difference)) / (np.sqrt(difference.size) * self.extent)


def _restart_if_stagnating(acceleration: Acceleration, residuals: list[float], iteration: int,
                           residual: float, adaptations: list[str]) -> None:
    """Restart the acceleration (at most MAX_RESTARTS_PER_STEP times per attempt) when the
    residual has not halved over STAGNATION_WINDOW iterations; records the adaptation and
    clears ``residuals``."""
    restarted = sum(action.startswith(f"{acceleration.name} restarted") for action in adaptations)
    if (restarted < MAX_RESTARTS_PER_STEP and _stagnates(residuals)
            and acceleration.restart()):
        adaptations.append(
            f"{acceleration.name} restarted at coupling iteration {iteration} "
            f"(residual {residual:.2e}, not halved in {STAGNATION_WINDOW} iterations)")
        residuals.clear()


STAGNATION_WINDOW = 8
"""A coupling iteration stagnates when its residual has not halved over this many
iterations; the acceleration then starts afresh (``Acceleration.restart``)."""

MAX_RESTARTS_PER_STEP = 2
"""Restarts of the acceleration within one step attempt before the step is rejected."""

REBALANCE = 10.0
"""The parallel scheme re-weighs its joint vector when the residual balance is off by more
than this factor (``ParallelScheme._rebalance``)."""


def _stagnates(residuals: list[float]) -> bool:
    """Whether the last residual is not below half of the one STAGNATION_WINDOW back."""
    return (len(residuals) > STAGNATION_WINDOW
            and residuals[-1] > 0.5 * residuals[-1 - STAGNATION_WINDOW])


COUPLING_SCHEMES: dict[str, Callable[[Mapping[str, Any]], CouplingScheme]] = {
    "serial": SerialScheme,
    "parallel": ParallelScheme,
}
"""Coupling schemes by the name used in ``coupling.scheme``."""

def make_scheme(coupling: Mapping[str, Any]) -> CouplingScheme:
    """Build the coupling scheme named by ``coupling["scheme"]`` (its default when
    missing, ``coordinator.scene.SCHEMA``).

    Parameters
    ----------
    coupling : mapping
        The scene's ``[coupling]`` section (the scheme's own keys: see the scheme).

    Raises
    ------
    ValueError
        An unknown name, or a key of the scheme out of range, naming the key.
    """
    return COUPLING_SCHEMES[checked_scene_key("coupling", "scheme", coupling)](coupling)
