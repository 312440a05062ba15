# Third stage of the shipped policy's training (docs/locomotion.md): the task of
# configs/locomotion.yaml with commands that change twice as often (the falls came in
# the first second after a large command reversal) and more slow commands (the
# navigation filter asks for them near obstacles). Every key optional.
max_lin_accel: 0.0      # commands jumped in training (the ramp came later)
max_yaw_accel: 0.0
command:
  resample_time: 2.5    # s
  slow_prob: 0.2        # of the non-zero commands, drawn from the ranges x slow_scale
  slow_scale: 0.25
