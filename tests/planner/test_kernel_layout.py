"""The variable layout: every block in its own place, covering z exactly, and the scaling."""

from __future__ import annotations

import numpy as np
import pytest
from rendezvous.planner.kernel.layout import FORMATION_SCALE, STATE_SCALE, make_layout
from rendezvous.planner.kernel.nominal import Nominal
from rendezvous.planner.kernel.problem import problem_data
from rendezvous.planner.scenario import load_scenario


@pytest.mark.parametrize("objective", ["l2", "energy"])
@pytest.mark.parametrize("soft", [False, True])
@pytest.mark.parametrize("name", ["paper-v", "paper-v-j3cub"])
def test_blocks_are_disjoint_and_cover_the_vector(configs, objective, soft, name):
    s = load_scenario(configs / f"{name}.toml").first(3)
    p = problem_data(s, (0, 1, 2))
    L = make_layout(p, objective, soft)
    blocks = {"iS": (3, p.K1, 6), "iU": (3, p.K1, 3), "iF": (2,), "iT": (3, p.K1),
              "iVp": (3, p.K, 6), "iVm": (3, p.K, 6), "iEo": (3, p.K, p.n_obs), "iEp": (3, p.K),
              "iEe": (3, p.K1, 2)}
    present = {"iS", "iU", "iF"} | ({"iT"} if objective == "l2" else set())
    if soft:
        present |= {"iVp", "iVm", "iEo", "iEp"} | ({"iEe"} if p.energy is not None else set())
    for name_, shape in blocks.items():
        idx = getattr(L, name_)
        assert (idx is not None) == (name_ in present), name_
        if idx is not None:
            assert idx.shape == shape, name_
    every = np.concatenate([getattr(L, b).ravel() for b in present])
    np.testing.assert_array_equal(np.sort(every), np.arange(L.nz))


def test_pack_and_unpack_scale_and_round_trip(configs):
    s = load_scenario(configs / "paper-v.toml").first(2)
    p = problem_data(s, (0, 1))
    L = make_layout(p, "l2", False)
    rng = np.random.default_rng(3)
    nom = Nominal(rng.normal(size=(2, p.K1, 6)) * STATE_SCALE, rng.normal(size=(2, p.K1, 3)),
                  np.array([2500.0, 1800.0]))
    z = L.pack(nom)
    np.testing.assert_allclose(z[L.iS], nom.states / STATE_SCALE)
    np.testing.assert_allclose(z[L.iF], nom.formation / FORMATION_SCALE)
    np.testing.assert_array_equal(z[L.iT], 0.0)
    back = L.unpack(z)
    np.testing.assert_allclose(back.states, nom.states)
    np.testing.assert_allclose(back.controls, nom.controls)
    np.testing.assert_allclose(back.formation, nom.formation)
