"""Fixtures of the training tests."""
import pytest


@pytest.fixture(scope="module")
def photo_dir(tmp_path_factory):
    """A photo folder the trainer accepts: 10 generated photos in the train split, 2 in the validation split."""
    cv2 = pytest.importorskip("cv2")
    from fpc_ros.datasets.photos import is_validation
    from fpc_ros.train.data import synthetic_images

    d = tmp_path_factory.mktemp("photos")
    imgs = synthetic_images(12, 128, 160, seed=3)
    names = [f"img{i:03d}.png" for i in range(200)]
    val = [n for n in names if is_validation(n)][:2]
    trn = [n for n in names if not is_validation(n)][:10]
    for n, img in zip(trn + val, imgs):
        cv2.imwrite(str(d / n), img)
    return d
