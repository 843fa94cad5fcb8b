"""The Stokes BEM's traction in a thin channel at gap / panel length = 1, 0.1, 0.01.

Prints, for plane Poiseuille flow and a squeeze film (exact Stokes flows, the squeeze
film's wall pressure the lubrication one; tests/unit/fluid/thin_channel.py) in channels of
100 and 1000 gaps with 32, 64 and 128 panels on each end cap, the largest relative error of
the wall pressure and shear away from the ends (|x| <= 0.4 L), and the leak: the largest
residual of the boundary integral equation at the midpoints of those wall panels (the
velocity the discrete solution gives the wall between the collocation nodes, less the
wall's) relative to the flow's speed (Poiseuille: the mean speed; squeeze film: the
wall's). Not a timing: the errors of docs/measurements/accuracy.md (2026-12-22).

Usage: ``python bench/thin_gap.py`` (about 40 s: the gap / panel = 1 channels of 1000 gaps
have 2000 to 2300 panels).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "unit" / "fluid"))

from thin_channel import AWAY, MU, channel, poiseuille, squeeze_film, wall_errors  # noqa: E402

from fluid_node import load_model  # noqa: E402
from fluid_node.operators import stokes_collocation_system  # noqa: E402
from fluid_node.panels import Panels  # noqa: E402


def measured(flow, gap: float, length: float, ratio: float, caps: int):
    nodes, lower, upper = channel(gap, length, gap / ratio, caps)
    velocity, pressure, shear, speed = flow(nodes, gap)
    traction = load_model("stokes", {"viscosity": MU}).traction_on_closed_contour(nodes,
                                                                                  velocity)
    errors = wall_errors(traction, pressure, shear, lower, upper, nodes, length)
    middle = lower[np.abs(nodes[lower, 0]) <= AWAY * length][:-1]
    single, applied = stokes_collocation_system(
        Panels.from_polygon(nodes), MU, velocity, np.zeros(0, dtype=int), middle,
        np.full(len(middle), 0.5))
    leak = np.abs(applied - single @ (-traction).T.reshape(-1)).max() / speed
    return len(nodes), errors, leak


def main() -> None:
    print("| flow | L / h | cap panels | gap / panel | panels | pressure error | shear error "
          "| leak / V |")
    print("|---|---|---|---|---|---|---|---|")
    for flow in (poiseuille, squeeze_film):
        for aspect in (100, 1000):
            for caps in (32, 64, 128):
                for ratio in (1.0, 0.1, 0.01):
                    if ratio * aspect < 10:  # fewer than 10 wall panels
                        continue
                    panels, (pressure, shear), leak = measured(flow, 1.0 / aspect, 1.0,
                                                               ratio, caps)
                    print(f"| {flow.__name__} | {aspect} | {caps} | {ratio:g} | {panels} | "
                          f"{pressure:.2e} | {shear:.2e} | {leak:.1e} |", flush=True)


if __name__ == "__main__":
    main()
