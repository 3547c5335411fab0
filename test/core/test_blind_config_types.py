"""A params file's true / false is no value for an integer setting (YAML booleans are not 0 and 1 here)."""
import pytest

from fpc_ros.core.config import load_config, params_to_config
from fpc_ros.errors import InputError


@pytest.mark.parametrize("text,shown", [("true", "True"), ("false", "False")])
def test_a_boolean_for_an_integer_setting_is_refused(tmp_path, text, shown):
    p = tmp_path / "vo.yaml"
    p.write_text(f"fpc_vo:\n  ros__parameters:\n    keypoints:\n      top_k: {text}\n")
    with pytest.raises(InputError, match=rf"vo.yaml: keypoints.top_k: expected an integer, got {shown}$"):
        load_config(p)


def test_a_boolean_parameter_for_an_integer_setting_is_refused():
    with pytest.raises(InputError, match=r"^here: tracking.max_missed_frames: expected an integer, got True$"):
        params_to_config({"tracking.max_missed_frames": True}, "here")
    assert params_to_config({"tracking.max_missed_frames": 3}, "here").tracking.max_missed_frames == 3
