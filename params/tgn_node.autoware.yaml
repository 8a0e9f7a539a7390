# tgn_node in an Autoware stack: Autoware's perception messages in and out.  Use it with the
# topic remappings of README.md ("Autoware"):
#   ros2 run tgn_ros tgn_node --ros-args --params-file params/tgn_node.autoware.yaml \
#     -r ~/input/objects:=/perception/object_recognition/tracking/objects \
#     -r ~/input/traffic_lights:=/perception/traffic_light_recognition/traffic_signals \
#     -r ~/output/objects:=/perception/object_recognition/objects \
#     -r ~/input/ego_odometry:=/localization/kinematic_state
# Parameters not set here keep the defaults of params/tgn_node.yaml.
/**:
  ros__parameters:
    # the area's map: Autoware's lanelet2_map.osm itself (converted at the first start and cached, its
    # local_x / local_y tags as the map frame; a lat/lon map needs map_origin_lat / map_origin_lon), or a
    # tgn_map whose traffic-light element ids are the Lanelet2 traffic-light regulatory element ids that
    # Autoware publishes as traffic_light_group_id (tgn import lanelet2 keeps them)
    map_path: ""
    # Autoware's tracker publishes in the map frame
    fixed_frame: map
    # autoware_perception_msgs/TrackedObjects in, TrafficLightGroupArray for the lights
    objects_type: autoware
    lights_type: autoware
    # a cycle per tracked-objects message (at most rate_hz per second), stamped with it, as
    # Autoware's map_based_prediction runs: the paths refer to the newest tracks, and no input waits
    # for a timer tick (results/bench_latency.md: input stamp -> received p95 55 ms against 154 ms
    # with the timer at 64 vehicles)
    cycle_trigger: objects
    # one tracker publishes a snapshot of every track: when messages pile up, decode only the newest
    objects_coalesce: true
    # light elements the recognizer is less than 50 % sure of count as UNKNOWN: the model infers them
    light_min_confidence: 0.5
    # the ego vehicle: its odometry (~/input/ego_odometry, remapped to /localization/kinematic_state)
    # is the track "ego", an actor of the graph as in training and the centre of the ego_radius filter;
    # its path is in the trajectories, interactions and markers as "ego", not in ~/output/objects
    # (Autoware's predicted objects are the others around the ego)
    ego_id: ego
    # Autoware's perception topics are reliable, volatile, keep-last 1
    qos_depth: 1
    qos_reliability: reliable
