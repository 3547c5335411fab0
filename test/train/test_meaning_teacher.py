"""fpc_ros.train.teacher: keypoint selection follows its configured border and NMS radius; label caches
that do not add up are refused."""
import dataclasses

import numpy as np
import pytest

from fpc_ros.errors import DatasetError
from fpc_ros.train import teacher


def _response():
    r = np.full((40, 60), 1e-4, np.float32)
    for x, y, v in ((3, 20, 1.0), (30, 20, 0.9), (36, 20, 0.8), (45, 30, 0.7)):
        r[y, x] = v
    return r


@pytest.mark.parametrize("selection", ["nms", "gftt"])
def test_border_and_nms_radius_come_from_the_config(selection):
    cfg = dataclasses.replace(teacher.TeacherConfig(), border_px=6, nms_radius_px=8, selection=selection,
                              rel_floor=0.0)
    xy, score = teacher.keypoints_from_response(_response(), cfg)
    got = sorted((int(round(x)), int(round(y))) for x, y in xy)
    assert (3, 20) not in got                      # inside the 6 px border
    assert (30, 20) in got and (45, 30) in got
    assert (36, 20) not in got                     # 6 px from a stronger peak, radius 8
    near = dataclasses.replace(cfg, border_px=2, nms_radius_px=4)
    got = sorted((int(round(x)), int(round(y))) for x, y in teacher.keypoints_from_response(_response(), near)[0])
    assert (3, 20) in got and (36, 20) in got


def _cache(path, offsets, n_xy, maps):
    arrays = {"names": np.array(["a.png", "b.png"]), "offsets": np.array(offsets, np.int64),
              "xy": np.zeros((n_xy, 2), np.float32), "score": np.ones(n_xy, np.float32)}
    arrays.update({f"map_{i}": np.zeros((4, 4), np.uint8) for i in maps})
    np.savez(path, **arrays)
    return path


def test_a_cache_whose_last_offset_is_not_the_point_count_is_refused(tmp_path):
    good = _cache(tmp_path / "good.npz", [0, 2, 5], 5, [0, 1])
    labels = teacher.load_labels(good)
    assert [len(labels[n][0]) for n in ("a.png", "b.png")] == [2, 3]
    with pytest.raises(DatasetError, match="offsets"):
        teacher.load_labels(_cache(tmp_path / "short.npz", [0, 2, 4], 5, [0, 1]))


def test_soft_maps_need_one_map_per_photo(tmp_path):
    assert set(teacher.load_soft_maps(_cache(tmp_path / "ok.npz", [0, 2, 5], 5, [0, 1]))) == {"a.png", "b.png"}
    with pytest.raises(DatasetError, match="no soft target maps"):
        teacher.load_soft_maps(_cache(tmp_path / "half.npz", [0, 2, 5], 5, [0]))
