"""node.base_T_camera: every component of the quaternion counts towards its norm (a half turn about x alone,
qx = 1, is a valid mount)."""
import pytest

from fpc_ros.errors import InputError
from fpc_ros.ros import params as pm


@pytest.mark.parametrize("q", [(1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1), (-1e-3, 0, 0, 0)])
def test_a_quaternion_along_one_axis_is_a_valid_mount(q):
    pm.check_base_T_camera([0.1, 0.0, 0.2, *q])


def test_only_the_all_zero_quaternion_is_refused():
    with pytest.raises(InputError, match=r"^parameter 'node.base_T_camera': quaternion \[0, 0, 0, 0\] has zero norm$"):
        pm.check_base_T_camera([0.1, 0.0, 0.2, 0, 0, 0, 0])
