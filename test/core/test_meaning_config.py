"""core/config.py: infinities are refused for float and integer settings alike; the relations between two
fields accept equality where they say '>=' (radius_px == fallback_radius_px, max_radius_px == radius_px);
an empty params file is the defaults; a node block holding more than ros__parameters is refused."""
import pytest

from fpc_ros.core.config import (KeypointConfig, OdometryConfig, RelocaliseConfig, StereoConfig, TrackingConfig,
                                 load_config)
from fpc_ros.errors import InputError


@pytest.mark.parametrize("make, field", [(lambda v: StereoConfig(max_depth_m=v), "max_depth_m"),
                                         (lambda v: KeypointConfig(top_k=v), "top_k"),
                                         (lambda v: TrackingConfig(klt_window_px=v), "klt_window_px")])
def test_an_infinite_value_is_refused(make, field):
    with pytest.raises(InputError, match=rf"{field}: must be a finite number"):
        make(float("inf"))


def test_relations_that_say_at_least_accept_equality():
    assert TrackingConfig(radius_px=12.0, fallback_radius_px=12.0).fallback_radius_px == 12.0
    with pytest.raises(InputError, match="tracking.fallback_radius_px: must be >= radius_px"):
        TrackingConfig(radius_px=12.0, fallback_radius_px=11.9)
    assert RelocaliseConfig(radius_px=20.0, max_radius_px=20.0).max_radius_px == 20.0
    with pytest.raises(InputError, match="relocalise.max_radius_px: must be >= radius_px"):
        RelocaliseConfig(radius_px=20.0, max_radius_px=19.5)


def test_an_empty_params_file_is_the_defaults(tmp_path):
    p = tmp_path / "empty.yaml"
    p.write_text("# nothing set\n")
    assert load_config(p) == OdometryConfig()


def test_a_node_block_with_more_than_ros_parameters_is_refused(tmp_path):
    p = tmp_path / "extra.yaml"
    p.write_text("fpc_vo:\n  ros__parameters:\n    threads: 2\n  remappings: {}\n")
    with pytest.raises(InputError, match="'fpc_vo' must hold only 'ros__parameters'"):
        load_config(p)
    p.write_text("fpc_vo:\n  ros__parameters:\n    threads: 2\n")
    assert load_config(p).threads == 2


def test_a_flag_given_as_a_number_and_a_key_nested_under_a_value_are_refused():
    from fpc_ros.core.config import config_from_params, params_to_config
    with pytest.raises(InputError, match="keypoints.subpixel: expected true/false, got 1"):
        config_from_params({"keypoints": {"subpixel": 1}})
    with pytest.raises(InputError, match="'threads.count' clashes with a scalar parameter"):
        params_to_config({"threads": 2, "threads.count": 1})
    assert params_to_config({"threads": 2, "keypoints.top_k": 50}).keypoints.top_k == 50


@pytest.mark.parametrize("text, message", [
    ("/**:\n  ros__parameters: {}\nfpc_vo:\n  ros__parameters: {}\n", "expected a top-level 'fpc_vo:' key"),
    ("fpc_vo:\n  ros__parameters:\n    stereo: 5\n", "'stereo' must be a mapping, got 5"),
])
def test_a_params_file_that_is_not_one_node_of_mappings_is_refused(tmp_path, text, message):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(InputError, match=message):
        load_config(p)


def test_an_empty_ros_parameters_block_is_the_defaults(tmp_path):
    p = tmp_path / "empty_block.yaml"
    p.write_text("fpc_vo:\n  ros__parameters:\n")
    assert load_config(p) == OdometryConfig()
