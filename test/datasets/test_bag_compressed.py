"""write_bag(compressed=...) and fpc_convert --compressed: sensor_msgs/CompressedImage on <topic>/compressed."""
import cv2
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from test_bag import N, STAMPS, raw_sequence

from fpc_ros.datasets.bag import TOPIC_LEFT, TOPIC_RIGHT, TYPESTORE, write_bag
from fpc_ros.errors import DatasetError


def _images(bag):
    with AnyReader([bag], default_typestore=TYPESTORE) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        out = {}
        for conn, t, raw in r.messages():
            if conn.msgtype == "sensor_msgs/msg/CompressedImage":
                out.setdefault(conn.topic, []).append((t, r.deserialize(raw, conn.msgtype)))
        return types, out


@pytest.mark.parametrize("fmt", ["png", "jpeg"])
def test_compressed_bag_holds_decodable_images(tmp_path, fmt):
    seq = raw_sequence()
    types, msgs = _images(write_bag(seq, tmp_path / "b", compressed=fmt, jpeg_quality=90))
    for topic in (TOPIC_LEFT, TOPIC_RIGHT):
        assert types[topic + "/compressed"] == "sensor_msgs/msg/CompressedImage" and topic not in types
    frames = list(seq.frames())
    for topic, side in ((TOPIC_LEFT, 1), (TOPIC_RIGHT, 2)):
        got = msgs[topic + "/compressed"]
        assert [t for t, _m in got] == list(STAMPS) and len(got) == N
        for k, (_t, m) in enumerate(got):
            assert m.format == f"mono8; {fmt} compressed mono8"
            img = cv2.imdecode(np.frombuffer(m.data, np.uint8), cv2.IMREAD_UNCHANGED)
            if fmt == "png":
                np.testing.assert_array_equal(img, frames[k][side])
            else:
                assert img.shape == frames[k][side].shape


def test_unknown_format_is_refused(tmp_path):
    with pytest.raises(DatasetError, match="compressed format 'webp': expected one of"):
        write_bag(raw_sequence(), tmp_path / "b", compressed="webp")
    assert not (tmp_path / "b").exists()


def test_fpc_convert_compressed(tmp_path, capsys):
    from fpc_ros.datasets import convert
    from fpc_ros.datasets.synthetic import SyntheticConfig, write_sequence
    src = tmp_path / "r"
    write_sequence(SyntheticConfig(kind="drone", n_frames=3, width=160, height=120, seed=1,
                                   supersample=1, texture_size=128), src)
    assert convert.main(["synthetic", str(src), str(tmp_path / "bag"), "--compressed", "--no-progress"]) == 0
    assert "jpeg CompressedImage" in capsys.readouterr().out
    types, msgs = _images(tmp_path / "bag")
    assert len(msgs[TOPIC_LEFT + "/compressed"]) == 3
