"""heatmap.py without torch (issue 18, mutation benchmark): tiny ONNX graphs built with onnx.helper
whose outputs are known in closed form (average pooling, identity), and references written here for
the padding, the resampling geometry, the sigmoid and the classical response. Fast: this file is in
the mutation benchmark's list for heatmap.py.
"""
import cv2
import numpy as np
import pytest

from fpc_ros.core.heatmap import (ClassicalHeatmap, OnnxHeatmapModel, check_gray, network_input, resample_logits,
                                  scale_for_network, sigmoid)
from fpc_ros.errors import InputError, ModelError

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper  # noqa: E402


def _model(path, stride=4, in_name="image", out_name="heatmap", fixed=None, rank=4, scale=1.0):
    """image [1, 1, H, W] -> heatmap = scale * average pool (stride x stride) of the image (Identity for 1)."""
    dims = fixed if fixed is not None else ["n", "c", "h", "w"][:rank]
    x = helper.make_tensor_value_info(in_name, TensorProto.FLOAT, dims[:rank] if fixed is None else fixed)
    y = helper.make_tensor_value_info(out_name, TensorProto.FLOAT, None if rank == 4 else [None] * rank)
    nodes = []
    if stride == 1:
        nodes.append(helper.make_node("Identity", [in_name], ["p"]))
    else:
        nodes.append(helper.make_node("AveragePool", [in_name], ["p"], kernel_shape=[stride, stride],
                                      strides=[stride, stride]))
    s = helper.make_tensor("s", TensorProto.FLOAT, [], [scale])
    nodes.append(helper.make_node("Mul", ["p", "s"], [out_name]))
    g = helper.make_graph(nodes, "t", [x], [y], initializer=[s])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    onnx.save(m, str(path))
    return path


def _img(h, w, seed=0):
    return cv2.GaussianBlur(np.random.default_rng(seed).integers(0, 256, (h, w), dtype=np.uint8), (5, 5), 1.0)


# ------------------------------------------------------------------------------------------ pure functions
def test_sigmoid_values_dtype_and_no_overflow():
    x = np.array([-1000.0, -30.0, -2.0, 0.0, 0.5, 3.0, 1000.0])
    with np.errstate(all="raise"):
        y = sigmoid(x)
    assert y.dtype == np.float32
    np.testing.assert_allclose(y, 1.0 / (1.0 + np.exp(-np.clip(x, -700, 700))), rtol=1e-6, atol=1e-12)
    assert y[3] == 0.5 and y[0] == 0.0 and y[-1] == 1.0


@pytest.mark.parametrize("h,w", [(64, 96), (70, 101), (33, 32), (32, 63)])
def test_network_input_pads_by_reflection_to_multiples_of_32(h, w):
    img = _img(h, w)
    x = network_input(img)
    H, W = -(-h // 32) * 32, -(-w // 32) * 32
    assert x.shape == (1, 1, H, W) and x.dtype == np.float32
    ref = np.pad(img, ((0, H - h), (0, W - w)), mode="reflect").astype(np.float32) * np.float32(1 / 255)
    np.testing.assert_array_equal(x[0, 0], ref)
    assert x.max() <= 1.0


def test_scale_for_network_sizes_and_filters():
    img = _img(64, 96)
    assert scale_for_network(img, 1.0) is img
    up = scale_for_network(img, 1.5)
    np.testing.assert_array_equal(up, cv2.resize(img, (144, 96), interpolation=cv2.INTER_LINEAR))
    down = scale_for_network(img, 0.75)
    np.testing.assert_array_equal(down, cv2.resize(img, (72, 48), interpolation=cv2.INTER_AREA))
    # rounding of odd sizes, and the 32-pixel floor
    assert scale_for_network(_img(70, 101), 1.25).shape == (round(70 * 1.25), round(101 * 1.25))
    assert scale_for_network(_img(40, 50), 0.25).shape == (32, 32)
    assert scale_for_network(_img(40, 200), 0.25).shape == (32, 50)


def _bilinear_replicate(a, u, v):
    """a sampled at (column u, row v), bilinear, coordinates clamped into the array (replicate)."""
    h, w = a.shape
    u, v = np.clip(u, 0, w - 1), np.clip(v, 0, h - 1)
    x0, y0 = np.minimum(np.floor(u).astype(int), w - 2), np.minimum(np.floor(v).astype(int), h - 2)
    fu, fv = u - x0, v - y0
    return ((1 - fv) * ((1 - fu) * a[y0, x0] + fu * a[y0, x0 + 1]) + fv * ((1 - fu) * a[y0 + 1, x0] + fu * a[y0 + 1, x0 + 1]))


@pytest.mark.parametrize("stride,net,out", [(4, (64, 96), (64, 96)), (4, (96, 144), (64, 96)), (4, (48, 72), (64, 96)),
                                            (2, (64, 96), (60, 90)), (2, (64, 96), (64, 96)), (1, (64, 96), (50, 70)), (8, (64, 96), (64, 96))])
def test_resample_logits_geometry_against_a_reference(stride, net, out):
    """Cell i of a stride-s head is network pixel s i + (s - 1) / 2; network pixel u is input pixel
    (u + 0.5) W / W' - 0.5. On a plane of logits bilinear resampling is exact up to OpenCV's 1/32 px
    position grid, so the reference is the plane at the mapped positions."""
    hn, wn = net
    lh, lw = -(-hn // 32) * 32 // stride, -(-wn // 32) * 32 // stride
    jj, ii = np.meshgrid(np.arange(lw, dtype=np.float64), np.arange(lh, dtype=np.float64))
    lg = (0.7 * jj - 0.4 * ii + 3.0).astype(np.float32)
    got = resample_logits(lg, stride, net, out, cv2.INTER_LINEAR)
    assert got.shape == out and got.dtype == np.float32
    h, w = out
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    un, vn = (x + 0.5) * wn / w - 0.5, (y + 0.5) * hn / h - 0.5
    cu, cv = (un - (stride - 1) / 2) / stride, (vn - (stride - 1) / 2) / stride
    ref = _bilinear_replicate(lg.astype(np.float64), cu, cv)
    # a step of the 1/32 px grid moves a plane of slope 0.7 / cell by at most 0.7 / 32 per axis
    np.testing.assert_allclose(got, ref, atol=(0.7 + 0.4) / 32 * max(1.0, wn / w / stride) + 1e-4)


def test_shipped_model_paths():
    from fpc_ros.core.heatmap import default_model_path, paper_model_path
    d, p = default_model_path(), paper_model_path()
    assert d.name == "fpc_net.onnx" and p.name == "fpc_net_paper.onnx"
    assert d.parent == p.parent and d.parent.name == "models" and d.parent.parent.name == "fpc_ros"


def test_sobel_size_changes_the_minimum_eigenvalue():
    """cv2's own contract, which test_classical_response relies on to tell ksize 3 from 5."""
    f = _img(48, 64, seed=2).astype(np.float32) * (1.0 / 255.0)
    assert np.abs(cv2.cornerMinEigenVal(f, 3, ksize=3) - cv2.cornerMinEigenVal(f, 3, ksize=5)).max() > 1e-3


def test_resample_logits_identity_is_a_contiguous_crop():
    lg = np.arange(64 * 96, dtype=np.float32).reshape(64, 96)
    out = resample_logits(lg, 1, (60, 90), (60, 90))
    assert out.flags["C_CONTIGUOUS"] and out.shape == (60, 90)
    np.testing.assert_array_equal(out, lg[:60, :90])
    # the bicubic default: a constant stays constant, and it is not the linear result on a curved map
    c = np.full((16, 24), 2.5, np.float32)
    np.testing.assert_allclose(resample_logits(c, 4, (64, 96), (64, 96)), 2.5, atol=1e-6)
    jj, ii = np.meshgrid(np.arange(24.0), np.arange(16.0))
    q = ((jj - 11) ** 2 / 10 + (ii - 7) ** 2 / 5).astype(np.float32)
    assert np.abs(resample_logits(q, 4, (64, 96), (64, 96)) - resample_logits(q, 4, (64, 96), (64, 96),
                                                                               cv2.INTER_LINEAR)).max() > 1e-3


def test_check_gray_messages_and_limits():
    with pytest.raises(InputError, match=r"^image: expected a numpy array, got list$"):
        check_gray([[0] * 40] * 40)
    with pytest.raises(InputError, match=r"^left: expected a gray \(H, W\) image, got shape \(40, 40, 3\)$"):
        check_gray(np.zeros((40, 40, 3), np.uint8), "left")
    with pytest.raises(InputError, match=r"^image: expected dtype uint8, got uint16$"):
        check_gray(np.zeros((40, 40), np.uint16))
    with pytest.raises(InputError, match=r"^image: 40x31 is smaller than 32x32$"):
        check_gray(np.zeros((31, 40), np.uint8))
    with pytest.raises(InputError, match=r"^image: 31x40 is smaller than 32x32$"):
        check_gray(np.zeros((40, 31), np.uint8))
    ok = check_gray(np.zeros((32, 32), np.uint8))
    assert ok.shape == (32, 32)
    strided = _img(64, 96)[:, ::2]
    out = check_gray(strided)
    assert out.flags["C_CONTIGUOUS"] and np.array_equal(out, strided)


@pytest.mark.parametrize("kind,block,ksize,k", [("shi", 3, 3, 0.04), ("harris", 3, 3, 0.04), ("shi", 5, 3, 0.04),
                                                ("shi", 3, 5, 0.04),
                                                ("harris", 2, 5, 0.1)])
def test_classical_response_is_the_compressed_corner_measure(kind, block, ksize, k):
    img = _img(48, 64, seed=2)
    hm = ClassicalHeatmap(kind, block, ksize, k)(img) if (block, ksize, k) != (3, 3, 0.04) else ClassicalHeatmap(kind)(img)
    f = img.astype(np.float32) * (1.0 / 255.0)
    r = cv2.cornerMinEigenVal(f, block, ksize=ksize) if kind == "shi" else cv2.cornerHarris(f, block, ksize, k)
    r = np.maximum(r, 0)
    np.testing.assert_allclose(hm, r / (r + np.float32(1e-3)), rtol=1e-6, atol=1e-9)
    assert hm.dtype == np.float32 and hm.min() >= 0 and hm.max() < 1
    assert ClassicalHeatmap(kind).name == f"classical_{kind}"
    if kind == "harris":
        assert (cv2.cornerHarris(f, block, ksize, k) < 0).any()  # negative responses are clipped to 0
        assert hm.min() == 0.0


# ------------------------------------------------------------------------------------------ ONNX wrapper
@pytest.fixture(scope="module")
def pool4(tmp_path_factory):
    return _model(tmp_path_factory.mktemp("m") / "pool4.onnx", stride=4, scale=8.0)


def _pool(a, s):
    h, w = a.shape
    return a.reshape(h // s, s, w // s, s).mean(axis=(1, 3))


@pytest.mark.parametrize("stride", [1, 2, 4, 8])
def test_logits_and_stride_from_the_shapes(tmp_path, stride):
    m = OnnxHeatmapModel(_model(tmp_path / f"s{stride}.onnx", stride=stride))
    img = _img(70, 101)
    lg, s = m.logits(img)
    assert s == stride and isinstance(s, int)
    x = network_input(img)[0, 0]
    np.testing.assert_allclose(lg, _pool(x, stride) if stride > 1 else x, rtol=1e-6)


def test_heatmap_is_the_sigmoid_of_the_resampled_logits(pool4):
    img = _img(70, 101)
    for up, interp in (("bicubic", cv2.INTER_CUBIC), ("bilinear", cv2.INTER_LINEAR)):
        m = OnnxHeatmapModel(pool4, upsample=up)
        hm = m(img)
        lg = 8.0 * _pool(network_input(img)[0, 0], 4)
        ref = sigmoid(resample_logits(lg.astype(np.float32), 4, img.shape, img.shape, interp))
        assert hm.shape == img.shape and hm.dtype == np.float32
        np.testing.assert_allclose(hm, ref, atol=1e-6)
    a, b = OnnxHeatmapModel(pool4)(img), OnnxHeatmapModel(pool4, upsample="bilinear")(img)
    assert np.abs(a - b).max() > 1e-4  # the two filters differ on this image


@pytest.mark.parametrize("scale", [1.25, 2.0, 0.5])
def test_input_scale_resizes_then_maps_back(pool4, scale):
    img = _img(64, 96)
    m = OnnxHeatmapModel(pool4, input_scale=scale)
    assert m.input_scale == scale and isinstance(m.input_scale, float) and m.name == f"fpc_net_x{scale:g}"
    big = scale_for_network(img, scale)
    lg = 8.0 * _pool(network_input(big)[0, 0], 4)
    ref = sigmoid(resample_logits(lg.astype(np.float32), 4, big.shape, img.shape, cv2.INTER_CUBIC))
    np.testing.assert_allclose(m(img), ref, atol=1e-6)
    assert OnnxHeatmapModel(pool4, input_scale=1).name == "fpc_net"


@pytest.mark.parametrize("scale", [1.0, 1.5, 0.5])
def test_stride_one_heads_map_an_enlarged_input_back(tmp_path, scale):
    """A full-resolution (stride 1) head on an input enlarged by input_scale: its logits are resampled
    back to the image, not cropped (the crop shortcut holds only when the network saw the image as is)."""
    path = _model(tmp_path / "id.onnx", stride=1, scale=8.0)
    img = _img(64, 96)
    m = OnnxHeatmapModel(path, input_scale=scale)
    big = scale_for_network(img, scale)
    lg = 8.0 * network_input(big)[0, 0]
    ref = sigmoid(resample_logits(lg.astype(np.float32), 1, big.shape, img.shape, cv2.INTER_CUBIC))
    hm = m(img)
    assert hm.shape == img.shape
    np.testing.assert_allclose(hm, ref, atol=1e-6)
    if scale == 1.0:
        np.testing.assert_array_equal(hm, sigmoid(lg[:64, :96]))


def test_session_settings(pool4):
    m = OnnxHeatmapModel(pool4, threads=3)
    so = m.session.get_session_options()
    assert so.intra_op_num_threads == 3 and so.inter_op_num_threads == 1
    import onnxruntime as ort
    assert so.graph_optimization_level == ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    assert m.session.get_providers() == ["CPUExecutionProvider"]
    assert OnnxHeatmapModel(pool4).session.get_session_options().intra_op_num_threads == 2
    assert m.path == pool4


def test_constructor_errors_name_the_problem(tmp_path, pool4):
    for bad in (0.2, 4.5, "2", None):
        with pytest.raises(ModelError, match=r"^input_scale: must be a number in \[0\.25, 4\.0\], got "):
            OnnxHeatmapModel(pool4, input_scale=bad)
    for edge in (0.25, 4.0):
        assert OnnxHeatmapModel(pool4, input_scale=edge).input_scale == edge
    with pytest.raises(ModelError, match=rf"^{tmp_path / 'no.onnx'}: model file not found$"):
        OnnxHeatmapModel(tmp_path / "no.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ModelError, match=rf"^{tmp_path / 'junk.onnx'}: onnxruntime cannot load it: "):
        OnnxHeatmapModel(tmp_path / "junk.onnx")
    with pytest.raises(ModelError, match=r"^upsample: 'area' is not 'bicubic' or 'bilinear'$"):
        OnnxHeatmapModel(pool4, upsample="area")
    with pytest.raises(ModelError, match=r"^providers: 'gpu' is not 'cpu' or 'cuda'$"):
        OnnxHeatmapModel(pool4, providers="gpu")
    import onnxruntime as ort
    if "CUDAExecutionProvider" not in ort.get_available_providers():
        with pytest.raises(ModelError, match=r"^providers: CUDA was asked for but onnxruntime offers only \["):
            OnnxHeatmapModel(pool4, providers="cuda")
    with pytest.raises(ModelError, match=r"expected one rank-4 input 'image', got \[\('x', "):
        OnnxHeatmapModel(_model(tmp_path / "in.onnx", in_name="x"))
    with pytest.raises(ModelError, match=r"expected a rank-4 output 'heatmap', got \[\('logits', "):
        OnnxHeatmapModel(_model(tmp_path / "out.onnx", out_name="logits"))
    with pytest.raises(ModelError, match=r"expected one rank-4 input 'image', got \[\('image', \['n', 'c', 'h'\]\)\]"):
        OnnxHeatmapModel(_model(tmp_path / "r3.onnx", stride=1, rank=3))


def test_run_errors_name_the_sizes(tmp_path):
    m = OnnxHeatmapModel(_model(tmp_path / "fixed.onnx", fixed=[1, 1, 64, 96]))
    assert m.logits(_img(64, 96))[1] == 4
    with pytest.raises(ModelError, match=r"cannot run it on a 128x64 input \(model input \[1, 1, 64, 96\]\): "
                                         r"\[ONNXRuntimeError\]"):
        m.logits(_img(64, 128))
    # a pooling of 3 on a 32-multiple input: output 21x10 for 64x32, no stride of 1, 2, 4 or 8
    p3 = tmp_path / "p3.onnx"
    _model(p3, stride=3)
    with pytest.raises(ModelError, match=r"output 10x21 for input 32x64 is not a stride of 1, 2, 4 or 8$"):
        OnnxHeatmapModel(p3).logits(_img(64, 32))
    # unequal strides per axis
    g = helper.make_graph([helper.make_node("AveragePool", ["image"], ["heatmap"], kernel_shape=[2, 4],
                                            strides=[2, 4])], "t",
                          [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["n", "c", "h", "w"])],
                          [helper.make_tensor_value_info("heatmap", TensorProto.FLOAT, None)])
    mm = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
    mm.ir_version = 8
    onnx.save(mm, str(tmp_path / "uneq.onnx"))
    with pytest.raises(ModelError, match=r"output 16x32 for input 64x64 is not a stride"):
        OnnxHeatmapModel(tmp_path / "uneq.onnx").logits(_img(64, 64))
