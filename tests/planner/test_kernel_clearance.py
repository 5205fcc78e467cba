"""The margins: chord margins against their closed form on straight flight, and margins that are
new objects, never changed in place."""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.planner.kernel.clearance import (
    ENERGY_KINK_MARGIN,
    Clearance,
    chord_margins,
    refresh_margins,
)
from rendezvous.planner.kernel.nominal import Nominal
from rendezvous.planner.kernel.problem import problem_data
from rendezvous.planner.scenario import load_scenario


def straight(configs, lateral: float = 0.0):  # noqa: ANN001, ANN201
    """Two UAVs 150 m apart flying north at 30 m/s, level, with a constant lateral control."""
    s = load_scenario(configs / "paper-v-j3cub.toml").first(2)
    p = problem_data(s, (0, 1))
    S = np.zeros((2, p.K1, 6))
    S[..., 0] = 30.0 * p.t
    S[1, :, 1] = 150.0
    S[..., 2], S[..., 3] = 500.0, 30.0
    U = np.zeros((2, p.K1, 3))
    U[..., 1] = lateral
    return p, Nominal(S, U, np.zeros(2))


def test_chord_margins_of_straight_flight_match_the_closed_form(configs):
    p, nom = straight(configs)
    assert p.n_obs and p.energy is not None
    obs, pairs, energy = chord_margins(p, nom)
    chord = 30.0 * p.h
    np.testing.assert_allclose(obs, np.broadcast_to(chord ** 2 / (8.0 * p.obs_radius), obs.shape))
    np.testing.assert_array_equal(pairs, 0.0)  # parallel at one speed: no relative motion
    np.testing.assert_allclose(energy, ENERGY_KINK_MARGIN)


def test_an_acceleration_bends_the_path_by_a_h2_over_8(configs):
    p, nom = straight(configs, lateral=1.0)
    obs, pairs, _ = chord_margins(p, nom)
    bend = 1.0 * p.h ** 2 / 8.0
    expected = (30.0 * p.h) ** 2 / (8.0 * p.obs_radius) + bend
    np.testing.assert_allclose(obs, np.broadcast_to(expected, obs.shape))
    np.testing.assert_allclose(pairs[:, :-1], 2 * bend)
    assert np.all(pairs[:, -1] == 0.0)  # at the rendezvous the formation sets the distance


def test_refresh_returns_new_margins_and_freezes_them_below_the_trust_threshold(configs):
    p, nom = straight(configs)
    start = Clearance.none(p)
    large = np.array([100.0, 100, 10, 1, 0.1, 0.1])
    first = refresh_margins(p, start, nom, large, freeze_trust=25.0)
    assert first is not start and first.chord_set and not start.chord_set
    assert np.all(start.obstacle_chord == 0.0)  # the input is left as it was
    np.testing.assert_allclose(first.obstacle, chord_margins(p, nom)[0])
    moved = Nominal(nom.states.copy(), nom.controls + np.array([0.0, 2.0, 0.0]), nom.formation)
    small = large / 10.0
    assert refresh_margins(p, first, moved, small, freeze_trust=25.0) is first  # frozen
    again = refresh_margins(p, first, moved, large, freeze_trust=25.0)
    assert np.all(again.obstacle_chord > first.obstacle_chord)  # follows the nominal again
    # before any chord margin was set, even a small trust region sets them
    assert refresh_margins(p, start, nom, small, freeze_trust=25.0).chord_set


def test_repairs_add_to_chords_in_a_new_object(configs):
    p, nom = straight(configs)
    c = refresh_margins(p, Clearance.none(p), nom, np.full(6, 100.0), 25.0)
    raised = c.with_repair(c.obstacle_repair + 2.0, c.pair_repair + 1.0, c.energy_repair + 0.1)
    np.testing.assert_allclose(raised.obstacle, c.obstacle + 2.0)
    np.testing.assert_allclose(raised.pair, c.pair + 1.0)
    np.testing.assert_allclose(raised.energy, c.energy + 0.1)
    assert np.all(c.obstacle_repair == 0.0)
    with pytest.raises(AttributeError):
        c.obstacle_repair = raised.obstacle_repair  # frozen
