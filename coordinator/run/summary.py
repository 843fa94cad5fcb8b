"""The outcome of a coupled run (``run_coupled``) and its figures as text."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["RunSummary", "memory_listing"]


@dataclass
class RunSummary:
    """The outcome of a run.

    Attributes
    ----------
    status : str
        "ok" (t_end reached) or "failed".
    message : str
        Empty when ok, else why the run stopped (time, dt and the last reason).
    steps : int
        Accepted steps.
    rejected_steps : int
        Step attempts rolled back (each retried with half the step).
    mean_coupling_iterations : float
        Coupling iterations (structure solves) per accepted step: the health figure of
        the coupling; 1 for the uniform fluid.
    wall_time : float
        Seconds for the whole run, from instantiate to the last step (terminate
        excluded).
    final_time, final_volume, target_volume : float
        Time, enclosed volume and target volume of the last accepted state.
    rejections : list of dict
        Every rejected attempt, in order: {"time", "dt", "reason"}.
    restarts : list of dict
        Every node restarted during the run, in order: {"time", "step", "node", "cause"}
        (the step the run went back to, and the time of the step that failed).
    warnings : list of dict
        Inputs or states outside a model's validity, each once: {"time", "message"}
        (e.g. the membrane's stretch leaving ``structure.strain_limit``).
    adaptations : list of dict
        What the coupling scheme changed by itself in committed steps to converge:
        {"time", "action"} (e.g. IQN-ILS restarted when its residual stagnated).
    peak_memory : dict
        Peak resident memory in bytes by process: "coordinator" (this process, which
        also holds the components of an in-process run) and each component served by a
        node ("structure", "fluid"), as the node reported it with its last answer. The
        fluid's dense boundary-element matrices are the only storage that grows as N^2
        (docs/design.md#performance).
    """

    status: str
    message: str
    steps: int
    rejected_steps: int
    mean_coupling_iterations: float
    wall_time: float
    final_time: float
    final_volume: float
    target_volume: float
    rejections: list[dict] = field(default_factory=list)
    restarts: list[dict] = field(default_factory=list)
    warnings: list[dict] = field(default_factory=list)
    adaptations: list[dict] = field(default_factory=list)
    peak_memory: dict[str, int] = field(default_factory=dict)


def memory_listing(peaks: dict[str, int]) -> str:
    """``RunSummary.peak_memory`` as text, e.g. "coordinator 180 MB, fluid 95 MB"."""
    return ", ".join(f"{name} {value / 1e6:.0f} MB" for name, value in peaks.items())
