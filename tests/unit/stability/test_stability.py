"""Issue 10's stability suite: hard scenes that must run clean (``checks.check_run``).

Every case asserts: no NaN or inf in the results, the volume constraint at every accepted
step, a kinetic energy bounded and decaying after the inflow stops, a membrane that never
crosses itself, and the run finishing (or stopping with the documented message). The
measured values are stated next to the assertions (2-core machine, 2026-12-16).

The default-run versions are coarse: the paper's pancake (w = 9) at 24 elements with 4
hinge refinements (``COARSE``) and the inflow ten times faster (``FAST``: t1 = 10,
t2 = 20, run to t = 60, so the last half of the run is free vibration). The slow ones
(``pytest -m slow``) run the paper's resolution or inflow.

Case 8 of the issue, the quasi-static arc, is ``tests/unit/structure/test_quasi_static.py``.
"""

import math

import numpy as np
import pytest
from checks import check_run, difference, run_scene

FAST = ("inflow.t1=10.0", "inflow.t2=20.0", "run.t_end=60.0", "output.checkpoint_every=0")
COARSE = ("geometry.elements=24", "geometry.hinge_refinement=4")
MODELS = ("string", "kirchhoff-love")
INCOMPATIBLE = "incompatible boundary flux"
"""The fluid's compatibility discard (``FluidModel._check_compatibility``)."""
SELF_INTERSECTING = "self-intersecting"
"""The fluid's discard of a polygon that crosses itself (docs/design.md#known-limits:
potential flow stops so in the pancake)."""


def _run(scene, *overrides, **checks):
    """Run and check (``checks.check_run``); print and return the facts."""
    loaded, summary, recorder, seconds = run_scene(scene, tuple(overrides))
    facts = check_run(loaded, summary, recorder, seconds, **checks)
    print(facts.line())
    return facts, summary, recorder


# 1 (and 7). w = 20, coarse, Stokes, both structure models ------------------------------

W20_COARSE = ("geometry.elements=60", "geometry.hinge_refinement=4", "run.dt=0.44",
              "output.checkpoint_every=0")


@pytest.mark.parametrize("model", MODELS)
def test_w20_coarse_stokes_fast_inflow(model):
    facts, _, _ = _run("pancake-w20", *W20_COARSE, *FAST, "run.t_end=45.0",
                       f"structure.model={model}")
    # measured: string 109 steps, 3 rejected (coupling not converged), coupling 5.72 / 21,
    # gap 0.389, KE 2.73 just after the inflow -> 1.63 at t = 45 (0.93 at t = 60);
    # Kirchhoff-Love 107 steps, 2 rejected, 4.97 / 19, gap 0.419, KE 3.00 -> 1.80.
    # The mean coupling iterations of this stressed case move with round-off: 4.97-6.37
    # measured across changes that alter only round-off (the compiled kernels, the reused
    # LU factors; 2026-12-16, e.g. Kirchhoff-Love 6.02 with 0 rejected). The bound was
    # 6.0, inside that spread (flaky); 7.5 is above it and still far below a stalling
    # coupling (tens of iterations per step, or rejections, which are bounded above).
    assert facts.rejected <= 5
    assert facts.mean_coupling < 7.5
    assert facts.smallest_gap > 0.3  # of the initial 2r = 0.667


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_w20_coarse_stokes_paper_inflow(model):
    """The paper's inflow through the inflation phase (t1 + t2 = 300) and 100 beyond."""
    facts, _, _ = _run("pancake-w20", *W20_COARSE, "run.t_end=400.0",
                       f"structure.model={model}")
    # measured: both models 910 steps, none rejected, coupling 2.28 / 10 (string) and
    # 2.29 / 10, gap 0.565, KE 0.135 just after the inflow -> 0.116 at t = 400; 20 s each
    assert facts.rejected <= 2
    assert facts.mean_coupling < 4.0
    assert facts.smallest_gap > 0.3


# 2. Tiny and zero bending -----------------------------------------------------------------

def test_tiny_bending_runs_like_the_default():
    base, _, _ = _run("pancake", *COARSE, *FAST)
    tiny, _, _ = _run("pancake", *COARSE, *FAST, "structure.bending=1e-8")
    # measured: both 139 steps, 1 rejected (the first step at dt = 0.44), coupling 3.59 / 48
    # and 3.68 / 21; L2(S)/m(S) between them 5.0e-4, 1.8e-4, 2.4e-4 at t = 10, 30, 60.
    # Bound 1e-3: the size of the spatial error at the paper's resolution
    # (docs/design.md#accuracy), so the regularisation is invisible at that level. (Zero
    # bending is closer to the default, 6e-5: the slack phase's vibrations, not d, set
    # these differences.)
    assert tiny.rejected <= 2 and tiny.mean_coupling < 5.0
    assert max(difference(base, tiny, t) for t in (10.0, 30.0, 60.0)) < 1e-3


def test_zero_bending_is_accepted_and_runs():
    """bending = 0 is in range (``STRUCTURE_SETTINGS``: low = 0) and neither refused nor
    warned about: with inertia the mass matrix keeps the step's tangent regular, so the
    membrane needs no flexural regularisation (docs/design.md#hard-cases)."""
    base, _, _ = _run("pancake", *COARSE, *FAST)
    zero, _, _ = _run("pancake", *COARSE, *FAST, "structure.bending=0.0")
    # measured: 139 steps, 1 rejected, coupling 3.94 / 38; L2(S)/m(S) to the default
    # 6.3e-5, 3.7e-5, 6.8e-5 at t = 10, 30, 60 (bound as for the tiny bending)
    assert zero.rejected <= 2 and zero.mean_coupling < 5.0
    assert max(difference(base, zero, t) for t in (10.0, 30.0, 60.0)) < 1e-3


# 3 (and 7). dt = 2 and small dt on the same scene -----------------------------------------

@pytest.mark.parametrize("model", MODELS)
def test_stokes_at_dt_2(model):
    """dt = 2 runs clean and its answer lies on the converging sequence: against dt = 0.44,
    the differences of dt = 2 and dt = 1 at t = 10 (in the inflation) are in the ratio
    (2 - 0.44) / (1 - 0.44) = 2.79 of an error C dt (no convergence, or a dt = 2 answer
    off the sequence, gives about 1). Measured: 1.49e-2 and 6.0e-3, ratio 2.44 (string),
    2.43 (Kirchhoff-Love); bounds 2.0 and 3.6. It does not resolve the order at such
    steps (BDF2 planted as the default gave 2.79): the uniform ladder below does."""
    facts, _, _ = _run("pancake", *COARSE, *FAST, "run.dt=2.0", f"structure.model={model}")
    # measured: string 32 steps, 1 rejected (the first), coupling 8.09 / 32, KE 0.122 ->
    # 0.0094; Kirchhoff-Love 32 steps, 1 rejected, 9.03 / 24, KE 0.121 -> 0.021
    assert facts.rejected <= 3
    short = ("run.t_end=10.0", f"structure.model={model}")
    one, fine = (_run("pancake", *COARSE, *FAST, *short, f"run.dt={dt!r}", decaying=False)[0]
                 for dt in (1.0, 0.44))
    ratio = difference(facts, fine, 10.0) / difference(one, fine, 10.0)
    print(model, f"dt = 2 and 1 against 0.44 at t = 10: ratio {ratio:.3g}")
    assert 2.0 < ratio < 3.6, ratio


LADDER = (2.0, 1.0, 0.5, 0.25, 0.125)


@pytest.mark.parametrize("model", MODELS)
def test_results_converge_as_dt_shrinks(model):
    """Uniform pressure (the structure's time discretisation alone): the differences of
    successive dt halvings fall by about 2 (backward Euler is first order: observed order
    log2 of the ratio 1; a second-order scheme gives 2, no convergence 0).

    Measured (string; Kirchhoff-Love within 20 %), dt 2 -> 1 -> ... -> 0.125: at t = 10
    2.0e-3, 1.1e-3, 6.2e-4, 3.3e-4 (ratios 1.78, 1.85, 1.89); at t = 30 ratios 1.43, 1.55,
    1.67 (pre-asymptotic: the end of the inflation); at t = 60 3.9e-2, 2.4e-2, 1.3e-2,
    6.9e-3 (ratios 1.64-1.90; Kirchhoff-Love 1.69-1.74). Observed orders 0.51-0.93,
    rising towards 1 as dt shrinks: every pair within 0.45..1.35, the finest 0.65..1.3."""
    runs = [_run("pancake", *COARSE, *FAST, "fluid.model=uniform", f"run.dt={dt!r}",
                 f"structure.model={model}")[0] for dt in LADDER]
    for t in (10.0, 30.0, 60.0):
        steps = [difference(a, b, t) for a, b in zip(runs, runs[1:], strict=False)]
        print(model, t, [f"{d:.2e}" for d in steps])
        orders = np.log2(np.array(steps[:-1]) / np.array(steps[1:]))
        assert np.all((orders > 0.45) & (orders < 1.35)), orders
        assert 0.65 < orders[-1] < 1.3, orders



@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_uniform_dt_2_and_dt_1e3_converge(model):
    """dt = 2.0 and dt = 1e-3 (60000 steps) on the same scene; the intermediate dt close the
    distance to the dt = 1e-3 run monotonically.

    Measured (string; Kirchhoff-Love within 20 %), L2(S)/m(S) to dt = 1e-3 for dt = 2, 1,
    0.5, 0.25, 0.125: at t = 10 4.4e-3, 2.4e-3, 1.3e-3, 6.7e-4, 3.5e-4; at t = 60 8.7e-2,
    4.9e-2, 2.6e-2, 1.4e-2, 7.8e-3."""
    fine = _run("pancake", *COARSE, *FAST, "fluid.model=uniform", "run.dt=0.001",
                f"structure.model={model}")[0]
    runs = [_run("pancake", *COARSE, *FAST, "fluid.model=uniform", f"run.dt={dt!r}",
                 f"structure.model={model}")[0] for dt in LADDER]
    for t in (10.0, 30.0, 60.0):
        errors = [difference(run, fine, t) for run in runs]
        print(model, t, [f"{e:.2e}" for e in errors])
        assert np.all(np.diff(errors) < 0.0), errors


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_stokes_dt_2_and_dt_1e3_converge(model):
    """Stokes at dt = 2.0 ... 0.25 against dt = 1e-3 at t = 10 (the dt = 1e-3 run costs about
    13 ms a step, so it stops at t = 10 of the inflation: 10000 steps).

    Measured (string): 10000 steps, none rejected, coupling 1.68 / 3, 93 s; L2(S)/m(S) to
    it at t = 10: 2.1e-2, 1.0e-2, 6.1e-3, 3.7e-3 for dt = 2, 1, 0.5, 0.25."""
    short = ("run.t_end=10.0", f"structure.model={model}")
    fine = _run("pancake", *COARSE, *FAST, *short, "run.dt=0.001", decaying=False)[0]
    runs = [_run("pancake", *COARSE, *FAST, *short, f"run.dt={dt!r}", decaying=False)[0]
            for dt in (2.0, 1.0, 0.5, 0.25)]
    errors = [difference(run, fine, 10.0) for run in runs]
    print(model, [f"{e:.2e}" for e in errors])
    assert np.all(np.diff(errors) < 0.0), errors


# 4. Viscosity 1.0 and 1e-4 (Stokes) ------------------------------------------------------

def test_viscosity_one_paper_case_first_steps():
    """Issue 10 reported the paper's case with viscosity 1.0 failing at its first step at
    every dt down to 4e-4: 'incompatible boundary flux ... relative mismatch 6.47e-01'.
    Since the structure sends exact panel fluxes, the wall carries the membrane's flux
    panel by panel (docs/design.md#interface-transfer) and the mismatch is round-off."""
    facts, summary, recorder = _run("pancake", "fluid.viscosity=1.0", "run.t_end=4.4",
                                    "output.checkpoint_every=0", decaying=False)
    assert not any(INCOMPATIBLE in r["reason"] for r in summary.rejections)
    mismatch = max(step["flux_mismatch"] for step in recorder.steps)
    assert mismatch < 1e-6, mismatch  # measured: 7.2e-9
    # measured: 12 steps (dt = 0.44, the first one halved once: at 0.44 the coupling
    # stopped at 50 iterations with the residual 2.19e-6 against 1e-6), coupling 17.5 / 39
    # (35, 21, 16, 14, 39, 22, 16, 15, 9, 8, 7, 8: the viscous traction's response to the
    # wall velocity is 200 times the paper's, so the coupling is strong)
    assert facts.steps <= 14 and facts.rejected <= 2


@pytest.mark.parametrize("viscosity", [
    1e-4, pytest.param(1.0, marks=pytest.mark.slow)])
def test_viscosity_extremes_fast_inflow(viscosity):
    facts, summary, _ = _run("pancake", *COARSE, *FAST, f"fluid.viscosity={viscosity!r}")
    assert not any(INCOMPATIBLE in r["reason"] for r in summary.rejections)
    # measured: 1e-4: 137 steps, none rejected, coupling 2.12 / 4; 1.0: 171 steps, 16
    # rejected (coupling not converged), coupling 14.3 / 41, gap 0.319
    assert facts.mean_coupling < (3.0 if viscosity < 1e-2 else 20.0)


# 5. Inflow ten times faster, Stokes and potential flow ---------------------------------------

def test_fast_inflow_stokes():
    facts, _, _ = _run("pancake", *COARSE, *FAST)
    # measured: 139 steps, 1 rejected (the first step: coupling not converged in 50), coupling
    # 3.59 / 48, gap 0.628, KE 0.200 just after the inflow, 0.078 at the end
    assert facts.rejected <= 2 and facts.mean_coupling < 5.0
    assert facts.smallest_gap > 0.5


def test_fast_inflow_potential_stops_where_the_walls_meet():
    """Potential flow sucks the walls together near the inlet (docs/design.md#known-limits)
    and stops when the fluid's polygon crosses itself; ten times faster, it happens at
    t = 4.3 instead of 51."""
    facts, summary, _ = _run("pancake", *COARSE, *FAST, "fluid.model=potential",
                             expected_stop=SELF_INTERSECTING, decaying=False,
                             hermite_may_cross=True)
    assert summary.status == "failed"
    # measured: stopped at t = 4.296 (19 steps), and at t = 4.157 since the coupling
    # restarts a stagnating IQN-ILS (the walls meet a little earlier)
    assert 3.0 < facts.final_time < 6.0


@pytest.mark.slow
@pytest.mark.parametrize("fluid", ["stokes", "potential"])
def test_fast_inflow_paper_resolution(fluid):
    stop = {} if fluid == "stokes" else {"expected_stop": SELF_INTERSECTING,
                                         "decaying": False, "hermite_may_cross": True}
    facts, summary, _ = _run("pancake", *FAST, f"fluid.model={fluid}", **stop)
    # measured: Stokes 137 steps, none rejected, coupling 3.07 / 7, gap 0.534, KE 0.211 ->
    # 0.085; potential stopped at t = 4.27 (21 steps, 12 rejected)
    if fluid == "potential":
        assert summary.status == "failed" and facts.final_time < 10.0
    else:
        assert facts.mean_coupling < 6.0


# 6. A pre-folded pancake with a tenth of the paper's gap (Stokes) --------------------------
# The geometry option is geometry.r, the half gap: r = 1/30 instead of 1/3. The inlet is the
# chord of length r of the left circle (docs/design.md#pancake), so it shrinks with the gap
# and carries the same flux at ten times the speed. Uniform elements (grading 0): the
# grading's widths are multiples of r.

THIN = ("geometry.r=0.03333333333333333", "geometry.grading=0", "geometry.elements=96",
        "geometry.hinge_refinement=4", "output.checkpoint_every=0")


def test_the_coarse_thin_pancake_is_refused_up_front():
    """24 uniform elements on the thin pancake (r = 1/30, w = 9): the nodes at the joins
    give each end arc (pi r / 3) one element, the cap (pi r) two and each straight edge
    (24 - 4) / 2 = 10 of w / 10 = 0.9; the hinge refinement halves the end arc's element,
    so its last part, pi r / 6, meets a straight element: a factor (w / 10) / (pi r / 6) =
    51.6, beyond MAX_NEIGHBOUR_RATIO (the cap's pi r / 2 next to 0.9 would be 17.2). That
    mesh ran into the walls folding between its interface points (0.9 apart against the
    gap 0.067) before the check existed."""
    from coordinator.run.scene import SceneError, load_scene

    factor = (9.0 / 10.0) / (math.pi / 30.0 / 6.0)
    with pytest.raises(SceneError, match=rf"differ in size by a factor {factor:.3g} "
                       r"\(more than 20\); use more elements"):
        load_scene("pancake", ["geometry.r=0.03333333333333333", "geometry.grading=0",
                               *COARSE])


def test_thin_pancake_stokes_first_steps():
    facts, _, _ = _run("pancake", *THIN, "run.t_end=4.4", decaying=False)
    # the lubrication layer holds the walls apart over the first steps: measured at 96
    # uniform elements, 10 steps, none rejected, coupling 21.2 / 40, smallest gap 0.057
    # of the initial 2 r = 0.067
    assert facts.smallest_gap > 0.3 * 2.0 / 30.0
    assert facts.rejected <= 3


@pytest.mark.slow
def test_thin_pancake_stokes_keeps_the_walls_apart():
    """docs/design.md#hard-cases: at 24 elements (refused now by the mesh check) the thin
    case stopped at t = 12.9 with the walls folding between interface points 0.77 apart;
    at 96 uniform elements, with IQN-ILS restarting itself on stagnation, it runs through
    t = 30 of the paper's inflow with the lubrication layer open."""
    loaded, summary, recorder, seconds = run_scene("pancake", (*THIN, "run.t_end=30.0"))
    facts = check_run(loaded, summary, recorder, seconds, decaying=False)
    print(facts.line())
    assert summary.status == "ok", summary.message
    # measured: 71 steps, 1 rejected, coupling 24.2 / 50, smallest gap 0.028 (of 0.067)
    assert facts.smallest_gap > 0.1 * 2.0 / 30.0
