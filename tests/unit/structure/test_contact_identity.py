"""Contact on with no pair within dhat changes nothing: the paper's case (Stokes flow, three
components in one process) gives the same /steps bit for bit as with contact off."""

import numpy as np

from coordinator.run.compose import run_components
from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene


def _steps(*overrides: str) -> list[dict]:
    recorder = MemoryRecorder()
    run_components(load_scene(None, ["run.t_end=30", *overrides]), True, recorder, None)
    return recorder.steps


def test_contact_with_no_pair_within_dhat_is_bit_identical_on_the_paper_case():
    off = _steps()
    on = _steps("contact.enabled=true", "contact.dhat=0.01")
    assert len(off) == len(on) > 60
    for before, after in zip(off, on, strict=True):
        for name in before:
            if name != "wall_time":
                assert np.array_equal(before[name], after[name], equal_nan=True), name
