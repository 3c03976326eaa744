# The larger learning run, on top of config/config.yaml:
#   .venv/bin/snakemake --cores 2 --profile workflow/profiles/default --configfile config/learning.yaml
# Six training floors (Area_1, Area_2 and 4 more seeded synthetic floors), 60 expert paths per
# floor (360 paths, about 47k depth frames), depth-only renders (what the policies read), the
# mapping policy by behaviour cloning, and 100 evaluation episodes on the unseen Area_3
# and on the training floor Area_1 (the figures of config/README.md's learning section).
# About 52 minutes on 2 cores shared with another evaluation (room goals included); CUDA is used when present. More floors: raise
# learning.extra_synthetic_floors (each adds ~8k frames and a few minutes of training);
# add cnn_gru to default_models to train the recurrent depth policy too.
datasets:
  depth64:
    width: 64
    height: 64
    fov_deg: 90
    modalities: [depth]
    keyframes: {mode: every_k, every_k: 1}
default_datasets: [depth64]

trajectories:
  paths_per_area: 60
  n_shards: 2

models:
  map_gru:
    type: map_gru
  cnn_gru:
    type: cnn_gru
  behavior_gru:
    type: map_gru
    condition: behavior
default_models: [map_gru]

learning:
  train_areas: [Area_1, Area_2]
  test_areas: [Area_3]
  extra_synthetic_floors: 4
  epochs: 10
  # DAgger is off: on the default run it made the policy worse (0.83 -> 0.23 on Area_3; see
  # README). Turn it on to study it: {enabled: true, rounds: 2, episodes_per_round: 48, epochs: 2}
  dagger: {enabled: false}

evaluation:
  episodes_per_area: 100
  compare_learned_stop: false # reported by the default run; halves the evaluation here
  # room goals: the behaviour policy under the room-graph planner against map_gru sent to the
  # room's point (the classical agent's rows are the default run's)
  rooms: {episodes_per_area: 90, policies: [expert, map_gru, behavior_gru+rooms]}
