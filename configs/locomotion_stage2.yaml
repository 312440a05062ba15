# Second stage of the shipped policy's training (docs/locomotion.md): the task of
# configs/locomotion.yaml as it was then, before the command acceleration limits.
# Every key optional.
max_lin_accel: 0.0      # commands jumped in training (the ramp came later)
max_yaw_accel: 0.0
