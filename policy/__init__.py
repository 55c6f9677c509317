"""Shape-adaptive assist-as-needed policy: pure numerics (numpy, scipy, scikit-learn).

The therapy loop calls :func:`update_policy` between iterations and
:func:`reference_from_desired` for iteration 0.  The building blocks (GMM/GMR, KMP, via-points,
PLS skill model, metrics) are importable for reuse.  This package imports nothing else of the
project and never mujoco, viser, fastapi or pydantic.
"""

from policy.config import (
    AccumulationBound,
    GMMConfig,
    KMPConfig,
    PLSConfig,
    PolicyConfig,
    ReferenceBounds,
    ViaPointConfig,
)
from policy.data import Demonstration, Reference, TaskSpec, ViaPoint
from policy.errors import InsufficientDataError, PolicyError, ReferenceRejected
from policy.events import Correction, ForceEvent, detect_force_events, merge_events
from policy.gmm import GMMParams, fit_gmm
from policy.gmr import gmr
from policy.kmp import KMPDatabase, KMPModel, fit_kmp
from policy.metrics import EpisodeMetrics, IterationMetrics, aggregate_metrics, episode_metrics
from policy.reference import ReferenceCheck, reference_from_desired, validate_reference
from policy.resample import resample_demonstrations, time_grid
from policy.skill import SkillModel, fit_skill_model
from policy.slots import SkillSample
from policy.sparc import planar_speed, sparc, speed_from_positions
from policy.update import PolicyUpdate, UpdateDiagnostics, update_policy

__all__ = [
    "AccumulationBound",
    "Correction",
    "Demonstration",
    "EpisodeMetrics",
    "ForceEvent",
    "GMMConfig",
    "GMMParams",
    "InsufficientDataError",
    "IterationMetrics",
    "KMPConfig",
    "KMPDatabase",
    "KMPModel",
    "PLSConfig",
    "PolicyConfig",
    "PolicyError",
    "PolicyUpdate",
    "Reference",
    "ReferenceBounds",
    "ReferenceCheck",
    "ReferenceRejected",
    "SkillModel",
    "SkillSample",
    "TaskSpec",
    "UpdateDiagnostics",
    "ViaPoint",
    "ViaPointConfig",
    "aggregate_metrics",
    "detect_force_events",
    "episode_metrics",
    "fit_gmm",
    "fit_kmp",
    "fit_skill_model",
    "gmr",
    "merge_events",
    "planar_speed",
    "reference_from_desired",
    "resample_demonstrations",
    "sparc",
    "speed_from_positions",
    "time_grid",
    "update_policy",
    "validate_reference",
]
