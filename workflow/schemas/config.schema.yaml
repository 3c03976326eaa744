$schema: "http://json-schema.org/draft-07/schema#"
description: >-
  indoornav workflow configuration. Every key is documented in config/README.md; defaults
  below are filled in at start, unknown keys are rejected with the nearest valid spelling.
type: object
additionalProperties: false
properties:
  seed:
    type: integer
    minimum: 0
    default: 42
    description: Base seed; every stage derives its own seeds from it (area, shard, ...).
  areas:
    type: array
    items: {type: string, pattern: "^[A-Za-z0-9_.-]+$"}
    minItems: 1
    default: [Area_1, Area_2, Area_3]
    description: Areas to process (folder names of the scene source).
  scenes:
    type: object
    additionalProperties: false
    default: {}
    properties:
      source:
        type: string
        enum: [synthetic, s3dis, stanford2d3ds, rosmap, unlabelled, rgbd]
        default: synthetic
        description: Scene source of every area not listed in per_area.
      root:
        type: string
        default: resources/synthetic
        description: >-
          synthetic - where the generated S3DIS and 2D-3D-S files are written;
          s3dis - the folder holding Area_1 ... Area_6 (raw v1.2 or Aligned_Version).
      mesh_root:
        type: [string, "null"]
        default: null
        description: >-
          Folder holding the 2D-3D-S meshes (<mesh_root>/area_N/3d/semantic.obj) for real data;
          null for synthetic (written beside the points).
      unknown_classes:
        type: string
        enum: [clutter, error]
        default: clutter
        description: What an annotation file of an unknown class becomes (a warning and clutter, or an error).
      strict:
        type: boolean
        default: false
        description: >-
          s3dis - false repairs corrupt bytes inside fields and drops lines that do not parse, with a
          warning naming file and line; true makes both an error.
      per_area:
        type: object
        default: {}
        description: Per-area overrides {area - {source, root, mesh_root}}; sources can mix in one run.
        additionalProperties:
          type: object
          additionalProperties: false
          properties:
            source: {type: string, enum: [synthetic, s3dis, stanford2d3ds, rosmap, unlabelled, rgbd]}
            root: {type: string, description: "s3dis: the folder holding the area; stanford2d3ds: the semantic.obj; rosmap: the map yaml; unlabelled: the scan file; rgbd: the sequence folder"}
            mesh_root: {type: [string, "null"]}
            density: {type: number, exclusiveMinimum: 0, description: "stanford2d3ds / rosmap / unlabelled meshes: points per m^2 sampled on the mesh (the memory needed is estimated first)"}
            wall_height: {type: number, exclusiveMinimum: 0, description: "rosmap: height of the extruded walls and ceiling (m)"}
            reconstruct: {type: [string, "null"], enum: [poisson, ball_pivoting, null], description: "unlabelled point clouds: surface reconstruction for renders"}
            up: {type: string, description: "unlabelled / rgbd: up axis, auto or one of x, y, z, -x, -y, -z"}
            layout: {type: string, enum: [auto, scannet, 7scenes, tum], description: "rgbd: the sequence layout (auto picks by the files present)"}
            voxel: {type: number, exclusiveMinimum: 0, description: "rgbd: TSDF voxel size (m), default 0.03"}
            depth_trunc: {type: number, exclusiveMinimum: 0, description: "rgbd: depth beyond this (m) is ignored, default 6"}
      synthetic:
        type: object
        additionalProperties: false
        default: {}
        properties:
          density: {type: number, exclusiveMinimum: 0, default: 2000, description: Points per square metre of surface.}
          noise: {type: number, minimum: 0, default: 0.002, description: Std of the Gaussian noise along the surface normal (m).}
          width_range: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 2, maxItems: 2, default: [30.0, 60.0], description: Range of the floor's x extent (m).}
          depth_range: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 2, maxItems: 2, default: [20.0, 39.5], description: Range of the floor's y extent (m).}
          wall_thickness: {type: number, exclusiveMinimum: 0, default: 0.15}
          ceiling_height: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 2, maxItems: 2, default: [2.8, 3.2]}
          door_width: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 2, maxItems: 2, default: [0.9, 1.2]}
          door_height: {type: number, exclusiveMinimum: 0, default: 2.1}
          hallway_width: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 2, maxItems: 2, default: [1.8, 2.6]}
  robot:
    type: object
    additionalProperties: false
    default: {}
    properties:
      radius: {type: number, exclusiveMinimum: 0, default: 0.18, description: Robot disk radius (m).}
      height: {type: number, exclusiveMinimum: 0, default: 1.0, description: Robot height (m); the top of the obstacle band.}
      camera_height: {type: number, exclusiveMinimum: 0, default: 0.8, description: Camera height above the floor (m).}
  floorplan:
    type: object
    additionalProperties: false
    default: {}
    properties:
      resolution: {type: number, exclusiveMinimum: 0, default: 0.05, description: Metres per pixel.}
      floor_epsilon: {type: number, exclusiveMinimum: 0, default: 0.08, description: Bottom of the obstacle band above the floor (m).}
      min_points: {type: integer, minimum: 1, default: 3, description: Obstacle points a cell needs to be busy.}
      margin: {type: number, minimum: 0, default: 0.5, description: Border around the area's points (m).}
      ignored_classes:
        type: array
        items: {type: string, enum: [ceiling, floor, wall, beam, column, window, door, table, chair, sofa, bookcase, board, clutter]}
        default: [ceiling, floor, beam]
        description: Classes that never make a cell busy.
      max_cells: {type: integer, minimum: 1, default: 200000000, description: Largest raster allowed (checked before allocating).}
      hole_size: {type: number, minimum: 0, default: 1.5, description: "Unknown pockets enclosed within the floor (scan shadows, gaps of a sparse scan) up to this width (m) are free; 0 = off."}
      support_radius:
        oneOf: [{type: number, minimum: 0}, {type: string, enum: [auto]}]
        default: auto
        description: "Gaps between floor points (and between obstacle points) closed (m); auto = 1.5 / sqrt(floor points per m^2), at least half a cell."
      preview_scale: {type: integer, minimum: 1, default: 2, description: Pixels per cell in preview.png.}
  actions:
    type: object
    additionalProperties: false
    default: {}
    properties:
      forward_step: {type: number, exclusiveMinimum: 0, default: 0.25, description: Metres per MOVE_FORWARD.}
      turn_angle_deg: {type: number, exclusiveMinimum: 0, maximum: 180, default: 10.0, description: Degrees per TURN_LEFT / TURN_RIGHT.}
      success_distance: {type: number, exclusiveMinimum: 0, default: 0.2, description: STOP within this distance of the goal is a success (m).}
  trajectories:
    type: object
    default: {}
    additionalProperties: false
    properties:
      paths_per_area: {type: integer, minimum: 0, default: 40, description: Start/goal pairs per area, split over the shards.}
      n_shards: {type: integer, minimum: 1, default: 2, description: Jobs (shards) per area, each seeded from (seed, area, shard).}
      margin: {type: number, minimum: 0, default: 0.05, description: Added to robot.radius when inflating obstacles (m).}
      min_geodesic_m: {type: number, minimum: 0, default: 2.0, description: Shortest episode (geodesic m).}
      max_geodesic_m: {type: number, exclusiveMinimum: 0, default: 30.0, description: Longest episode (geodesic m).}
      straight_ratio: {type: number, minimum: 1, default: 1.1, description: Pairs with geodesic/euclidean below this are mostly rejected (Habitat).}
      replan_ratio: {type: number, minimum: 1, default: 1.3, description: Replan while planned length / geodesic is above this; a path still above it after max_attempts gets status too_long.}
      max_attempts: {type: integer, minimum: 1, default: 3, description: Planner runs per pair; the shortest is kept.}
      lookahead_m: {type: number, exclusiveMinimum: 0, default: 0.6, description: Carrot distance of the path follower.}
      door_radius_m: {type: number, minimum: 0, default: 0.5, description: A step is cross_doorway within this of a door pixel or a room change.}
      turn_in_place_min_steps: {type: integer, minimum: 1, default: 4, description: Consecutive turns mid-path labelled turn_in_place.}
      dense_spacing_m: {type: number, exclusiveMinimum: 0, default: 0.05, description: Point spacing of the dense continuous path.}
      preview_paths: {type: integer, minimum: 0, default: 6, description: Paths drawn on trajectories/<area>/preview.png.}
      planner: {type: string, default: RRTConnect, description: Any OMPL geometric planner (RRTConnect, RRTstar, PRM, ...).}
      guide: {type: string, enum: [geodesic, none], default: geodesic, description: "geodesic - the planner runs between waypoints of the shortest route, each blocked leg inside the route's corridor (the expert); none - the plain planner on the whole map (the paper's set-up)."}
      guide_spacing_m: {type: number, exclusiveMinimum: 0, default: 3.0, description: Waypoint spacing along the shortest route (guided planner).}
      guide_corridor_m: {type: number, exclusiveMinimum: 0, default: 1.0, description: Half-width of the route corridor the guided planner stays in (m).}
      time_limit_s: {type: number, exclusiveMinimum: 0, default: 60.0, description: Wall-clock safety limit per query (status timeout).}
      max_iterations: {type: integer, minimum: 1, default: 300000, description: Deterministic limit per query, all legs together (binds first; status iteration_limit).}
      range_m: {type: number, minimum: 0, default: 0.0, description: Planner step size (0 = OMPL default).}
      postprocess: {type: boolean, default: true, description: Shortcut, clearance elastic band, clearance-keeping shortcut.}
      preferred_clearance_m: {type: number, minimum: 0, default: 0.5, description: Clearance the path is pushed towards.}
      clearance_weight: {type: number, minimum: 0, default: 4.0, description: Strength of that push against path length (1/m).}
      band_spacing_m: {type: number, exclusiveMinimum: 0, default: 0.1, description: Point spacing of the elastic band.}
      band_iterations: {type: integer, minimum: 0, default: 80, description: Elastic-band iterations.}
  datasets:
    type: object
    description: Dataset variants (renders), each its own set of targets.
    default:
      rgbd64: {}
    additionalProperties:
      type: object
      additionalProperties: false
      properties:
        width: {type: integer, minimum: 1, default: 64, description: Image width (pixels).}
        height: {type: integer, minimum: 1, default: 64, description: Image height (pixels).}
        fov_deg: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 180, default: 90.0, description: Horizontal field of view.}
        modalities:
          type: array
          items: {type: string, enum: [rgb, depth, semantic, instance, room]}
          minItems: 1
          default: [rgb, depth, semantic]
        png_compression: {type: integer, minimum: 0, maximum: 9, default: 1, description: zlib level of the PNG export (results/exports/png).}
        keyframes:
          type: object
          additionalProperties: false
          default: {}
          properties:
            mode: {type: string, enum: [every_k, distance_angle], default: every_k}
            every_k: {type: integer, minimum: 1, default: 1}
            distance_m: {type: number, exclusiveMinimum: 0, default: 0.5}
            angle_deg: {type: number, exclusiveMinimum: 0, default: 30.0}
  default_datasets:
    type: array
    items: {type: string}
    default: [rgbd64]
    description: Dataset variants built by the default target (others only when asked for).
  models:
    type: object
    description: Model variants, each trained and evaluated on its own.
    default:
      cnn_gru: {}
    additionalProperties:
      type: object
      additionalProperties: false
      properties:
        type: {type: string, enum: [cnn_gru, map_gru], default: cnn_gru, description: "cnn_gru - depth CNN + point goal + previous action -> GRU; map_gru - egocentric occupancy / explored / goal / cost-to-go map from depth and pose at two scales -> CNN -> GRU (in the spirit of CMP)."}
        modalities: {type: array, items: {type: string, enum: [depth]}, minItems: 1, default: [depth], description: Image inputs (depth; the map of map_gru is built from depth).}
        use_depth: {type: boolean, default: false, description: "map_gru - also encode the depth frame."}
        condition: {type: [string, "null"], enum: [behavior, null], default: null, description: "behavior - the room-graph planner's behaviour command is an input and the demonstrations' goal is its local target (the next room's entry point); trained by BC, evaluated by the rooms rule."}
        target: {type: [string, "null"], enum: [goal, subgoal, null], default: null, description: "What the expert's labels aim at - goal (the point goal) or subgoal (the short-term goal of the map planner, map_gru only); null - subgoal for map_gru, goal for cnn_gru."}
        encoder_channels: {type: array, items: {type: integer, minimum: 1}, minItems: 1, default: [32, 64, 64], description: Depth CNN, one stride-2 convolution per entry.}
        map_encoder_channels: {type: array, items: {type: integer, minimum: 1}, minItems: 1, default: [32, 64, 64], description: Map CNN, one stride-2 convolution per entry.}
        hidden: {type: integer, minimum: 1, default: 128, description: Width of the embeddings and of the GRU state.}
        aux_weight: {type: number, minimum: 0, default: 0.2, description: Weight of the behaviour-prediction loss.}
        max_depth: {type: number, exclusiveMinimum: 0, default: 10.0, description: Depth clip (m); no hit counts as max_depth.}
        goal_scale: {type: number, exclusiveMinimum: 0, default: 5.0, description: Divisor of the goal distance input.}
        map:
          type: object
          additionalProperties: false
          default: {}
          description: The egocentric map of map_gru (and of the classical mapping agent).
          properties:
            cell_m: {type: number, exclusiveMinimum: 0, default: 0.1, description: Cell of the map built online (m).}
            scales: {type: array, items: {type: integer, minimum: 1}, minItems: 1, default: [1, 4], description: Crop cell = cell_m x scale (0.1 m and 0.4 m).}
            size: {type: integer, minimum: 8, default: 32, description: Crop side in cells.}
            canvas_margin_m: {type: number, minimum: 0, default: 14.0, description: "Map canvas around the start and goal (m; room goals - and the doors of the route)."}
            inflation_cost: {type: number, minimum: 0, default: 10.0, description: "Soft inflation - cells within the radius of a seen obstacle (not touching it) cost 1 + this per metre; 0 - hard inflation (bumps are always inflated hard)."}
            obstacle_min_z: {type: number, minimum: 0, default: 0.1, description: Depth points this high above the floor (up to robot.height) are obstacles.}
            replan_every: {type: integer, minimum: 1, default: 16, description: "Steps between cost-to-go updates while the map changes (at once when new obstacles block the route ahead, or after a collision)."}
  default_models:
    type: array
    items: {type: string}
    default: [cnn_gru]
    description: Model variants trained and evaluated by the default target.
  learning:
    type: object
    default: {}
    additionalProperties: false
    properties:
      train_areas: {type: array, items: {type: string}, default: [Area_1, Area_2], description: Areas whose renders train the policies.}
      test_areas: {type: array, items: {type: string}, default: [Area_3], description: Unseen areas of the closed-loop evaluation.}
      val_fraction: {type: number, minimum: 0, exclusiveMaximum: 1, default: 0.1, description: Training paths held out for validation (by path).}
      epochs: {type: integer, minimum: 1, default: 12}
      batch_size: {type: integer, minimum: 1, default: 128, description: Frames per batch (frame-level models of earlier versions).}
      batch_episodes: {type: integer, minimum: 1, default: 16, description: Episodes per batch of the recurrent policies.}
      bptt: {type: integer, minimum: 1, default: 32, description: Steps of truncated back-propagation through time.}
      action_weight_cap: {type: number, minimum: 1, default: 1.0, description: "Inverse-frequency weights of the expert actions, capped at this (1 - every step weighs alike)."}
      extra_synthetic_floors: {type: integer, minimum: 0, default: 0, description: "Seeded synthetic floors added to areas and learning.train_areas (the next free Area_<k> names)."}
      lr: {type: number, exclusiveMinimum: 0, default: 0.001}
      weight_decay: {type: number, minimum: 0, default: 0.00001}
      device: {type: string, pattern: "^(auto|cpu|cuda(:[0-9]+)?)$", default: auto, description: auto uses CUDA when available.}
      num_threads: {type: integer, minimum: 0, default: 0, description: Torch threads (0 - the scripts use 1, fastest here).}
      dagger:
        type: object
        additionalProperties: false
        default: {}
        properties:
          enabled: {type: boolean, default: false, description: Also train a DAgger policy from the BC one.}
          rounds: {type: integer, minimum: 1, default: 2}
          episodes_per_round: {type: integer, minimum: 1, default: 40}
          beta: {type: number, minimum: 0, maximum: 1, default: 0.5, description: In round r the expert acts with probability beta^(r+1).}
          epochs: {type: integer, minimum: 1, default: 4, description: Fine-tune epochs per round.}
          max_steps: {type: integer, minimum: 1, default: 300}
          min_geodesic_m: {type: number, minimum: 0, default: 1.0}
          from_scratch: {type: boolean, default: false, description: "Train a new policy on the aggregate every round (learning.epochs), as Ross et al.; false - fine-tune the previous round's (dagger.epochs)."}
  evaluation:
    type: object
    default: {}
    additionalProperties: false
    properties:
      episodes_per_area: {type: integer, minimum: 1, default: 30}
      max_steps: {type: integer, minimum: 1, default: 500}
      min_geodesic_m: {type: [number, "null"], default: null, description: null - trajectories.min_geodesic_m.}
      max_geodesic_m: {type: [number, "null"], default: null, description: null - trajectories.max_geodesic_m.}
      straight_ratio: {type: [number, "null"], default: null, description: null - trajectories.straight_ratio.}
      baselines:
        type: array
        items: {type: string, enum: [expert, mapping_agent, goal_follower, forward_only, random]}
        default: [expert, mapping_agent, goal_follower, forward_only, random]
      nthreads: {type: integer, minimum: 0, default: 0, description: Embree threads of the online renderer (0 - all).}
      figure_scale: {type: integer, minimum: 1, default: 2}
      collision_aware: {type: boolean, default: true, description: A learned policy does not repeat a forward move that just collided.}
      no_turn_back: {type: boolean, default: true, description: "A learned policy never undoes its last turn in place (a left right after a right): that is a return to the pose of two steps before, and a greedy policy that does it once can repeat it for the rest of the episode."}
      compare_plain: {type: boolean, default: false, description: "Also evaluate each network without the decoding rules (collision_aware, no_turn_back)."}
      compare_learned_stop: {type: boolean, default: true, description: "Also evaluate each recurrent network with its own STOP (<name>_learned_stop); the default STOP is the goal sensor's."}
      train_floors: {type: [array, "null"], items: {type: string}, default: null, description: "Training areas evaluated beside the test areas (null - the first of learning.train_areas)."}
      rooms:
        type: object
        additionalProperties: false
        default: {}
        description: "Room-goal episodes (go to conferenceRoom_2), the evaluate_rooms rule; in the default target when default_models is not empty."
        properties:
          enabled: {type: boolean, default: true}
          episodes_per_area: {type: integer, minimum: 1, default: 90, description: "Seeded room-goal episodes per area, as evenly as the room graph allows over 1, 2 and 3+ doors."}
          policies:
            type: [array, "null"]
            items: {type: string, pattern: "^[A-Za-z0-9_.-]+(\\+rooms)?$"}
            minItems: 1
            default: null
            description: "expert, mapping_agent or a model of models (sent to the goal room's point); with +rooms - driven by the room-graph planner. A behaviour-conditioned model needs +rooms. null - expert, mapping_agent+rooms, the default_models and every behaviour-conditioned model with +rooms."
