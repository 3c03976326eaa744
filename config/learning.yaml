# The larger learning run, on top of config/config.yaml:
#   .venv/bin/snakemake --cores 2 --profile workflow/profiles/default --configfile config/learning.yaml
# Eight training floors (Area_1, Area_2 and 6 more seeded synthetic floors), 120 expert paths per
# floor (about 960 paths, ~130k depth frames), depth-only renders (what the policies read), both
# recurrent policies, four DAgger rounds with a decaying expert mixture (beta^(r+1)), and 100
# evaluation episodes on the unseen Area_3 and on the training floor Area_1.
# Sized for about two hours on 2 cores (see config/README.md); CUDA is used when present.
datasets:
  depth64:
    width: 64
    height: 64
    fov_deg: 90
    modalities: [depth]
    keyframes: {mode: every_k, every_k: 1}
default_datasets: [depth64]

trajectories:
  paths_per_area: 120
  n_shards: 4

models:
  map_gru:
    type: map_gru
  cnn_gru:
    type: cnn_gru
default_models: [map_gru, cnn_gru]

learning:
  train_areas: [Area_1, Area_2]
  test_areas: [Area_3]
  extra_synthetic_floors: 6
  epochs: 10
  dagger: {enabled: true, rounds: 4, episodes_per_round: 64, epochs: 2, beta: 0.5, max_steps: 400}

evaluation:
  episodes_per_area: 100
