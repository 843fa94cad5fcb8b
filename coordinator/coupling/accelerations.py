"""Coupling accelerations: the rule that turns an iterate and its image into the next iterate.

With the coupled solvers' map x_out = H(x_in) (docs/design.md#coupling; the traction of
the serial scheme, the joint vector of the parallel one), an acceleration gives the next
input x_in from the last pair (x_in, x_out): constant under-relaxation, Aitken's dynamic
relaxation, or IQN-ILS (interface quasi-Newton with an inverse Jacobian from least squares,
Degroote et al. 2009) with columns reused from previous time steps and QR filtering
(:func:`qr_filtered`). It is chosen by ``coupling.acceleration`` and declares its keys in
:class:`AccelerationSettings`.

Every acceleration has the same life cycle, driven by the coupling scheme::

    accel.begin_step(dt)
    x_in = traction_guess          # the predictor's, by the time loop
    while True:
        x_out = fluid(structure(x_in))
        if converged: break
        x_in = accel.update(x_in, x_out)
    accel.end_step(converged, x_in, x_out)

Everything is deterministic (no randomness, a fixed operation order), so the same inputs
give bit-identical iterates in one process and over the wire.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from inflatables.settings import setting

from .keys import part_settings

__all__ = [
    "ACCELERATIONS",
    "Acceleration",
    "AccelerationSettings",
    "AitkenRelaxation",
    "ConstantRelaxation",
    "InterfaceQuasiNewtonILS",
    "make_acceleration",
    "qr_filtered",
]


def _lapack():
    """scipy's LAPACK wrappers, imported where they are used: the scene imports this module
    for its declarations, and the coordinator of a three-process run imports scipy (0.3 s)
    only with its time loop, once it has started its nodes (``coordinator.run.compose``)."""
    from scipy.linalg import lapack

    return lapack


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
        coefficients, _ = _lapack().dtrtrs(r, -(q.T @ residual))  # r c = -q^T r
        return x_out + w[:, kept] @ coefficients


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
    lapack = _lapack()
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


ACCELERATIONS: dict[str, Callable[[AccelerationSettings], Acceleration]] = {
    "constant": lambda settings: ConstantRelaxation(settings.relaxation),
    "aitken": lambda settings: AitkenRelaxation(settings.relaxation),
    "iqn-ils": lambda settings: InterfaceQuasiNewtonILS(settings.relaxation, settings.reuse,
                                                        settings.filter),
}
"""Acceleration schemes by the name used in ``coupling.acceleration``."""


@dataclass(frozen=True)
class AccelerationSettings:
    """The acceleration's keys of ``[coupling]``."""

    acceleration: str = setting("iqn-ils", choices=tuple(ACCELERATIONS),
                                doc="coupling acceleration")
    relaxation: float = setting(
        0.5, low=0, high=1, low_open=True,
        doc="constant relaxation factor (also the first iteration of Aitken and IQN-ILS)")
    reuse: int = setting(8, low=0, doc="IQN-ILS: time steps whose columns are kept")
    filter: float = setting(1e-10, low=0, high=1, high_open=True,
                            doc="IQN-ILS: QR filter threshold for nearly dependent columns")


def make_acceleration(coupling: AccelerationSettings | Mapping[str, Any]) -> Acceleration:
    """Build the acceleration named by ``coupling.acceleration``.

    Parameters
    ----------
    coupling : AccelerationSettings (or a typed ``[coupling]`` section), or a mapping of
        the section: acceleration, relaxation and, for IQN-ILS, reuse and filter (a
        missing key takes its declared default).

    Raises
    ------
    ValueError
        For a mapping: an unknown name or a key out of range, naming the key.
    """
    settings = part_settings(AccelerationSettings, coupling)
    return ACCELERATIONS[settings.acceleration](settings)
