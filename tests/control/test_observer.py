"""The momentum observer's deferred arithmetic equals what the 1 kHz loop would compute."""

from __future__ import annotations

import mujoco
import numpy as np

from control.config import PlantConfig
from control.observer import InertiaProducts
from control.rig import Rig


def test_inertia_products_of_many_rows_equal_mj_mulm_bit_for_bit() -> None:
    rig = Rig.load(PlantConfig())
    model, data = rig.model, rig.data
    rng = np.random.default_rng(0)
    inertia = rng.standard_normal((200, model.nM))  # any stored lower triangle will do
    vectors = rng.standard_normal((200, model.nv)) * 10.0 ** rng.integers(-6, 3, (200, 1))
    expected = np.empty_like(vectors)
    for t in range(len(vectors)):
        data.M[:] = inertia[t]
        mujoco.mj_mulM(model, data, expected[t], vectors[t])
    assert np.array_equal(InertiaProducts(model)(inertia, vectors), expected)
