"""The node's graph, history and velocity-source parameters default to the model's metadata (its
saved PipelineConfig); one given explicitly (``parameter_overrides``, a params file, ``-p``)
overrides the model's value with a start-up WARN naming both."""
import dataclasses

import pytest
import yaml

from node_helpers import domain_for_test, make_map, make_model

# the model's own values: every one differs from the node's ParamSpec defaults (the shipped model's)
MODEL_GRAPH = {"element_actor_radius": 40.0, "ego_radius": 150.0, "max_actors": 64}
MODEL_HISTORY = {"max_light_age": 2.0, "max_track_age": 1.5, "input_velocity": True}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A small model whose metadata differs from the node defaults, and the map."""
    from tgn_ros.model.export import load_model, write_meta

    d = tmp_path_factory.mktemp("node_model_config")
    base = make_model(d)
    pipe = load_model(base).pipeline_config
    pipe = dataclasses.replace(pipe, graph=dataclasses.replace(pipe.graph, **MODEL_GRAPH),
                               history=dataclasses.replace(pipe.history, **MODEL_HISTORY))
    model = str(write_meta(base, d / "model_own_config.pt", {"pipeline_config": pipe.to_dict()}))
    return model, make_map(d), d


def start_node(offset, params, cli_args=None):
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from tgn_ros.ros import TgnNode

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_for_test(offset), signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = TgnNode(context=ctx, start_timer=False, cli_args=cli_args,
                       parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    except BaseException:
        rclpy.shutdown(context=ctx)
        raise
    return ctx, node


def stop_node(ctx, node):
    import rclpy

    node.destroy_node()
    rclpy.shutdown(context=ctx)


def config_of(node):
    """The node's parameters of the model's settings and the Predictor's configuration of them."""
    cfg = node.predictor.config
    params = {n: node.get_parameter(n).value for n in (*MODEL_GRAPH, "max_light_age", "max_track_age",
                                                       "use_input_velocity")}
    used = {"element_actor_radius": cfg.graph.element_actor_radius, "ego_radius": cfg.graph.ego_radius,
            "max_actors": cfg.graph.max_actors, "max_light_age": cfg.history.max_light_age,
            "max_track_age": cfg.history.max_track_age, "use_input_velocity": cfg.history.input_velocity}
    return params, used


def test_parameters_not_given_take_the_model_values(files, capfd):
    from tgn_ros.ros import PARAMS

    model, map_path, _ = files
    defaults = {p.name: p.default for p in PARAMS}
    ctx, node = start_node(51, {"model_path": model, "map_path": map_path})
    try:
        params, used = config_of(node)
        # the track store and light buffer follow the model's history too
        history = node.predictor.pipeline.history
        lights_age = node.predictor.pipeline.lights.max_age
    finally:
        stop_node(ctx, node)
    want = {**MODEL_GRAPH, "max_light_age": 2.0, "max_track_age": 1.5, "use_input_velocity": True}
    assert all(want[k] != defaults[k] for k in want)  # the test model really differs from the node defaults
    assert params == want and used == want
    assert history.spec.max_track_age == 1.5 and history.spec.input_velocity is True and lights_age == 2.0
    err = capfd.readouterr().err
    assert ("graph and history settings from the model's metadata: element_actor_radius 40.0, ego_radius 150.0, "
            "max_actors 64, max_light_age 2.0, max_track_age 1.5, use_input_velocity True") in err
    assert "overrides the model's" not in err


def test_parameters_given_override_the_model_with_a_warning(files, capfd):
    model, map_path, d = files
    # ego_radius and max_light_age in a params file, max_actors and max_track_age as overrides;
    # max_track_age given with the node default 1.0 (the model's is 1.5), element_actor_radius
    # given with the model's own value
    params_file = d / "params.yaml"
    params_file.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"ego_radius": 200.0, "max_light_age": 0.5}}}))
    ctx, node = start_node(52, {"model_path": model, "map_path": map_path, "max_actors": 32,
                                "max_track_age": 1.0, "element_actor_radius": 40.0},
                           cli_args=["--ros-args", "--params-file", str(params_file)])
    try:
        params, used = config_of(node)
        track_age = node.predictor.pipeline.history.spec.max_track_age
    finally:
        stop_node(ctx, node)
    want = {"element_actor_radius": 40.0, "ego_radius": 200.0, "max_actors": 32, "max_light_age": 0.5,
            "max_track_age": 1.0, "use_input_velocity": True}
    assert params == want and used == want and track_age == 1.0
    err = capfd.readouterr().err
    for line in ("parameter ego_radius: 200.0 overrides the model's 150.0",
                 "parameter max_actors: 32 overrides the model's 64",
                 "parameter max_light_age: 0.5 overrides the model's 2.0",
                 "parameter max_track_age: 1.0 overrides the model's 1.5"):
        assert line in err
        assert "WARN" in next(x for x in err.splitlines() if line in x)
    assert err.count("overrides the model's") == 4
    assert ("graph and history settings from the model's metadata: element_actor_radius 40.0 (given, the same), "
            "use_input_velocity True") in err


def test_a_run_time_change_still_applies_after_the_model_defaults(files):
    from rclpy.parameter import Parameter

    model, map_path, _ = files
    ctx, node = start_node(53, {"model_path": model, "map_path": map_path})
    try:
        assert node.set_parameters([Parameter("ego_radius", value=80.0)])[0].successful
        assert node.predictor.config.graph.ego_radius == 80.0
        assert node.predictor.config.graph.max_actors == 64  # the model's value kept
        assert not node.set_parameters([Parameter("max_track_age", value=3.0)])[0].successful  # read-only
    finally:
        stop_node(ctx, node)
