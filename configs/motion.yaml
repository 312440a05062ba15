# Moving obstacles (pcbf_gym.worlds.motion.MotionConfig): its defaults, those of
# pcbf_gym/Go2NavDynamic-v0. Every range is drawn per world, from the world's seed. Load with
#   pcbf_gym.config.load_yaml(MotionConfig, "configs/motion.yaml")
# or give it as Go2NavConfig's `motion` section (gym.make(..., motion={...})).
moving_share: [0.4, 0.6]    # share of the world's obstacles that move
models: [bounce, waypoints, circle]   # what a moving obstacle draws from
speed: [0.2, 0.6]           # m/s, in (0, 3]
n_waypoints: [2, 4]         # waypoints of a loop, in [2, 8]
waypoint_radius: 2.0        # m, waypoints within this of the obstacle's centre (per axis)
circle_radius: [0.5, 1.5]   # m
crowd: [2, 4]               # pedestrians added (social force), in [0, 32]
crowd_radius: 0.3           # m
crowd_height: 1.7           # m
crowd_goals: 4              # goals each pedestrian cycles through, in [1, 8]
crowd_clearance: 1.0        # m, start gap to obstacles, pedestrians, start and goal
social:
  tau: 0.5                  # s, relaxation to the desired velocity
  strength: 2.0             # m/s^2, obstacle and wall repulsion
  range: 0.3                # m, its decay length
  robot_strength: 3.0       # m/s^2, the robot's repulsion (0: ignored)
  robot_radius: 0.45        # m
  max_speed_factor: 1.3     # speed cap / desired speed
  goal_radius: 0.5          # m
seed: 0                     # mixed with each world's seed
max_retries: 100
