"""Benchmark methods: one interface, top-k, border, descriptors; the teacher matches train's teacher."""
import cv2
import numpy as np
import pytest

from fpc_ros.errors import InputError
from fpc_ros.eval.detectors import TeacherParams, available_methods, make_method, teacher_response


def _image(w=320, h=240, seed=0):
    rng = np.random.default_rng(seed)
    img = np.full((h, w), 110, np.uint8)
    for _ in range(80):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        cv2.rectangle(img, (x, y), (x + int(rng.integers(4, 30)), y + int(rng.integers(4, 30))),
                      int(rng.integers(0, 255)), -1)
    return cv2.GaussianBlur(img, (0, 0), 0.8)


@pytest.mark.parametrize("name", [m for m in available_methods() if m != "fpc_net"])
def test_every_method_gives_top_k_points_inside_the_border(name):
    m = make_method(name, top_k=100)
    det = m.detect(_image())
    assert det.xy.dtype == np.float32 and det.xy.shape[1] == 2
    assert 50 <= len(det.xy) <= 100
    assert det.xy[:, 0].min() >= 8 and det.xy[:, 0].max() <= 320 - 1 - 8
    assert det.xy[:, 1].min() >= 8 and det.xy[:, 1].max() <= 240 - 1 - 8
    if name not in ("orb", "brisk"):   # they fire at one corner on several pyramid levels (as OpenCV gives them)
        assert len(np.unique(np.round(det.xy), axis=0)) >= 0.95 * len(det.xy)     # no stacked duplicates
    if m.has_descriptors:
        assert det.desc is not None and len(det.desc) == len(det.desc_xy) > 0 and det.desc_bytes > 0
    else:
        assert det.desc is None and det.desc_bytes == 0
    assert (det.heatmap is not None) == (name in ("classical", "teacher", "fpc_net_paper"))


def test_unknown_method_is_named():
    with pytest.raises(InputError, match="method: 'superpoint' is not one of fpc_net, fpc_net_paper, classical"):
        make_method("superpoint")


@pytest.mark.parametrize("kind", ["shi", "harris"])
def test_teacher_matches_the_training_teacher(kind):
    train_teacher = pytest.importorskip("fpc_ros.train.teacher")
    img = _image(200, 150, seed=3)
    cfg = train_teacher.TeacherConfig(kind=kind)
    p = TeacherParams(kind=kind)
    assert (p.n_homographies, p.block_size, p.ksize, p.harris_k) == (cfg.n_homographies, cfg.block_size,
                                                                     cfg.ksize, cfg.harris_k)
    th = pytest.importorskip("fpc_ros.train.homography").TEACHER_H
    assert (p.max_angle_deg, p.max_scale, p.max_perspective, p.max_translation) == (
        th.max_angle_deg, th.max_scale, th.max_perspective, th.max_translation)
    ours = teacher_response(img, p, np.random.default_rng(5))
    theirs = train_teacher.adapted_response(img, cfg, np.random.default_rng(5))
    assert np.allclose(ours, theirs, rtol=1e-5, atol=1e-9)
    assert ours.max() > 0


def test_teacher_kind_is_checked():
    with pytest.raises(InputError, match="teacher.kind: 'fast' is not 'shi' or 'harris'"):
        TeacherParams(kind="fast")
