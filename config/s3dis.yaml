# The real Stanford 2D-3D-S / S3DIS data. Point scenes.root at your Stanford3dDataset_v1.2
# folder (the raw version: it is in the mesh frame; the Aligned_Version rotates each room on
# its own and its rooms do not fit together into one floor) and scenes.mesh_root at the
# folder holding the 2D-3D-S areas (area_1/3d/semantic.obj, ...), then:
#   .venv/bin/snakemake --cores 8 --configfile config/s3dis.yaml
# The split follows Cognitive Mapping and Planning (Gupta et al. 2017): train on areas 1, 5
# and 6, test on area 4. Area_5 alone has ~79 M points: give ingest_points 8 GB.
seed: 42
areas: [Area_1, Area_4, Area_5, Area_6]

scenes:
  source: s3dis
  root: /data/Stanford3dDataset_v1.2
  mesh_root: /data/2D-3D-S
  unknown_classes: clutter

robot:
  radius: 0.18
  height: 1.0
  camera_height: 0.8

floorplan:
  resolution: 0.05
  floor_epsilon: 0.08
  min_points: 5 # real scans are noisier than the synthetic floor

trajectories:
  paths_per_area: 400
  n_shards: 8

learning:
  train_areas: [Area_1, Area_5, Area_6]
  test_areas: [Area_4]
