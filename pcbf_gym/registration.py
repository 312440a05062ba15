"""Gymnasium registration of pcbf_gym's environments (no MuJoCo import needed).

``import pcbf_gym`` calls :func:`register_envs`; the environment modules load only when
an id is made. Every Go2Nav id, the legged one included, also has a
``vector_entry_point``: ``gym.make_vec(id, num_envs=N, device=...)`` (Gymnasium's
default mode when an id has one; or ``vectorization_mode="vector_entry_point"``) builds
the device-batched :class:`~pcbf_gym.vector.go2_nav_vec.Go2NavVecEnv`;
``vectorization_mode="sync"`` still gives N single envs.

| id | world |
| --- | --- |
| ``pcbf_gym/Go2Nav-v0`` | the paper's random worlds (a new one per episode) |
| ``pcbf_gym/Go2NavWall-v0`` | the ablation wall of boxes across the start-goal line |
| ``pcbf_gym/Go2NavEmpty-v0`` | an open field |
| ``pcbf_gym/Go2NavLegged-v0`` | the paper's worlds; the 12-joint Go2 on the packaged policy |
| ``pcbf_gym/Go2NavDynamic-v0`` | the paper's worlds, moving (``MotionConfig()``) |
| ``pcbf_gym/Go2NavDynamicLegged-v0`` | the same, with the legged Go2 |
| ``pcbf_gym/Go2NavDynamicCluttered-v0`` | cluttered worlds (7 + 9 obstacles, 0.9 m), moving |
| ``pcbf_gym/Go2Locomotion-v0`` | flat ground: the legged Go2 tracks velocity commands |
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

__all__ = [
    "CLUTTERED_PAPER_WORLDS",
    "ENV_IDS",
    "LOCOMOTION_ID",
    "MAX_EPISODE_STEPS",
    "VECTOR_ENTRY_POINT",
    "register_envs",
]

#: ``PaperWorldConfig`` overrides of the cluttered worlds (``configs/rl/rsl_ppo_cluttered.yaml``'s).
CLUTTERED_PAPER_WORLDS: dict = {"n_vertical": 7, "n_horizontal": 9, "min_gap": 0.9,
                                "name_prefix": "cluttered"}  # fmt: skip
#: Registered ids and the keyword arguments each passes to ``Go2NavEnv``.
ENV_IDS: dict[str, dict] = {
    "pcbf_gym/Go2Nav-v0": {"world": {"source": "paper"}},
    "pcbf_gym/Go2NavWall-v0": {"world": {"source": "wall"}},
    "pcbf_gym/Go2NavEmpty-v0": {"world": {"source": "empty"}},
    "pcbf_gym/Go2NavLegged-v0": {"world": {"source": "paper"}, "body": "legged"},
    "pcbf_gym/Go2NavDynamic-v0": {"world": {"source": "paper"}, "motion": {}},
    "pcbf_gym/Go2NavDynamicLegged-v0": {"world": {"source": "paper"}, "motion": {},
                                        "body": "legged"},
    "pcbf_gym/Go2NavDynamicCluttered-v0": {
        "world": {"source": "paper", "paper": CLUTTERED_PAPER_WORLDS}, "motion": {}},
}
#: The batched env of the navigation ids.
VECTOR_ENTRY_POINT = "pcbf_gym.vector.go2_nav_vec:Go2NavVecEnv"
#: The locomotion task's id (it truncates its own episodes after ``episode_time``).
LOCOMOTION_ID = "pcbf_gym/Go2Locomotion-v0"
#: 60 s at 10 Hz (``Go2NavConfig.max_episode_steps``; a test keeps them equal).
MAX_EPISODE_STEPS = 600


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` with Gymnasium (idempotent)."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id not in registry:
            register(
                id=env_id,
                entry_point="pcbf_gym.envs.go2_nav:Go2NavEnv",
                vector_entry_point=VECTOR_ENTRY_POINT,
                max_episode_steps=MAX_EPISODE_STEPS,
                kwargs=kwargs,
            )
    if LOCOMOTION_ID not in registry:
        register(id=LOCOMOTION_ID, entry_point="pcbf_gym.locomotion.env:Go2LocomotionEnv")
