"""Stable-Baselines3's env checker on a task: shared by the simulator test files."""

import warnings

from modbench.core.registry import make_task


def assert_sb3_checks_pass(task: str) -> None:
    """SB3's ``check_env`` raises nothing and warns nothing, and the task has what SB3's HER replay
    buffer reads: the goal dict and the canonical action in [-1, 1]. SB3 checks ``compute_reward``
    on the object it is given and Gymnasium 1.x wrappers do not forward it, so, as for the raw
    gymnasium-robotics envs, the check runs on the unwrapped env."""
    from stable_baselines3.common.env_checker import check_env

    env = make_task(task).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)  # raises on what SB3 cannot use, warns on what it would mishandle
    assert [str(w.message) for w in caught if issubclass(w.category, UserWarning)] == []
    assert set(env.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    action = env.action_space
    assert action.shape == (4,) and (action.low == -1).all() and (action.high == 1).all()
