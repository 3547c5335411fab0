"""OnnxHeatmapModel on a tiny exported FPC-Net (and on the shipped model when present), ClassicalHeatmap."""
import numpy as np
import pytest

from fpc_ros.core.heatmap import ClassicalHeatmap, OnnxHeatmapModel, check_gray, default_model_path
from fpc_ros.errors import InputError, ModelError


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    """A randomly initialised FPC-Net with non-trivial BatchNorm statistics, exported to ONNX."""
    torch = pytest.importorskip("torch")
    from fpc_ros.train.export import export_onnx
    from fpc_ros.train.network import FPCNet

    torch.manual_seed(0)
    net = FPCNet()
    net.train()
    with torch.no_grad():
        for _ in range(2):
            net(torch.rand(2, 1, 64, 96))
    path = tmp_path_factory.mktemp("model") / "tiny.onnx"
    export_onnx(net.eval(), path, check_sizes=((64, 96),))
    return path, net


def _image(h, w, seed=0):
    import cv2
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.integers(0, 256, (h, w), dtype=np.uint8), (5, 5), 1.2)


@pytest.mark.parametrize("shape", [(64, 96), (70, 101)])
def test_wrapper_equals_torch_bicubic_sigmoid(tiny_model, shape):
    torch = pytest.importorskip("torch")
    import cv2
    from fpc_ros.train.network import upsample_logits

    path, net = tiny_model
    img = _image(*shape)
    hm = OnnxHeatmapModel(path)(img)
    assert hm.shape == shape and hm.dtype == np.float32
    h, w = shape
    pad = cv2.copyMakeBorder(img, 0, -h % 32, 0, -w % 32, cv2.BORDER_REFLECT_101)
    with torch.no_grad():
        ref = torch.sigmoid(upsample_logits(net(torch.from_numpy(pad / np.float32(255))[None, None])))
    np.testing.assert_allclose(hm, ref[0, 0, :h, :w].numpy(), atol=1e-4)


def test_logits_stride(tiny_model):
    lg, stride = OnnxHeatmapModel(tiny_model[0]).logits(_image(64, 96))
    assert stride == 4 and lg.shape == (16, 24)


def test_model_errors(tmp_path, tiny_model):
    with pytest.raises(ModelError, match="model file not found"):
        OnnxHeatmapModel(tmp_path / "none.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not onnx")
    with pytest.raises(ModelError, match="onnxruntime cannot load it"):
        OnnxHeatmapModel(bad)
    with pytest.raises(ModelError, match="'tpu' is not 'cpu' or 'cuda'"):
        OnnxHeatmapModel(tiny_model[0], providers="tpu")
    with pytest.raises(ModelError, match="'nearest' is not 'bicubic' or 'bilinear'"):
        OnnxHeatmapModel(tiny_model[0], upsample="nearest")


def test_wrong_io_names(tmp_path):
    torch = pytest.importorskip("torch")
    path = tmp_path / "names.onnx"
    torch.onnx.export(torch.nn.Conv2d(1, 1, 1), (torch.zeros(1, 1, 32, 32),), str(path), dynamo=False,
                      opset_version=17, input_names=["x"], output_names=["heatmap"])
    with pytest.raises(ModelError, match="expected one rank-4 input 'image'"):
        OnnxHeatmapModel(path)


def test_check_gray_errors():
    with pytest.raises(InputError, match="expected a gray"):
        check_gray(np.zeros((40, 40, 3), np.uint8))
    with pytest.raises(InputError, match="expected dtype uint8"):
        check_gray(np.zeros((40, 40), np.float32))
    with pytest.raises(InputError, match="smaller than 32x32"):
        check_gray(np.zeros((20, 40), np.uint8))


def test_classical_heatmap():
    img = np.zeros((64, 64), np.uint8)
    img[20:44, 20:44] = 200
    for kind in ("shi", "harris"):
        hm = ClassicalHeatmap(kind)(img)
        assert hm.shape == img.shape and 0 <= hm.min() and hm.max() <= 1
        y, x = np.unravel_index(np.argmax(hm), hm.shape)
        assert min(abs(y - 20), abs(y - 43)) <= 2 and min(abs(x - 20), abs(x - 43)) <= 2
    with pytest.raises(InputError, match="'sift' is not 'shi' or 'harris'"):
        ClassicalHeatmap("sift")


def test_shipped_model_loads_by_default():
    if not default_model_path().is_file():
        pytest.skip("no shipped model yet")
    m = OnnxHeatmapModel()
    hm = m(_image(480, 640))
    assert hm.shape == (480, 640) and np.isfinite(hm).all() and 0 <= hm.min() and hm.max() <= 1


def test_resample_logits_identity_and_stride_centres():
    from fpc_ros.core.heatmap import resample_logits
    lg = np.arange(12, dtype=np.float32).reshape(3, 4)
    np.testing.assert_array_equal(resample_logits(lg, 1, (3, 4), (3, 4)), lg)
    # stride 4, same-size network image: cell (i, j) lands on pixel (4j + 1.5, 4i + 1.5)
    up = resample_logits(lg, 4, (12, 16), (12, 16), cv2_interp("linear"))
    assert up.shape == (12, 16)
    # (lg is linear in i, j, so the bilinear value at a cell centre is exactly the cell's logit)
    np.testing.assert_allclose(up[5:7, 5:7].mean(), lg[1, 1], atol=1e-5)
    np.testing.assert_allclose(up[5:7, 9:11].mean(), lg[1, 2], atol=1e-5)
    # network image twice the input: stride 4 there is stride 2 here, centres at 2j + 0.5
    up2 = resample_logits(lg, 4, (12, 16), (6, 8), cv2_interp("linear"))
    assert up2.shape == (6, 8)
    np.testing.assert_allclose(up2[2:4, 2:4].mean(), lg[1, 1], atol=1e-5)
    np.testing.assert_allclose(up2[2:4, 4:6].mean(), lg[1, 2], atol=1e-5)


def cv2_interp(name):
    import cv2
    return {"linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC}[name]


@pytest.mark.parametrize("scale", [1.5, 2.0, 0.75])
def test_input_scale_runs_the_network_on_the_resized_image(tiny_model, scale):
    import cv2
    from fpc_ros.core.heatmap import resample_logits, scale_for_network
    path, _net = tiny_model
    img = _image(64, 96)
    m = OnnxHeatmapModel(path, input_scale=scale)
    assert m.input_scale == scale and m.name == f"fpc_net_x{scale:g}"
    hm = m(img)
    assert hm.shape == img.shape and hm.dtype == np.float32
    big = scale_for_network(img, scale)
    assert big.shape == (round(64 * scale), round(96 * scale))
    lg, stride = OnnxHeatmapModel(path).logits(big)
    ref = 1 / (1 + np.exp(-resample_logits(lg, stride, big.shape, img.shape, cv2.INTER_CUBIC)))
    np.testing.assert_allclose(hm, ref, atol=1e-5)


def test_input_scale_one_is_the_plain_model(tiny_model):
    img = _image(64, 96)
    np.testing.assert_array_equal(OnnxHeatmapModel(tiny_model[0], input_scale=1.0)(img),
                                  OnnxHeatmapModel(tiny_model[0])(img))


def test_input_scale_errors(tiny_model):
    for bad in (0.1, 5.0, "2"):
        with pytest.raises(ModelError, match=r"input_scale: must be a number in \[0.25, 4.0\]"):
            OnnxHeatmapModel(tiny_model[0], input_scale=bad)


@pytest.fixture(scope="module")
def ranged_model(tmp_path_factory):
    """The tiny FPC-Net with its head's BatchNorm rescaled so the logits span about -10..10 (the
    random net's whole map is otherwise 0.0105-0.0107 after the sigmoid: any resampling error hides)."""
    torch = pytest.importorskip("torch")
    from fpc_ros.train.export import export_onnx
    from fpc_ros.train.network import FPCNet

    torch.manual_seed(0)
    net = FPCNet()
    net.train()
    with torch.no_grad():
        for _ in range(2):
            net(torch.rand(2, 1, 64, 96))
    net.eval()
    bn = net.head[1]
    with torch.no_grad():
        y = net(torch.from_numpy(_image(64, 96) / np.float32(255))[None, None])
        k = 3.0 / float(y.std())
        bn.bias.copy_(-k * (float(y.mean()) - bn.bias))
        bn.weight.mul_(k)
    path = tmp_path_factory.mktemp("ranged") / "ranged.onnx"
    export_onnx(net, path, check_sizes=((64, 96),))
    return path, net


def _torch_heatmap(net, img_float, out_hw, factor):
    """sigmoid(bicubic upsampling x factor of the net's stride-4 logits), cropped: the reference."""
    torch = pytest.importorskip("torch")
    import torch.nn.functional as F
    with torch.no_grad():
        lg = net(torch.from_numpy(img_float)[None, None])
        up = F.interpolate(lg, scale_factor=factor, mode="bicubic", align_corners=False)
        return torch.sigmoid(up)[0, 0, :out_hw[0], :out_hw[1]].numpy()


def test_heatmap_with_a_real_dynamic_range_equals_torch(ranged_model):
    import cv2
    path, net = ranged_model
    img = _image(64, 96, seed=3)
    hm = OnnxHeatmapModel(path)(img)
    ref = _torch_heatmap(net, img / np.float32(255), img.shape, 4)
    assert ref.max() - ref.min() > 0.9                    # a real range this time
    tol = 2e-3
    np.testing.assert_allclose(hm, ref, atol=tol)
    # the tolerance does resolve a half-pixel shift of the resampling
    shifted = cv2.warpAffine(ref, np.float32([[1, 0, 0.5], [0, 1, 0]]), (96, 64), flags=cv2.INTER_CUBIC,
                             borderMode=cv2.BORDER_REPLICATE)
    assert np.abs(shifted - ref)[4:-4, 4:-4].max() > 10 * tol


def test_input_scale_two_against_an_independent_reference(ranged_model):
    """input_scale 2: the network on the image enlarged by cv2 (bilinear), its logits upsampled x2 by
    torch's bicubic: a stride-4 cell centre 4i + 1.5 of the enlarged image is input pixel 2i + 0.5."""
    import cv2
    path, net = ranged_model
    img = _image(64, 96, seed=4)
    hm = OnnxHeatmapModel(path, input_scale=2.0)(img)
    big = cv2.resize(img, (192, 128), interpolation=cv2.INTER_LINEAR)
    ref = _torch_heatmap(net, big / np.float32(255), img.shape, 2)
    assert ref.max() - ref.min() > 0.9
    np.testing.assert_allclose(hm, ref, atol=2e-3)


def test_sigmoid_is_the_tanh_form_bit_for_bit_and_a_new_array():
    from fpc_ros.core.heatmap import sigmoid
    rng = np.random.default_rng(4)
    x = np.concatenate([rng.normal(0, 6, 5003), [0.0, -0.0, 1e-8, 40.0, -40.0, 1e4, -1e4, 88.0, -104.0]])
    x32 = x.astype(np.float32).reshape(-1, 7)
    ref = (0.5 * (np.tanh(0.5 * x32) + 1.0)).astype(np.float32)
    before = x32.copy()
    for inp in (x32, x32[:, 1:6], np.asfortranarray(x32)):  # contiguous, a crop (as of the padded logits), Fortran
        y = sigmoid(inp)
        assert y.dtype == np.float32 and not np.shares_memory(y, inp)
        np.testing.assert_array_equal(y, ref[:, 1:6] if inp.shape[1] == 5 else ref)
    np.testing.assert_array_equal(x32, before)
    x64 = x.reshape(-1, 7)
    np.testing.assert_array_equal(sigmoid(x64), (0.5 * (np.tanh(0.5 * x64) + 1.0)).astype(np.float32))
    assert 0.0 <= sigmoid(x32).min() and sigmoid(x32).max() <= 1.0


def test_network_input_is_gray_over_255_padded_by_reflection():
    import cv2
    from fpc_ros.core.heatmap import network_input
    img = _image(70, 101)
    x = network_input(img)
    assert x.shape == (1, 1, 96, 128) and x.dtype == np.float32
    pad = cv2.copyMakeBorder(img, 0, 26, 0, 27, cv2.BORDER_REFLECT_101)
    np.testing.assert_array_equal(x[0, 0], pad.astype(np.float32) * (1.0 / 255.0))
    np.testing.assert_array_equal(network_input(img[:64, :96])[0, 0], img[:64, :96].astype(np.float32) * (1.0 / 255.0))


@pytest.fixture(scope="module")
def identity_model(tmp_path_factory):
    """image -> heatmap = 3 * image, a stride-1 ONNX graph built without torch (runs in the mutation benchmark)."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper
    x = helper.make_tensor_value_info("image", TensorProto.FLOAT, ["n", "c", "h", "w"])
    y = helper.make_tensor_value_info("heatmap", TensorProto.FLOAT, None)
    s = helper.make_tensor("s", TensorProto.FLOAT, [], [3.0])
    g = helper.make_graph([helper.make_node("Mul", ["image", "s"], ["heatmap"])], "t", [x], [y], initializer=[s])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    path = tmp_path_factory.mktemp("identity") / "identity.onnx"
    onnx.save(m, str(path))
    return path


def test_session_workers_do_not_spin(identity_model):
    """Idle intra-op threads block (they spun ~70 ms of CPU per KITTI frame at 2 threads)."""
    m = OnnxHeatmapModel(identity_model, threads=2)
    assert m.session.get_session_options().get_session_config_entry("session.intra_op.allow_spinning") == "0"


@pytest.mark.parametrize("shape", [(64, 96), (70, 101)])
def test_stride_one_heatmap_is_the_sigmoid_of_the_cropped_logits(identity_model, shape):
    """A stride-1 head: the heatmap is the sigmoid of the padded logits' crop, bit for bit (the crop is not
    copied first), as resample_logits' identity path gives it."""
    from fpc_ros.core.heatmap import network_input, resample_logits
    img = _image(*shape)
    m = OnnxHeatmapModel(identity_model)
    lg, stride = m.logits(img)
    assert stride == 1 and lg.shape == network_input(img).shape[2:]
    np.testing.assert_array_equal(lg, 3 * network_input(img)[0, 0])
    ref = (0.5 * (np.tanh(0.5 * resample_logits(lg, 1, shape, shape)) + 1.0)).astype(np.float32)
    hm = m(img)
    assert hm.shape == shape and hm.flags.c_contiguous
    np.testing.assert_array_equal(hm, ref)


@pytest.mark.parametrize("stride", [2, 4])
def test_strided_heatmap_is_resampled_to_the_input_not_cropped(tmp_path, stride):
    """A stride-2 or 4 head at input scale 1 (network image = input image): the logits are resampled to the
    input's pixels; the stride-1 crop shortcut must not take them."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper
    from fpc_ros.core.heatmap import resample_logits, sigmoid
    x = helper.make_tensor_value_info("image", TensorProto.FLOAT, ["n", "c", "h", "w"])
    y = helper.make_tensor_value_info("heatmap", TensorProto.FLOAT, None)
    node = helper.make_node("AveragePool", ["image"], ["heatmap"], kernel_shape=[stride, stride], strides=[stride, stride])
    m = helper.make_model(helper.make_graph([node], "t", [x], [y]), opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    onnx.save(m, str(tmp_path / "pool.onnx"))
    model = OnnxHeatmapModel(tmp_path / "pool.onnx")
    img = _image(64, 96)
    lg, st = model.logits(img)
    assert st == stride
    hm = model(img)
    assert hm.shape == img.shape
    np.testing.assert_array_equal(hm, sigmoid(resample_logits(lg, stride, img.shape, img.shape)))
