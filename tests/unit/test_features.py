import numpy as np
import pytest

from modbench.core.errors import SpecError
from modbench.core.features import CANONICAL_FEATURES, FeatureLayout


def test_full_layout_is_fetchs_25_dims():
    layout = FeatureLayout(tuple(f.name for f in CANONICAL_FEATURES))
    assert layout.size == 25
    assert layout.slice("ee_pos") == slice(0, 3)
    assert layout.slice("gripper_state") == slice(9, 11)
    assert layout.slice("gripper_vel") == slice(23, 25)


def test_subset_layout_and_indices():
    layout = FeatureLayout(("ee_pos", "gripper_state", "ee_velp", "gripper_vel"))
    assert layout.size == 10
    assert layout.slice("ee_velp") == slice(5, 8)
    np.testing.assert_array_equal(layout.indices(("ee_pos", "ee_velp")), [0, 1, 2, 5, 6, 7])
    obs = np.arange(20.0).reshape(2, 10)
    np.testing.assert_array_equal(layout.get(obs, "gripper_state"), [[3, 4], [13, 14]])


def test_layout_rejects_unknown_and_unordered_features():
    with pytest.raises(SpecError, match="unknown feature"):
        FeatureLayout(("ee_pos", "joint_angles"))
    with pytest.raises(SpecError, match="canonical order"):
        FeatureLayout(("ee_velp", "ee_pos"))
    with pytest.raises(SpecError, match="not in this layout"):
        FeatureLayout(("ee_pos",)).slice("object_pos")
