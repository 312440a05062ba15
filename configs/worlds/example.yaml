# Example hand-made worlds for pcbf_gym.worlds.load_worlds_yaml.
# Units: metres and radians, world frame W (z up). Every world key is optional
# (defaults: start [0, 0, 0], goal [5, 0], bounds [-6, 6, -6, 6], name "world",
# seed null). Obstacles: `type: box` (center, half_size, optional height, yaw, label)
# or `type: cylinder` (center, radius, optional height, label). Unknown keys are errors.
- name: corridor
  start: [0.0, 0.0, 0.0]      # x, y, yaw
  goal: [5.0, 0.0]
  bounds: [-1.0, 6.0, -3.0, 3.0]
  obstacles:
    - {type: box, center: [2.5, 1.2], half_size: [1.5, 0.2], label: wall_left}
    - {type: box, center: [2.5, -1.2], half_size: [1.5, 0.2], label: wall_right}
    - {type: cylinder, center: [3.0, 0.3], radius: 0.25, label: post}
- name: slalom
  start: [-4.0, 0.0, 0.0]
  goal: [4.0, 0.0]
  bounds: [-5.0, 5.0, -3.0, 3.0]
  obstacles:
    - {type: cylinder, center: [-2.0, 0.4], radius: 0.4}
    - {type: box, center: [0.0, -0.4], half_size: [0.3, 0.6], yaw: 0.5236}
    - {type: cylinder, center: [2.0, 0.4], radius: 0.4, height: 1.5}
