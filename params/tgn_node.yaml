# tgn_node parameters (ros2 run tgn_ros tgn_node --ros-args --params-file params/tgn_node.yaml).
# Every parameter is declared in tgn_ros/ros/node_params.py (PARAMS) with the same default and a description.
# The graph, history and velocity-source parameters (commented out below: max_light_age, max_track_age,
# use_input_velocity, element_actor_radius, ego_radius, max_actors) default to the model's own values
# (its metadata; the values shown are the shipped model's); a value set here or with -p overrides the
# model's, with a start-up warning naming both.
/**:
  ros__parameters:
    # TorchScript model from `tgn export`; "" = the shipped tgn_ros/data/model.pt
    model_path: ""
    # auto: ONNX Runtime when the model runs on the CPU and an ONNX file of the same model (equal
    # meta.json) lies beside model_path (model.pt -> model.onnx; the shipped model has one), else
    # TorchScript | torchscript | onnx: ONNX Runtime runs model_path if it ends in .onnx, else the .onnx
    # beside it (made by `tgn export MODEL --format onnx --out model.onnx`)
    inference_backend: auto
    # where the TorchScript model runs: cpu | cuda | cuda:N (CUDA build of torch and a GPU, else the node
    # stops at start-up) | auto (the first GPU if torch sees one, else cpu); onnx: cpu only
    device: cpu
    # tgn_map file (.json / .json.gz), or a Lanelet2 map (.osm, as Autoware's lanelet2_map.osm): converted at
    # start-up and cached (map_cache_dir), so later starts load the cached tgn_map; "" = the shipped
    # tgn_ros/data/demo_map.json.gz
    map_path: ""
    # a .osm map_path's lat/lon are projected (map_projection) around this origin (deg); both 0.0 = not set:
    # the map's local_x / local_y tags (Autoware maps), and a map without them stops the node at start-up
    map_origin_lat: 0.0
    map_origin_lon: 0.0
    # local_cartesian (lanelet2's LocalCartesianProjector) | utm (metres from the origin's UTM coordinates)
    map_projection: local_cartesian
    # folder of the converted .osm maps (keyed by the file's content hash and the projection settings);
    # "" = next to the .osm when its folder is writable, else $XDG_CACHE_HOME/tgn_ros (~/.cache/tgn_ros)
    map_cache_dir: ""
    # frame of every input and output (no tf2: inputs in other frames are dropped with a warning)
    fixed_frame: map
    # prediction cycles per second on the node clock (use_sim_time: true follows /clock);
    # cycle_trigger objects: the most cycles per second
    rate_hz: 2.0
    # timer: a cycle every 1 / rate_hz s, stamped with the node clock at its start |
    # objects: a cycle when an objects message arrives, stamped with that message's stamp (the outputs
    # refer to the newest input), at most rate_hz per second: a message stamped less than 1 / rate_hz
    # (less 5 %) after the last cycle's stamp starts none (10 Hz inputs at 2 Hz: every fifth starts one)
    cycle_trigger: timer
    # seconds after which a light state counts as UNKNOWN (the model then infers it); default: the model's
    # max_light_age: 1.0
    # seconds without an observation before a track expires; default: the model's
    # max_track_age: 1.0
    # use the tracker's velocity where the objects input carries one (odometry, autoware); false =
    # estimate every velocity from the positions, as the shipped model's training data does; default: the model's
    # use_input_velocity: false
    # track id of the self-driving vehicle (centre of the ego_radius filter): a track of ~/input/objects, or
    # the id given to the observations of ~/input/ego_odometry (the ego's nav_msgs/Odometry); "" = none
    ego_id: ""
    # history depth of the input subscriptions (50: 2.5 s of a 20 Hz input while a cycle holds the executor)
    qos_depth: 50
    # input subscription reliability: best_effort (matches RELIABLE and BEST_EFFORT publishers) | reliable
    qos_reliability: best_effort
    # history depth of the output publishers (always RELIABLE)
    output_qos_depth: 10
    # durability of the four prediction outputs: volatile | transient_local (late joiners get the latest)
    output_durability: volatile
    # torch intra-op threads for inference (0 = torch default)
    torch_threads: 1
    # metres: traffic element <-> actor edges when closer than this; default: the model's
    # element_actor_radius: 25.0
    # metres: actors farther than this from the ego vehicle are dropped; default: the model's
    # ego_radius: 300.0
    # hard cap on actors per graph (nearest to the ego kept); default: the model's
    # max_actors: 512
    # input plausibility (violations are dropped and counted by reason in /diagnostics):
    # metres outside the map's extent beyond which an object is implausible_position
    position_margin: 1000.0
    # metres: objects longer or wider than this are implausible_size
    max_object_size: 50.0
    # m/s: objects with a faster input velocity are implausible_speed
    max_speed: 100.0
    # an objects message with more entries is rejected whole before decoding (message_too_large);
    # a lights message above this or twice the map's light count
    max_objects_per_message: 1000
    # seconds: /diagnostics WARN when input stamps lag or lead the node clock by more than this;
    # objects and lights stamped more than this ahead of it are dropped (future_stamp)
    max_stamp_skew: 0.5
    # seconds: when a cycle takes longer, the next cycles keep fewer actors (nearest to the ego first)
    # until cycles fit again; 0 = off
    cycle_budget: 0.0
    # m/s^2: a predicted path that gets farther than a vehicle accelerating at this rate from its
    # current speed is replaced by constant velocity (counted: output.fallback_implausible); 0 = off
    max_predicted_accel: 2.0
    # m/s^2: a predicted path that turns harder than this at its speed (v |d heading / dt|) is replaced
    # by constant velocity (counted: output.fallback_implausible); 0 = off
    max_lateral_accel: 2.0
    # a K-mode model: a vehicle gets constant velocity when its most likely mode fails the checks above
    # or this many of its modes do (1 = any, 0 = the most likely alone); the failing modes of the
    # others are dropped (the rest renormalised)
    mode_fallback_votes: 2
    # blend the model's paths with constant velocity by the speed-dependent weights fitted on validation
    # and stored in the model (tgn fit-cv-blend); false = the model's own paths
    cv_blend: true
    # constant velocity for actors whose map raster shows no vehicle lane (output.fallback_off_map)
    off_map_fallback: false
    # comma-separated object classes the model predicts (e.g. car,truck,bus); every other tracked object,
    # and every one the graph leaves out (parked, beyond max_actors, dropped by its filters), gets the
    # map-based predictor's paths; "" = the model's own vehicle classes (the shipped model's:
    # vehicle,car,truck,bus,trailer,motorcycle,passenger)
    model_classes: ""
    # which side of the road traffic keeps to: auto (the map's driving_side) | right | left (overrides the
    # map's); on the left the model (trained on right-hand traffic) sees the scene mirrored, y -> -y, and its
    # outputs are mirrored back into the map frame
    driving_side: auto
    # m/s: a vehicle standing (slower than this, seen one cycle before too) with no traffic element in
    # its graph is predicted to keep standing (output.fallback_standing); 0 = off
    standing_speed: 0.3
    # when objects messages wait in the input queue, decode only the newest (objects.coalesced): for one
    # publisher sending snapshots of every track; several publishers on the topic would lose tracks
    objects_coalesce: false
    # s: when objects messages wait in the input queue (the node is behind), those stamped more than
    # this before the newest waiting one are skipped undecoded (objects.stale); 0 = off
    objects_backlog_window: 0.3
    # message type of ~/input/objects: markers (MarkerArray) | odometry (nav_msgs/Odometry) |
    # autoware (autoware_perception_msgs/TrackedObjects)
    objects_type: markers
    # message type of ~/input/traffic_lights: markers (MarkerArray) |
    # autoware (autoware_perception_msgs/TrafficLightGroupArray)
    lights_type: markers
    # lights_type autoware: light elements less confident than this count as UNKNOWN
    light_min_confidence: 0.0
    # the model runs on graphs padded to a multiple of this many nodes / edges (1 = no padding):
    # new input shapes cost slow runs
    node_bucket: 16
    edge_bucket: 128
    # publish outputs as CDR bytes built with numpy (msg_adapters.cdr); false = rclpy message objects
    serialize_outputs: true
    # CNN precision: auto = bfloat16 where the CPU has AMX / AVX512-BF16, else float32
    map_encoder_precision: auto
