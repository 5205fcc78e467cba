"""Planner fixtures: a scenario cut with its assignment, transcription and Dubins initial guess."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from rendezvous.planner.assignment import assign
from rendezvous.planner.guess import initial_guess
from rendezvous.planner.lowlevel import course_turns
from rendezvous.planner.scenario import Scenario, load_scenario
from rendezvous.planner.transcription import Nominal, Transcription, TranscriptionOptions

Case = tuple[Scenario, Transcription, Nominal]


@pytest.fixture
def case(configs: Path) -> Callable[..., Case]:
    """case(name="paper-v", n=None, **transcription_options) -> (scenario, transcription, guess)."""

    def make(name: str = "paper-v", n: int | None = None, **options: object) -> Case:
        s = load_scenario(configs / f"{name}.toml")
        if n is not None:
            s = s.first(n)
        a = assign(s)
        g = initial_guess(s, a)
        S = np.array([t.states for t in g])
        U = np.array([t.controls for t in g])
        tr = Transcription(s, a.points, TranscriptionOptions(**options),
                           course_turns(S, s.final.course))
        return s, tr, Nominal(S, U, np.array(s.zone.center, dtype=float))

    return make
