# The default run: three synthetic office floors, sized for a laptop (2 cores).
# Every key and its default: config/README.md. Unknown keys are rejected.
seed: 42
areas: [Area_1, Area_2, Area_3]

scenes:
  source: synthetic
  root: resources/synthetic
  synthetic:
    density: 2000 # points per m^2 of surface, as a dense scan
    noise: 0.002

robot:
  radius: 0.18
  height: 1.0
  camera_height: 0.8

floorplan:
  resolution: 0.05
  floor_epsilon: 0.08
  min_points: 3
  ignored_classes: [ceiling, floor, beam]

actions:
  forward_step: 0.25
  turn_angle_deg: 10.0
  success_distance: 0.2

# Dataset variants: each renders into results/renders/<name>/ and is its own target.
# default_datasets are built by `make run`; the others on request, e.g.
#   .venv/bin/snakemake --cores 2 results/renders/rgbd128/summary.json
datasets:
  rgbd64:
    width: 64
    height: 64
    fov_deg: 90
    modalities: [rgb, depth, semantic]
    keyframes: {mode: every_k, every_k: 1}
  rgbd128:
    width: 128
    height: 128
    fov_deg: 90
    modalities: [rgb, depth, semantic]
    keyframes: {mode: distance_angle, distance_m: 0.5, angle_deg: 30}
default_datasets: [rgbd64]

trajectories:
  paths_per_area: 40
  n_shards: 2
  planner: RRTConnect

# Policies: a CNN over depth + point goal + previous action (see config/README.md).
# Policies (config/README.md): map_gru builds an egocentric map from depth and pose online and
# plans on it (CMP / Active Neural SLAM style), a CNN + GRU picks the actions; cnn_gru is a
# recurrent depth policy. STOP is the goal sensor's (evaluation also reports each network's own).
models:
  map_gru:
    type: map_gru
  cnn_gru:
    type: cnn_gru
  # Room goals ("go to conferenceRoom_2"): map_gru with the room-graph planner's behaviour command
  # as an input, trained on the local targets of the labelled demonstrations (evaluate_rooms).
  behavior_gru:
    type: map_gru
    condition: behavior
default_models: [map_gru]

learning:
  train_areas: [Area_1, Area_2]
  test_areas: [Area_3] # never seen in training
  epochs: 12
  # DAgger retrains on the aggregate (fine-tuning the BC policy on it made it oscillate in place:
  # 0.83 -> 0.23 on Area_3); one round keeps the laptop run short. See config/README.md.
  dagger: {enabled: true, rounds: 1, episodes_per_round: 24, from_scratch: true}

evaluation:
  episodes_per_area: 30
  max_steps: 500
  # room goals ("go to conferenceRoom_2"), 30 per door count (1, 2, 3+); null policies: expert,
  # mapping_agent+rooms, the default models sent to the room's point, behavior_gru+rooms
  rooms: {episodes_per_area: 90, policies: null}
