"""An unlabeled KITTI calib.txt holds at most P0, P1, P2, P3 and Tr: a sixth line is a DatasetError naming the
file and the line, not a crash."""
import pytest

from fpc_ros.datasets.kitti import read_kitti_calib
from fpc_ros.errors import DatasetError

ROW = " ".join(["1.0", "0", "0", "0", "0", "1.0", "0", "0", "0", "0", "1.0", "0"])


def test_five_unlabeled_lines_are_read_a_sixth_is_refused(tmp_path):
    p = tmp_path / "calib.txt"
    p.write_text((ROW + "\n") * 5)
    assert sorted(read_kitti_calib(p)) == ["P0", "P1", "P2", "P3", "Tr"]
    p.write_text((ROW + "\n") * 6)
    with pytest.raises(DatasetError, match=r"calib.txt line 6: unlabeled calib files hold at most 5 lines "
                                           r"\(P0, P1, P2, P3, Tr\)$"):
        read_kitti_calib(p)
