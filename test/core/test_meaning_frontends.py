"""What the front ends return, on images wider than high and higher than wide (a border checked against
the wrong side shows), textured up to the edges, with top_k below the detector's count."""
import dataclasses

import cv2
import numpy as np
import pytest

from fpc_ros.core.config import KeypointConfig, OdometryConfig
from fpc_ros.core.frontends import DescriptorFrontend, Features, HeatmapFrontend, make_frontend
from fpc_ros.core.heatmap import ClassicalHeatmap
from fpc_ros.errors import InputError


def _texture(w, h, seed=0):
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 1.5)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


@pytest.mark.parametrize("w, h", [(260, 120), (120, 260)])
def test_sift_keypoints_inside_the_border_on_each_side(w, h):
    b = 20
    cfg = dataclasses.replace(KeypointConfig(), border_px=b, top_k=2000)
    img = _texture(w, h)
    f = DescriptorFrontend("sift", cfg)(img)
    kps, raw_desc = cv2.SIFT_create(nfeatures=2000).detectAndCompute(img, None)
    raw = np.array([k.pt for k in kps], np.float32)
    # SIFT finds keypoints in every border band: the filter has something to remove on each side
    for band in (raw[:, 0] < b, raw[:, 0] >= w - b, raw[:, 1] < b, raw[:, 1] >= h - b):
        assert band.any()
    x, y = f.xy[:, 0], f.xy[:, 1]
    assert len(f) > 20
    assert (x >= b).all() and (x < w - b).all() and (y >= b).all() and (y < h - b).all()
    inside = (raw[:, 0] >= b) & (raw[:, 0] < w - b) & (raw[:, 1] >= b) & (raw[:, 1] < h - b)
    assert len(f) == int(inside.sum())           # nothing inside the border is lost
    assert f.desc.shape == (len(f), 128) and f.score.shape == (len(f),) and f.heatmap is None
    # each descriptor stays with its keypoint through the border filter
    at: dict = {}
    for k, d in zip(kps, raw_desc):
        at.setdefault((np.float32(k.pt[0]), np.float32(k.pt[1]), np.float32(k.response)), []).append(d)
    for p, s, d in zip(f.xy, f.score, f.desc):
        assert any((d == r).all() for r in at[(p[0], p[1], s)])


def test_descriptor_front_end_keeps_the_strongest_top_k_in_order_with_their_descriptors():
    cfg = dataclasses.replace(KeypointConfig(), border_px=8, top_k=500)
    img = _texture(200, 150, 1)
    fe = DescriptorFrontend("orb", cfg)
    full = fe(img)
    few = fe(img, top_k=25)
    assert len(full) > 100 and len(few) == 25
    assert (np.diff(full.score) <= 0).all()
    np.testing.assert_array_equal(few.score, full.score[:25])
    np.testing.assert_array_equal(few.xy, full.xy[:25])
    np.testing.assert_array_equal(few.desc, full.desc[:25])
    # each descriptor stays with its keypoint: ORB's own descriptor at that keypoint
    kps, desc = fe.detector.detectAndCompute(img, None)
    at = {(round(k.pt[0], 3), round(k.pt[1], 3), round(k.response, 9)): d for k, d in zip(kps, desc)}
    for xy, s, d in zip(few.xy, few.score, few.desc):
        np.testing.assert_array_equal(at[(round(float(xy[0]), 3), round(float(xy[1]), 3), round(float(s), 9))], d)
    assert fe.norm == cv2.NORM_HAMMING and DescriptorFrontend("sift", cfg).norm == cv2.NORM_L2


@pytest.mark.parametrize("kind, dim, dtype", [("sift", 128, np.float32), ("orb", 32, np.uint8)])
def test_descriptor_front_end_on_a_flat_image_gives_no_keypoints_of_the_right_shape(kind, dim, dtype):
    f = DescriptorFrontend(kind)(np.full((90, 130), 128, np.uint8))
    assert len(f) == 0 and f.xy.shape == (0, 2) and f.score.shape == (0,)
    assert f.desc.shape == (0, dim) and f.desc.dtype == dtype


def test_heatmap_front_end_returns_the_models_heatmap_and_its_keypoints():
    cfg = dataclasses.replace(KeypointConfig(), top_k=40)
    img = _texture(210, 130, 2)
    fe = HeatmapFrontend(ClassicalHeatmap("shi"), cfg)
    f = fe(img)
    assert f.heatmap.shape == (130, 210) and f.desc is None
    assert len(f) == 40 and fe(img, top_k=7).xy.shape == (7, 2)
    assert (f.xy[:, 0] < 210).all() and (f.xy[:, 1] < 130).all() and (f.xy[:, 0] >= 130).any()
    assert fe.uses_descriptors is False and DescriptorFrontend("orb").uses_descriptors is True
    assert len(Features(np.zeros((3, 2), np.float32), np.zeros(3, np.float32))) == 3


def test_make_frontend_builds_the_kind_named_with_the_configs_keypoints():
    kp = dataclasses.replace(KeypointConfig(), top_k=123, border_px=9)
    for name in ("sift", "orb"):
        fe = make_frontend(dataclasses.replace(OdometryConfig(), frontend=name, keypoints=kp))
        assert isinstance(fe, DescriptorFrontend) and fe.name == name and fe.cfg == kp
    fe = make_frontend(dataclasses.replace(OdometryConfig(), frontend="classical", keypoints=kp))
    assert isinstance(fe, HeatmapFrontend) and fe.cfg == kp and isinstance(fe.model, ClassicalHeatmap)
    with pytest.raises(InputError, match="'surf' is not 'sift' or 'orb'"):
        DescriptorFrontend("surf")


def test_make_frontend_fpc_net_passes_the_model_settings(monkeypatch):
    from fpc_ros.core import frontends
    got = {}

    class Model:
        name = "fpc_net"

        def __init__(self, path, providers, threads, input_scale):
            got.update(path=path, providers=providers, threads=threads, input_scale=input_scale)

    monkeypatch.setattr(frontends, "OnnxHeatmapModel", Model)
    kp = dataclasses.replace(KeypointConfig(), top_k=77)
    base = OdometryConfig()
    cfg = dataclasses.replace(base, frontend="fpc_net", model_path="model.onnx", threads=3, input_scale=1.5, keypoints=kp)
    fe = make_frontend(cfg)
    assert isinstance(fe, HeatmapFrontend) and fe.cfg == kp and fe.name == "fpc_net"
    assert got == dict(path="model.onnx", providers=cfg.providers, threads=3, input_scale=1.5)
    make_frontend(dataclasses.replace(cfg, model_path=""))
    assert got["path"] is None                                  # empty: the shipped model
