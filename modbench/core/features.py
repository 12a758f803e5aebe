"""The canonical feature layout and the canonical action shared by every adapter.

Every adapter maps its simulator's observation into named features taken from one list
(Fetch's 25-dim layout is the reference) and accepts the same 4-dim action, so that a module
trained in one simulator can initialize a module in another.

Positions are in metres and velocities in metres per control step, in axes aligned with the
robot base. A task's ``observation`` vector holds the features it provides, in canonical order.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from modbench.core.errors import SpecError


@dataclass(frozen=True)
class Feature:
    name: str
    size: int
    meaning: str


CANONICAL_FEATURES: tuple[Feature, ...] = (
    Feature("ee_pos", 3, "end-effector (gripper centre) position"),
    Feature("object_pos", 3, "object position"),
    Feature("object_rel_pos", 3, "object position minus end-effector position"),
    Feature("gripper_state", 2, "finger joint positions"),
    Feature("object_rot", 3, "object orientation, Euler angles"),
    Feature("object_velp", 3, "object linear velocity relative to the end-effector"),
    Feature("object_velr", 3, "object angular velocity"),
    Feature("ee_velp", 3, "end-effector linear velocity"),
    Feature("gripper_vel", 2, "finger joint velocities"),
)
FEATURES_BY_NAME: dict[str, Feature] = {f.name: f for f in CANONICAL_FEATURES}
CANONICAL_ORDER: dict[str, int] = {f.name: i for i, f in enumerate(CANONICAL_FEATURES)}

#: The canonical action: end-effector displacement x, y, z and gripper command, each in [-1, 1].
ACTION_DIM = 4
ACTION_LOW = -1.0
ACTION_HIGH = 1.0
ACTION_MEANING = ("dx", "dy", "dz", "gripper")


def check_feature_names(names: tuple[str, ...], where: str) -> None:
    """Raise ``SpecError`` unless ``names`` are known canonical features in canonical order."""
    unknown = [n for n in names if n not in FEATURES_BY_NAME]
    if unknown:
        raise SpecError(f"{where}: unknown feature(s) {unknown}; known: {list(FEATURES_BY_NAME)}")
    if len(set(names)) != len(names):
        raise SpecError(f"{where}: repeated feature in {list(names)}")
    ranks = [CANONICAL_ORDER[n] for n in names]
    if ranks != sorted(ranks):
        ordered = sorted(names, key=CANONICAL_ORDER.__getitem__)
        raise SpecError(f"{where}: features must be in canonical order: {ordered}")


@dataclass(frozen=True)
class FeatureLayout:
    """Where each named feature lies in an observation vector made of ``features``."""

    features: tuple[str, ...]

    def __post_init__(self) -> None:
        check_feature_names(self.features, "feature layout")

    @property
    def size(self) -> int:
        return sum(FEATURES_BY_NAME[n].size for n in self.features)

    def slice(self, name: str) -> slice:
        start = 0
        for n in self.features:
            size = FEATURES_BY_NAME[n].size
            if n == name:
                return slice(start, start + size)
            start += size
        raise SpecError(f"feature {name!r} is not in this layout {list(self.features)}")

    def indices(self, names: tuple[str, ...]) -> np.ndarray:
        """Column indices, in the order given, of the features ``names``."""
        parts = [np.arange(self.slice(n).start, self.slice(n).stop) for n in names]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)

    def get(self, observation: np.ndarray, name: str) -> np.ndarray:
        """The feature ``name`` of ``observation`` (shape ``(..., size)`` -> ``(..., k)``)."""
        return observation[..., self.slice(name)]


#: Every canonical feature in canonical order (25 numbers): the input of a learner that observes
#: any task (the transfer baselines), a task's features in their columns and zeros elsewhere.
CANONICAL_LAYOUT = FeatureLayout(tuple(f.name for f in CANONICAL_FEATURES))


def embed_canonical(observation: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """``(..., obs_dim) -> (..., 25)``: ``observation`` in the canonical ``columns`` (its features'
    ``CANONICAL_LAYOUT.indices``), zeros elsewhere."""
    out = np.zeros((*observation.shape[:-1], CANONICAL_LAYOUT.size), dtype=np.float32)
    out[..., columns] = observation
    return out


#: The canonical frame's anchor: the centre of Fetch's object-spawn region on its table surface
#: (Fetch's initial gripper x, y; its table top z). Fetch's world frame is the canonical frame.
CANONICAL_TABLE_ANCHOR = (1.346, 0.749, 0.400)


@dataclass(frozen=True)
class CanonicalFrame:
    """A simulator's world frame -> the canonical frame: a rotation, then a translation.

    ``rotation`` (3x3, row-major) turns the simulator's axes into the robot-base-aligned canonical
    axes (x forward from the robot base, y to its left, z up); ``anchor`` is the simulator's point
    (centre of its object-spawn region on the table surface) that lands on
    ``CANONICAL_TABLE_ANCHOR``. Distances are preserved, so goal thresholds carry over unchanged;
    sharing a workspace location lets a module trained in one simulator see familiar positions in
    another.
    """

    rotation: tuple[tuple[float, float, float], ...]
    anchor: tuple[float, float, float]
    matrix: np.ndarray = field(init=False, repr=False, compare=False)
    shift: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, dtype=np.float64)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3)) or np.linalg.det(r) < 0:
            raise SpecError(f"canonical frame: rotation must be a proper 3x3 rotation, got {self.rotation}")
        object.__setattr__(self, "matrix", r)
        object.__setattr__(self, "shift", np.asarray(CANONICAL_TABLE_ANCHOR) - r @ np.asarray(self.anchor))

    def position(self, p: np.ndarray) -> np.ndarray:
        """Simulator positions ``(..., 3)`` -> canonical positions ``(..., 3)``."""
        return np.asarray(p @ self.matrix.T + self.shift)

    def vector(self, v: np.ndarray) -> np.ndarray:
        """Simulator displacements or angular velocities ``(..., 3)`` -> canonical ``(..., 3)``."""
        return np.asarray(v @ self.matrix.T)

    def to_simulator(self, v: np.ndarray) -> np.ndarray:
        """Canonical displacements ``(..., 3)`` (the action's x, y, z) -> simulator axes."""
        return np.asarray(v @ self.matrix)
