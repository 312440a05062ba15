# First stage of the shipped policy's training (docs/locomotion.md): the task of
# configs/locomotion.yaml with legged_gym's broader tracking reward. Every key optional.
reward:
  tracking_sigma: 0.25
max_lin_accel: 0.0      # commands jumped in training (the ramp came later)
max_yaw_accel: 0.0
