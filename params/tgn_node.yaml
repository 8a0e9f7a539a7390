# tgn_node parameters (ros2 run tgn_ros tgn_node --ros-args --params-file params/tgn_node.yaml).
# Every parameter is declared in tgn_ros/node.py (PARAMS) with the same default and a description.
/**:
  ros__parameters:
    # TorchScript model from `tgn export`; "" = the shipped tgn_ros/data/model.pt
    model_path: ""
    # tgn_map file (.json / .json.gz); "" = the shipped tgn_ros/data/demo_map.json.gz
    map_path: ""
    # frame of every input and output (no tf2: inputs in other frames are dropped with a warning)
    fixed_frame: map
    # prediction cycles per second on the node clock (use_sim_time: true follows /clock)
    rate_hz: 2.0
    # seconds after which a light state counts as UNKNOWN (the model then infers it)
    max_light_age: 1.0
    # seconds without an observation before a track expires
    max_track_age: 1.0
    # track id of the self-driving vehicle (centre of the ego_radius filter); "" = none
    ego_id: ""
    # history depth of the input subscriptions and the output publishers
    qos_depth: 10
    # input subscription reliability: reliable | best_effort
    qos_reliability: reliable
    # torch intra-op threads for inference (0 = torch default)
    torch_threads: 1
    # metres: traffic element <-> actor edges when closer than this
    element_actor_radius: 25.0
    # metres: actors farther than this from the ego vehicle are dropped
    ego_radius: 300.0
    # hard cap on actors per graph (nearest to the ego kept)
    max_actors: 512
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
