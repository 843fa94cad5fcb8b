"""What a pause before a call costs the call: the components back to back and after a wait.

A node computes its calls one at a time with a wait in between (the other node's turn
and the transport); in one process the same calls run back to back. This benchmark
times, in one process, the paper case's structure ``do_step`` (64 elements, uniform
pressure, the same step redone from a saved state to target volumes 1e-9 apart in turn,
as a coupling iteration redoes it) and fluid ``do_step`` (Stokes, 104 panels, the wall
after ten structure steps), each called right after the previous call
and after a sleep of 0.2, 0.5 and 2 ms (the fluid on the same wall every time: its
factors reused, no refinement pass), and prints the median per call and the ratio to
back to back. The pauses are interleaved, blocks of ``--calls`` calls each, ``--repeats``
times. It also prints the cost of a system call (``os.getppid``) and of a zero sleep: on
a machine where they are dear (a virtual machine whose guest switches to the host for
them), every wait leaves the caches and the TLB colder, and the components compute
slower in a node than in one process (docs/design.md#performance).

    python bench/cold_calls.py [--calls 100] [--repeats 5]
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import time

import numpy as np
from bem import inflated_structure, paper_interface
from threadpoolctl import threadpool_limits

from fluid_node.component import FluidComponent

PAUSES = (0.0, 0.0002, 0.0005, 0.002)
"""Seconds slept before each call (0: back to back)."""


def _structure_call():
    """The structure's step at t = 4.4 (after ten steps) under a uniform pressure, redone
    from its saved state: a callable that makes the call and returns its seconds."""
    structure, scene, schedule, t, out = inflated_structure((), 10)
    dt = scene["run"]["dt"]
    zero = np.zeros_like(out["X"])
    saved = structure.get_state()
    volume = schedule.volume(t + dt)
    # two target volumes 1e-9 apart, taken in turn: each call is the step redone to other
    # inputs from the last answer, as in a coupling iteration (the same inputs again would
    # return the last answer unsolved)
    inputs = [{"traction": zero, "target_volume": volume * (1.0 + change)}
              for change in (0.0, 1e-9)]
    calls = itertools.count()

    def call() -> float:
        structure.set_state(saved)
        step_inputs = inputs[next(calls) % 2]
        started = time.perf_counter()
        out = structure.do_step(t, dt, step_inputs)
        elapsed = time.perf_counter() - started
        if out["status"] != "ok":
            raise RuntimeError(f"structure step failed: {out['message']}")
        return elapsed

    return call


def _fluid_call():
    """The Stokes fluid's call on the wall after ten structure steps, again and again: its
    factors are reused and the refinement needs no pass (a run's wall moves between
    calls, and its solves refine, see bench/bem.py)."""
    X, U, flux, panel_flux, fluid = paper_interface(())
    component = FluidComponent()
    component.instantiate({"fluid": dict(fluid)})
    inputs = {"X": X, "U": U, "flux": flux, "panel_flux": panel_flux}

    def call() -> float:
        started = time.perf_counter()
        out = component.do_step(0.0, 0.44, inputs)
        elapsed = time.perf_counter() - started
        if out["status"] != "ok":
            raise RuntimeError(f"fluid step failed: {out['message']}")
        return elapsed

    return call


def _per_call(function, count: int = 100_000) -> float:
    """Median over 5 rounds of the seconds per call of ``function`` (no arguments)."""
    rounds = []
    for _ in range(5):
        started = time.perf_counter()
        for _ in range(count):
            function()
        rounds.append((time.perf_counter() - started) / count)
    return statistics.median(rounds)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100, help="calls per block")
    parser.add_argument("--repeats", type=int, default=5, help="blocks per pause")
    args = parser.parse_args(argv)
    print(f"system call (os.getppid): {_per_call(os.getppid) * 1e9:.0f} ns; "
          f"time.sleep(0): {_per_call(lambda: time.sleep(0), 20_000) * 1e6:.1f} us")
    header = f"{'component':<11}{'pause ms':>9}{'median ms':>11}{'ratio':>7}"
    print(header)
    print("-" * len(header))
    with threadpool_limits(1):
        for name, call in (("structure", _structure_call()), ("fluid", _fluid_call())):
            for _ in range(20):  # warm: kernels loaded, factors made
                call()
            samples = {pause: [] for pause in PAUSES}
            for _ in range(args.repeats):
                for pause in PAUSES:
                    for _ in range(args.calls):
                        if pause:
                            time.sleep(pause)
                        samples[pause].append(call())
            base = statistics.median(samples[0.0])
            for pause in PAUSES:
                median = statistics.median(samples[pause])
                print(f"{name:<11}{pause * 1e3:>9.1f}{median * 1e3:>11.3f}{median / base:>7.2f}",
                      flush=True)


if __name__ == "__main__":
    main()
