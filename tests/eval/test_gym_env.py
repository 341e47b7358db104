import numpy as np
from eval_world_data import EPISODES
from gymnasium.utils.env_checker import check_env

from dearllava.eval.gym_env import NavigationEnv
from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
from dearllava.sim.robot import HunterSEConfig

CAMERA = IPLANNER_SIM_CAMERA.resized(64, 36)


def test_gymnasium_env_checker_trajectory_mode(small_env):
    env = NavigationEnv(small_env, EPISODES, camera=CAMERA)
    check_env(env, skip_render_check=True)


def test_gymnasium_env_checker_velocity_mode_hunter(small_env):
    env = NavigationEnv(small_env, EPISODES, robot=HunterSEConfig(), action_mode="velocity", camera=CAMERA, rgb=False)
    check_env(env, skip_render_check=True)


def test_progress_reward_and_termination(small_env):
    env = NavigationEnv(small_env, [EPISODES[0]], camera=CAMERA)
    obs, info = env.reset(seed=0)
    assert obs["depth"].shape == (36, 64) and obs["rgb"].shape == (36, 64, 3)
    assert np.allclose(obs["goal"], [9.0, 0.0, 0.0], atol=1e-5)  # goal 9 m straight ahead (base frame)
    # drive straight at the goal: positive progress until the block is hit
    total, terminated, steps = 0.0, False, 0
    while not terminated and steps < 200:
        goal = obs["goal"]
        keypoints = np.linspace(0, 1, 6)[1:, None] * goal[None]
        obs, reward, terminated, _, info = env.step(keypoints.astype(np.float32))
        total += reward
        steps += 1
    assert terminated and info["collision"] and not info["success"]
    assert reward < -5  # collision penalty
