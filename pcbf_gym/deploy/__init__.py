"""The runtime between a real LiDAR, the safety filter and a real robot.

- :mod:`pcbf_gym.deploy.policy_meta`: what an exported policy's ONNX model says about
  itself (observation layout, action scaling, source).
- :mod:`pcbf_gym.deploy.onnx_export`: SB3 and rsl_rl policies to ONNX, normaliser
  folded in (needs PyTorch: the ``deploy`` extra).
- :mod:`pcbf_gym.deploy.policy_stage`: a goal and a sensor-frame cloud to a command
  through an exported policy (onnxruntime).

Nothing is imported here: each module needs its own extra.
"""
