"""Small shared utilities.

- :mod:`~pcbf_gym.utils.checks`: argument and config-field validation.
- :mod:`~pcbf_gym.utils.frames`: planar frames, ``wrap_angle``, ``path_length``.
- :mod:`~pcbf_gym.utils.optional`: optional dependencies that name their extra.
- :mod:`~pcbf_gym.utils.warp_init`: Warp's runtime, started quietly.
- :mod:`~pcbf_gym.utils.logs`: the command-line scripts' logging set-up.
- :mod:`~pcbf_gym.utils.bench`: timing and tables for the benchmark scripts.
"""
