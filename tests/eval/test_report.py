import imageio.v2 as imageio

from dearllava.eval.episode import EpisodeConfig, ObservationSource, run_episode
from dearllava.eval.planners import OraclePlanner
from dearllava.eval.report import write_episode_gif
from dearllava.geometry.camera import IPLANNER_SIM_CAMERA
from dearllava.sim.robot import PointRobotConfig


def test_episode_gif_has_one_frame_per_plan(tmp_path, small_env):
    cfg = EpisodeConfig(replan_distance=1.0)
    obs = ObservationSource(small_env, cfg, camera=IPLANNER_SIM_CAMERA.resized(96, 54))
    r = run_episode(small_env, (1.5, 1.5, 0.0), (4.5, 1.5, 0.0), OraclePlanner(), PointRobotConfig(), cfg,
                    observations=obs, record_frames=True)
    assert r.reason == "success" and len(r.frames) == r.num_plans >= 2
    frame = r.frames[0][0]
    assert frame.depth.shape == (54, 96) and (frame.depth > 0).any()
    path = write_episode_gif(small_env, r, tmp_path / "ep.gif")
    frames = imageio.mimread(path)
    assert len(frames) == r.num_plans and frames[0].shape[2] in (3, 4)
