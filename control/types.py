"""Array and vocabulary types shared by control/ and everything that imports it (pure data:
no mujoco). One definition each; import them, never respell them."""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from control.errors import ConfigError

FloatArray = NDArray[np.float64]
#: The patient-side treatments of the paper: the proposed policy (Sec. IV), its two baselines
#: (Sec. V-B) and the PLS-reproduced policy of Stage 2 (Sec. IV-D).
Method = Literal["proposed", "baseline1", "baseline2", "reproduced"]
METHODS: tuple[Method, ...] = ("proposed", "baseline1", "baseline2", "reproduced")
#: Methods in which the therapist acts: via-points (proposed) or force transmission (baseline 2).
THERAPIST_METHODS: tuple[Method, ...] = ("proposed", "baseline2")
#: The two sites of the testbed; each has one Panda arm and one human.
Side = Literal["patient", "therapist"]
SIDES: tuple[Side, Side] = ("patient", "therapist")
#: The Panda's home joint configuration, one arm [rad] (models/scene.xml's ``home`` keyframe).
HOME_Q: tuple[float, ...] = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)


def as_method(name: str) -> Method:
    """``name`` as a :data:`Method` (e.g. a string from the database or the command line)."""
    for method in METHODS:
        if name == method:
            return method
    raise ConfigError(f"unknown method {name!r}; known: {', '.join(METHODS)}")
