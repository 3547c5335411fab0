"""OdometryConfig: defaults equal config/fpc_vo.yaml, validation names the field, YAML errors name key and file."""
from pathlib import Path

import pytest

from fpc_ros.core.config import (OdometryConfig, PoseConfig, StereoConfig, TrackingConfig, config_to_params,
                                 load_config, params_to_config)
from fpc_ros.errors import InputError

REPO = Path(__file__).resolve().parents[2]


def test_shipped_yaml_equals_dataclass_defaults():
    assert load_config(REPO / "config" / "fpc_vo.yaml") == OdometryConfig()


def test_shipped_yaml_lists_every_core_setting():
    """config/fpc_vo.yaml is the user's list of knobs: every declared core setting is written in it (a new
    setting that is only a default in config.py would be invisible to a user reading the file)."""
    import yaml

    params = yaml.safe_load((REPO / "config" / "fpc_vo.yaml").read_text())["/**"]["ros__parameters"]

    def flat(d, pre=""):
        for k, v in d.items():
            yield from flat(v, f"{pre}{k}.") if isinstance(v, dict) else [f"{pre}{k}"]

    missing = sorted(set(config_to_params(OdometryConfig())) - set(flat(params)))
    assert not missing, f"config/fpc_vo.yaml does not list {missing}"


@pytest.mark.parametrize("preset", ["kitti.yaml", "euroc.yaml"])
def test_presets_load(preset):
    p = REPO / "config" / preset
    if not p.exists():
        pytest.skip(f"{p} not written yet")
    assert isinstance(load_config(p), OdometryConfig)


def test_validation_names_the_field():
    with pytest.raises(InputError, match=r"tracking.radius_px: must be > 0, got -1"):
        TrackingConfig(radius_px=-1)
    with pytest.raises(InputError, match=r"stereo.mode: must be one of"):
        StereoConfig(mode="sgbm")
    with pytest.raises(InputError, match=r"pose.min_inliers: must be >= 6, got 3"):
        PoseConfig(min_inliers=3)
    with pytest.raises(InputError, match=r"frontend: must be one of"):
        OdometryConfig(frontend="superpoint")
    with pytest.raises(InputError, match=r"tracking.lk_failed: must be one of \('drop', 'keypoint'\), got 'skip'"):
        TrackingConfig(lk_failed="skip")
    with pytest.raises(InputError, match=r"input_scale: must be in \[0.25, 4.0\], got 5.0"):
        OdometryConfig(input_scale=5.0)


def _write(tmp_path, body: str) -> Path:
    p = tmp_path / "vo.yaml"
    p.write_text(body)
    return p


def test_unknown_key_names_key_and_file(tmp_path):
    p = _write(tmp_path, "fpc_vo:\n  ros__parameters:\n    tracking:\n      radius: 3.0\n")
    with pytest.raises(InputError, match=r"vo.yaml: unknown key 'tracking.radius'"):
        load_config(p)


def test_bad_value_names_key_and_file(tmp_path):
    p = _write(tmp_path, "fpc_vo:\n  ros__parameters:\n    tracking:\n      radius_px: -1\n")
    with pytest.raises(InputError, match=r"vo.yaml: tracking.radius_px: must be > 0, got -1"):
        load_config(p)
    p = _write(tmp_path, "fpc_vo:\n  ros__parameters:\n    keypoints:\n      top_k: many\n")
    with pytest.raises(InputError, match=r"vo.yaml: keypoints.top_k: expected an integer, got 'many'"):
        load_config(p)


def test_not_a_params_file(tmp_path):
    with pytest.raises(InputError, match=r"expected a top-level 'fpc_vo:' key"):
        load_config(_write(tmp_path, "frontend: orb\n"))
    with pytest.raises(InputError, match=r"not valid YAML"):
        load_config(_write(tmp_path, "fpc_vo: [\n"))
    with pytest.raises(InputError, match=r"config file not found"):
        load_config(tmp_path / "missing.yaml")


def test_node_block_is_left_to_the_node(tmp_path):
    p = _write(tmp_path, "fpc_vo:\n  ros__parameters:\n    frontend: orb\n    node:\n      queue: 3\n")
    assert load_config(p) == OdometryConfig(frontend="orb")


def test_int_accepted_for_float_fields(tmp_path):
    p = _write(tmp_path, "fpc_vo:\n  ros__parameters:\n    tracking:\n      radius_px: 6\n")
    cfg = load_config(p)
    assert cfg.tracking.radius_px == 6.0 and isinstance(cfg.tracking.radius_px, float)


def test_flat_params_round_trip():
    cfg = OdometryConfig(frontend="classical", tracking=TrackingConfig(radius_px=5.0))
    flat = config_to_params(cfg)
    assert flat["tracking.radius_px"] == 5.0 and flat["keypoints.top_k"] == 1000 and flat["frontend"] == "classical"
    assert all(not isinstance(v, (dict, list)) for v in flat.values())
    assert params_to_config(flat) == cfg
    with pytest.raises(InputError, match=r"unknown key 'pose.foo'"):
        params_to_config({"pose.foo": 1})


def test_every_setting_is_declared_once_with_doc_and_bounds():
    import dataclasses

    from fpc_ros.core.config import settings
    names = [name for name, _, _ in settings(OdometryConfig)]
    assert names == list(config_to_params(OdometryConfig()))
    for name, default, st in settings(OdometryConfig):
        assert st.doc and st.doc != name, name
        if st.choices:
            assert default in st.choices, name
        if st.lo is not None:
            assert default > st.lo if st.lo_open else default >= st.lo, name
        if st.hi is not None:
            assert default < st.hi if st.hi_open else default <= st.hi, name
    for f in dataclasses.fields(OdometryConfig):
        assert "setting" in f.metadata, f.name


def test_generic_validator_messages():
    from fpc_ros.core.config import KeypointConfig, setting
    with pytest.raises(InputError, match=r"keypoints.quantile: must be in \[0, 1\), got 1.0"):
        KeypointConfig(quantile=1.0)
    with pytest.raises(InputError, match=r"pose.ransac_confidence: must be in \(0, 1\), got 0"):
        PoseConfig(ransac_confidence=0)
    with pytest.raises(InputError, match=r"stereo.descriptor_ratio: must be in \(0, 1\], got 1.5"):
        StereoConfig(descriptor_ratio=1.5)
    with pytest.raises(InputError, match=r"keypoints.top_k: must be a number, got 'many'"):
        KeypointConfig(top_k="many")
    with pytest.raises(InputError, match=r"model_path: must be a string, got 3"):
        OdometryConfig(model_path=3)
    with pytest.raises(InputError, match=r"providers: must be one of \('cpu', 'cuda'\), got 'tpu'"):
        OdometryConfig(providers="tpu")
    with pytest.raises(InputError, match=r"stereo: must be a StereoConfig"):
        OdometryConfig(stereo={"mode": "epipolar"})
    # relations between two settings follow the generic checks
    with pytest.raises(InputError, match=r"stereo.max_depth_m: must be > min_depth_m, got 4.0"):
        StereoConfig(min_depth_m=5.0, max_depth_m=4.0)
    with pytest.raises(ValueError, match="at most one lower"):
        setting(1.0, "doc", ge=0, gt=0)
