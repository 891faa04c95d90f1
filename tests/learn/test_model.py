"""Tests for pipeline.learn.model: torchvision-compatible ResNet-18, the correlation layer, LCCNet, the weights
loader."""

from __future__ import annotations

import pytest
import torch

from pipeline.config import Config, ModelConfig, PrecomputeConfig
from pipeline.learn.model import (
    LCCNet,
    LidarResNetEncoder,
    ResNetEncoder,
    WeightsError,
    correlation,
    load_torchvision_weights,
    scaled_channels,
)

# --------------------------------------------------------------------------------------------------
# torchvision's resnet18 state dict (torchvision.models.resnet18().state_dict()) without fc.weight / fc.bias,
# written out from torchvision's structure: stem conv1/bn1, layer1..layer4 of two BasicBlocks (conv1, bn1, conv2,
# bn2, and downsample.0 = conv1x1, downsample.1 = BN in the first block of layer2..layer4).

TORCHVISION_RESNET18_KEYS = [
    "conv1.weight",
    "bn1.weight", "bn1.bias", "bn1.running_mean", "bn1.running_var", "bn1.num_batches_tracked",
    "layer1.0.conv1.weight",
    "layer1.0.bn1.weight", "layer1.0.bn1.bias", "layer1.0.bn1.running_mean", "layer1.0.bn1.running_var", "layer1.0.bn1.num_batches_tracked",  # noqa: E501
    "layer1.0.conv2.weight",
    "layer1.0.bn2.weight", "layer1.0.bn2.bias", "layer1.0.bn2.running_mean", "layer1.0.bn2.running_var", "layer1.0.bn2.num_batches_tracked",  # noqa: E501
    "layer1.1.conv1.weight",
    "layer1.1.bn1.weight", "layer1.1.bn1.bias", "layer1.1.bn1.running_mean", "layer1.1.bn1.running_var", "layer1.1.bn1.num_batches_tracked",  # noqa: E501
    "layer1.1.conv2.weight",
    "layer1.1.bn2.weight", "layer1.1.bn2.bias", "layer1.1.bn2.running_mean", "layer1.1.bn2.running_var", "layer1.1.bn2.num_batches_tracked",  # noqa: E501
    "layer2.0.conv1.weight",
    "layer2.0.bn1.weight", "layer2.0.bn1.bias", "layer2.0.bn1.running_mean", "layer2.0.bn1.running_var", "layer2.0.bn1.num_batches_tracked",  # noqa: E501
    "layer2.0.conv2.weight",
    "layer2.0.bn2.weight", "layer2.0.bn2.bias", "layer2.0.bn2.running_mean", "layer2.0.bn2.running_var", "layer2.0.bn2.num_batches_tracked",  # noqa: E501
    "layer2.0.downsample.0.weight",
    "layer2.0.downsample.1.weight", "layer2.0.downsample.1.bias", "layer2.0.downsample.1.running_mean", "layer2.0.downsample.1.running_var", "layer2.0.downsample.1.num_batches_tracked",  # noqa: E501
    "layer2.1.conv1.weight",
    "layer2.1.bn1.weight", "layer2.1.bn1.bias", "layer2.1.bn1.running_mean", "layer2.1.bn1.running_var", "layer2.1.bn1.num_batches_tracked",  # noqa: E501
    "layer2.1.conv2.weight",
    "layer2.1.bn2.weight", "layer2.1.bn2.bias", "layer2.1.bn2.running_mean", "layer2.1.bn2.running_var", "layer2.1.bn2.num_batches_tracked",  # noqa: E501
    "layer3.0.conv1.weight",
    "layer3.0.bn1.weight", "layer3.0.bn1.bias", "layer3.0.bn1.running_mean", "layer3.0.bn1.running_var", "layer3.0.bn1.num_batches_tracked",  # noqa: E501
    "layer3.0.conv2.weight",
    "layer3.0.bn2.weight", "layer3.0.bn2.bias", "layer3.0.bn2.running_mean", "layer3.0.bn2.running_var", "layer3.0.bn2.num_batches_tracked",  # noqa: E501
    "layer3.0.downsample.0.weight",
    "layer3.0.downsample.1.weight", "layer3.0.downsample.1.bias", "layer3.0.downsample.1.running_mean", "layer3.0.downsample.1.running_var", "layer3.0.downsample.1.num_batches_tracked",  # noqa: E501
    "layer3.1.conv1.weight",
    "layer3.1.bn1.weight", "layer3.1.bn1.bias", "layer3.1.bn1.running_mean", "layer3.1.bn1.running_var", "layer3.1.bn1.num_batches_tracked",  # noqa: E501
    "layer3.1.conv2.weight",
    "layer3.1.bn2.weight", "layer3.1.bn2.bias", "layer3.1.bn2.running_mean", "layer3.1.bn2.running_var", "layer3.1.bn2.num_batches_tracked",  # noqa: E501
    "layer4.0.conv1.weight",
    "layer4.0.bn1.weight", "layer4.0.bn1.bias", "layer4.0.bn1.running_mean", "layer4.0.bn1.running_var", "layer4.0.bn1.num_batches_tracked",  # noqa: E501
    "layer4.0.conv2.weight",
    "layer4.0.bn2.weight", "layer4.0.bn2.bias", "layer4.0.bn2.running_mean", "layer4.0.bn2.running_var", "layer4.0.bn2.num_batches_tracked",  # noqa: E501
    "layer4.0.downsample.0.weight",
    "layer4.0.downsample.1.weight", "layer4.0.downsample.1.bias", "layer4.0.downsample.1.running_mean", "layer4.0.downsample.1.running_var", "layer4.0.downsample.1.num_batches_tracked",  # noqa: E501
    "layer4.1.conv1.weight",
    "layer4.1.bn1.weight", "layer4.1.bn1.bias", "layer4.1.bn1.running_mean", "layer4.1.bn1.running_var", "layer4.1.bn1.num_batches_tracked",  # noqa: E501
    "layer4.1.conv2.weight",
    "layer4.1.bn2.weight", "layer4.1.bn2.bias", "layer4.1.bn2.running_mean", "layer4.1.bn2.running_var", "layer4.1.bn2.num_batches_tracked",  # noqa: E501
]

# Convolution weight shapes (out, in, kh, kw); every BatchNorm tensor has the out channels of the conv before it
# (bn1 <- conv1, layerX.Y.bnN <- layerX.Y.convN, downsample.1 <- downsample.0), num_batches_tracked is a scalar.
TORCHVISION_RESNET18_CONV_SHAPES = {
    "conv1.weight": (64, 3, 7, 7),
    "layer1.0.conv1.weight": (64, 64, 3, 3),
    "layer1.0.conv2.weight": (64, 64, 3, 3),
    "layer1.1.conv1.weight": (64, 64, 3, 3),
    "layer1.1.conv2.weight": (64, 64, 3, 3),
    "layer2.0.conv1.weight": (128, 64, 3, 3),
    "layer2.0.conv2.weight": (128, 128, 3, 3),
    "layer2.0.downsample.0.weight": (128, 64, 1, 1),
    "layer2.1.conv1.weight": (128, 128, 3, 3),
    "layer2.1.conv2.weight": (128, 128, 3, 3),
    "layer3.0.conv1.weight": (256, 128, 3, 3),
    "layer3.0.conv2.weight": (256, 256, 3, 3),
    "layer3.0.downsample.0.weight": (256, 128, 1, 1),
    "layer3.1.conv1.weight": (256, 256, 3, 3),
    "layer3.1.conv2.weight": (256, 256, 3, 3),
    "layer4.0.conv1.weight": (512, 256, 3, 3),
    "layer4.0.conv2.weight": (512, 512, 3, 3),
    "layer4.0.downsample.0.weight": (512, 256, 1, 1),
    "layer4.1.conv1.weight": (512, 512, 3, 3),
    "layer4.1.conv2.weight": (512, 512, 3, 3),
}


def _expected_shape(key: str) -> tuple[int, ...]:
    if key in TORCHVISION_RESNET18_CONV_SHAPES:
        return TORCHVISION_RESNET18_CONV_SHAPES[key]
    if key.endswith(".num_batches_tracked"):
        return ()
    module = key.rsplit(".", 1)[0]
    conv = module.replace("bn", "conv") if not module.endswith("downsample.1") else module[:-1] + "0"
    return (TORCHVISION_RESNET18_CONV_SHAPES[conv + ".weight"][0],)


def _torchvision_state(*, seed: int | None = 7, batches_tracked: bool = False) -> dict[str, torch.Tensor]:
    """A torchvision-style resnet18 state dict laid out like the published ImageNet files: with fc.weight / fc.bias
    and, by default, without the num_batches_tracked counters. ``seed=None`` gives cheap placeholder values
    (stride-0 views of one number: a file of a few kB with every shape right) for the error tests."""
    gen = torch.Generator().manual_seed(seed if seed is not None else 0)
    shapes = [(k, _expected_shape(k)) for k in TORCHVISION_RESNET18_KEYS if not k.endswith(".num_batches_tracked")]
    shapes += [("fc.weight", (1000, 512)), ("fc.bias", (1000,))]
    state = {}
    for key, shape in shapes:
        if seed is None:
            state[key] = torch.ones(1).expand(shape)
        else:
            value = torch.randn(shape, generator=gen)
            state[key] = value.abs() + 0.5 if key.endswith("running_var") else value
    if batches_tracked:
        state.update({k: torch.tensor(123) for k in TORCHVISION_RESNET18_KEYS if k.endswith(".num_batches_tracked")})
    return state


@pytest.fixture(scope="module")
def torchvision_file(tmp_path_factory):
    """One random torchvision-style file (about 47 MB) shared by the tests that check loaded values."""
    state = _torchvision_state(batches_tracked=True)
    path = tmp_path_factory.mktemp("weights") / "resnet18-imagenet.pth"
    torch.save(state, path)
    return path, state


@pytest.fixture(scope="module")
def resnet18_encoder():
    return ResNetEncoder()


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    """These tensors are tiny; on a 2-core runner shared with other processes torch's 2 OpenMP threads were
    measured 50-80x slower than 1 thread (spin-waiting against the other load). One thread keeps the file fast."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# --------------------------------------------------------------------------------------------------
# ResNet encoders


def test_rgb_encoder_state_dict_is_torchvision_resnet18_minus_fc():
    encoder = ResNetEncoder()
    state = encoder.state_dict()
    assert list(state) == TORCHVISION_RESNET18_KEYS
    assert len(TORCHVISION_RESNET18_KEYS) == 120  # torchvision: 122 entries with fc.weight and fc.bias
    for key, value in state.items():
        assert tuple(value.shape) == _expected_shape(key), key
    assert encoder.out_channels == 512 and encoder.stride == 32


def test_stride16_encoder_stops_after_layer3():
    encoder = ResNetEncoder(num_stages=3)
    assert list(encoder.state_dict()) == [k for k in TORCHVISION_RESNET18_KEYS if not k.startswith("layer4.")]
    assert encoder.out_channels == 256 and encoder.stride == 16
    assert encoder(torch.rand(1, 3, 64, 96)).shape == (1, 256, 4, 6)


def test_lidar_encoder_has_a_bn_free_biased_one_channel_stem():
    encoder = LidarResNetEncoder()
    keys = list(encoder.state_dict())
    assert keys[:2] == ["conv1.weight", "conv1.bias"]
    assert not any(k.startswith("bn1.") for k in keys)
    assert keys[2:] == [k for k in TORCHVISION_RESNET18_KEYS if k.startswith("layer")]
    assert tuple(encoder.conv1.weight.shape) == (64, 1, 7, 7)
    assert isinstance(encoder.act, torch.nn.LeakyReLU) and encoder.act.negative_slope == 0.1
    assert torch.all(encoder.conv1.bias == 0)


def test_width_rule():
    assert [scaled_channels(c, 1.0) for c in (64, 128, 256, 512)] == [64, 128, 256, 512]
    assert [scaled_channels(c, 0.25) for c in (64, 128, 256, 512, 96, 32)] == [16, 32, 64, 128, 24, 8]
    assert scaled_channels(32, 0.1) == 8  # at least 8
    assert scaled_channels(100, 1.0) == 104  # nearest multiple of 8, halves up (12.5 -> 13)
    assert scaled_channels(64, 0.5) == 32
    with pytest.raises(ValueError):
        scaled_channels(64, 0.0)


def test_convolutions_are_kaiming_fan_in():
    torch.manual_seed(0)
    encoder = ResNetEncoder()
    w = encoder.layer4[1].conv2.weight  # 512 x 512 x 3 x 3
    fan_in = w.shape[1] * 9
    assert abs(w.std().item() / (2.0 / fan_in) ** 0.5 - 1.0) < 0.02
    assert abs(w.mean().item()) < 1e-3


# --------------------------------------------------------------------------------------------------
# Loading torchvision weights


def test_load_torchvision_weights_round_trip_and_no_reinitialisation(tmp_path, torchvision_file):
    _, full = torchvision_file
    state = {k: v for k, v in full.items() if not k.endswith(".num_batches_tracked")}  # as the published files
    path = tmp_path / "resnet18-published-layout.pth"
    torch.save(state, path)
    torch.manual_seed(0)
    model = LCCNet(ModelConfig(rgb_weights=str(path)), (64, 96))
    assert model.rgb_weights_loaded == str(path)
    loaded = model.rgb_encoder.state_dict()
    for key, value in state.items():
        if key.startswith("fc."):
            continue
        assert torch.equal(loaded[key], value), key  # exactly the file's values: nothing re-initialised them
    assert all(loaded[k].item() == 0 for k in loaded if k.endswith("num_batches_tracked"))
    # ... and they survive a training-mode forward/backward (only the BN running statistics move then).
    out = model(torch.rand(2, 3, 64, 96), torch.rand(2, 1, 64, 96))
    (out["translation"].sum() + out["quaternion_xyzw"].sum()).backward()
    assert torch.equal(model.rgb_encoder.conv1.weight, state["conv1.weight"])
    assert torch.equal(model.rgb_encoder.layer4[1].conv2.weight, state["layer4.1.conv2.weight"])
    # The LiDAR encoder is not touched by the RGB weights.
    assert not torch.equal(model.lidar_encoder.layer1[0].conv1.weight, state["layer1.0.conv1.weight"])


def test_load_torchvision_weights_into_encoders(torchvision_file):
    path, state = torchvision_file
    encoder = ResNetEncoder()
    assert set(load_torchvision_weights(encoder, path)) == {"fc.weight", "fc.bias"}
    assert encoder.bn1.num_batches_tracked.item() == 123
    short = ResNetEncoder(num_stages=3)
    ignored = load_torchvision_weights(short, path)
    assert set(ignored) == {"fc.weight", "fc.bias"} | {k for k in state if k.startswith("layer4.")}
    assert torch.equal(short.layer3[1].conv2.weight, state["layer3.1.conv2.weight"])
    if torch.cuda.is_available():
        gpu = ResNetEncoder().cuda()
        load_torchvision_weights(gpu, path)
        assert gpu.conv1.weight.is_cuda and torch.equal(gpu.conv1.weight.cpu(), state["conv1.weight"])


@pytest.mark.parametrize(
    "edit, fragment",
    [
        ({"layer2.0.downsample.0.weight": None}, "missing key 'layer2.0.downsample.0.weight'"),
        ({"bn1.running_mean": None, "layer1.0.bn1.bias": None}, "missing key 'bn1.running_mean' and 1 more"),
        ({"layer3.1.conv1.weight": torch.zeros(3, 3)}, "mismatched layer3.1.conv1.weight (shape (3, 3) in the file"),
        ({"layer1.0.conv1.weight": [1.0]}, "mismatched layer1.0.conv1.weight (a list, not a tensor)"),
        ({"layer1.2.conv1.weight": torch.zeros(64, 64, 3, 3)}, "unexpected key 'layer1.2.conv1.weight'"),
    ],
)
def test_weights_error_names_file_and_first_bad_key(tmp_path, resnet18_encoder, edit, fragment):
    state = _torchvision_state(seed=None)
    for key, value in edit.items():
        if value is None:
            del state[key]
        else:
            state[key] = value
    path = tmp_path / "bad.pth"
    torch.save(state, path)
    encoder = resnet18_encoder
    before = {k: v.clone() for k, v in encoder.state_dict().items()}
    with pytest.raises(WeightsError) as info:
        load_torchvision_weights(encoder, path)
    assert str(path) in str(info.value) and fragment in str(info.value)
    assert all(torch.equal(before[k], v) for k, v in encoder.state_dict().items())  # nothing half-loaded
    assert isinstance(info.value, ValueError)


def test_weights_error_on_width_missing_file_bad_content_and_lidar_encoder(tmp_path, resnet18_encoder):
    path = tmp_path / "ok.pth"
    torch.save(_torchvision_state(seed=None), path)
    assert load_torchvision_weights(resnet18_encoder, path)  # the placeholder file itself is valid
    with pytest.raises(WeightsError, match=r"width 1\.0.*width_multiplier=0\.5"):
        load_torchvision_weights(ResNetEncoder(width_multiplier=0.5), path)
    with pytest.raises(WeightsError, match="width 1.0"):
        LCCNet(ModelConfig(width_multiplier=0.25, rgb_weights=str(path)), (64, 96))
    with pytest.raises(WeightsError, match="not found.*never downloads"):
        load_torchvision_weights(resnet18_encoder, tmp_path / "absent.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a pickle")
    with pytest.raises(WeightsError, match="cannot read"):
        load_torchvision_weights(resnet18_encoder, tmp_path / "junk.pth")
    torch.save([torch.zeros(1)], tmp_path / "list.pth")
    with pytest.raises(WeightsError, match="expected a state dict"):
        load_torchvision_weights(resnet18_encoder, tmp_path / "list.pth")
    with pytest.raises(WeightsError, match="RGB ResNetEncoder"):
        load_torchvision_weights(LidarResNetEncoder(width_multiplier=0.25), path)
    # A model built without loading ignores rgb_weights (e.g. before loading a checkpoint).
    LCCNet(
        ModelConfig(width_multiplier=0.25, rgb_weights=str(tmp_path / "absent.pth")), (64, 96), load_rgb_weights=False
    )


# --------------------------------------------------------------------------------------------------
# Correlation


def correlation_reference(f1: torch.Tensor, f2: torch.Tensor, d: int) -> torch.Tensor:
    """The definition, one displacement at a time, without padding: for each (dy, dx) only the pixels whose partner
    (y + dy, x + dx) lies inside the map get sum_c f1 * f2 / C; all others stay 0."""
    b, c, h, w = f1.shape
    k = 2 * d + 1
    out = f1.new_zeros((b, k * k, h, w))
    for dy in range(-d, d + 1):
        for dx in range(-d, d + 1):
            y0, y1 = max(0, -dy), min(h, h - dy)
            x0, x1 = max(0, -dx), min(w, w - dx)
            if y0 >= y1 or x0 >= x1:
                continue
            prod = f1[:, :, y0:y1, x0:x1] * f2[:, :, y0 + dy : y1 + dy, x0 + dx : x1 + dx]
            out[:, (dy + d) * k + (dx + d), y0:y1, x0:x1] = prod.sum(1) / c
    return out


@pytest.mark.parametrize(
    "d, shape", [(4, (2, 16, 5, 7)), (2, (2, 16, 5, 7)), (4, (1, 8, 3, 12)), (2, (3, 4, 1, 1)), (4, (2, 32, 8, 16))]
)
def test_correlation_matches_reference_including_borders(d, shape):
    gen = torch.Generator().manual_seed(3)
    f1 = torch.randn(shape, generator=gen, requires_grad=True)
    f2 = torch.randn(shape, generator=gen, requires_grad=True)
    out = correlation(f1, f2, d)
    ref = correlation_reference(f1, f2, d)
    assert out.shape == (shape[0], (2 * d + 1) ** 2, shape[2], shape[3])
    torch.testing.assert_close(out, ref, atol=1e-6, rtol=0)
    grad = torch.randn(out.shape, generator=gen)
    g_out = torch.autograd.grad(out, (f1, f2), grad)
    g_ref = torch.autograd.grad(ref, (f1, f2), grad)
    for a, b in zip(g_out, g_ref):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=0)


def test_correlation_channel_order_dy_outer_dx_inner_f2_shifted():
    d, c, h, w = 2, 3, 6, 7
    f1 = torch.zeros(1, c, h, w)
    f2 = torch.zeros(1, c, h, w)
    f1[0, :, 2, 3] = 1.0
    f2[0, :, 2 + 1, 3 - 2] = 2.0  # f2 at (y + dy, x + dx) with dy = +1, dx = -2
    out = correlation(f1, f2, d)
    channel = (1 + d) * (2 * d + 1) + (-2 + d)
    assert out[0, channel, 2, 3].item() == pytest.approx(2.0)  # mean over channels: 3 * 2 / 3
    assert torch.count_nonzero(out).item() == 1


def test_correlation_gradcheck_float64():
    gen = torch.Generator().manual_seed(5)
    f1 = torch.randn(1, 2, 3, 4, dtype=torch.float64, generator=gen, requires_grad=True)
    f2 = torch.randn(1, 2, 3, 4, dtype=torch.float64, generator=gen, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: correlation(a, b, 1), (f1, f2))
    assert torch.autograd.gradcheck(lambda a, b: correlation(a, b, 4), (f1, f2), fast_mode=True)  # all borders
    g1 = torch.randn(2, 3, 4, 5, dtype=torch.float64, generator=gen, requires_grad=True)
    g2 = torch.randn(2, 3, 4, 5, dtype=torch.float64, generator=gen, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: correlation(a, b, 4), (g1, g2), fast_mode=True)
    # only one input needing a gradient
    assert torch.autograd.gradcheck(lambda a: correlation(a, f2.detach(), 1), (f1,))


def test_correlation_rejects_bad_inputs():
    with pytest.raises(ValueError, match="same shape"):
        correlation(torch.zeros(1, 2, 3, 4), torch.zeros(1, 2, 3, 5))
    with pytest.raises(ValueError, match="same shape"):
        correlation(torch.zeros(2, 3, 4), torch.zeros(2, 3, 4))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_correlation_on_cuda_matches_cpu():
    gen = torch.Generator().manual_seed(9)
    f1 = torch.randn(2, 32, 8, 16, generator=gen)
    f2 = torch.randn(2, 32, 8, 16, generator=gen)
    a, b = f1.cuda().requires_grad_(), f2.cuda().requires_grad_()
    out = correlation(a, b, 4)
    out.square().sum().backward()
    c1, c2 = f1.clone().requires_grad_(), f2.clone().requires_grad_()
    ref = correlation(c1, c2, 4)
    ref.square().sum().backward()
    torch.testing.assert_close(out.cpu(), ref, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(a.grad.cpu(), c1.grad, atol=1e-3, rtol=1e-3)
    torch.testing.assert_close(b.grad.cpu(), c2.grad, atol=1e-3, rtol=1e-3)


# --------------------------------------------------------------------------------------------------
# LCCNet

TINY = (96, 160)


def _inputs(batch: int, size=TINY, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    rgb = torch.rand(batch, 3, *size, generator=gen)
    depth = torch.rand(batch, 1, *size, generator=gen) * (torch.rand(batch, 1, *size, generator=gen) < 0.1)
    return rgb, depth


@pytest.mark.parametrize("stride, fmap", [(8, (12, 20)), (16, (6, 10)), (32, (3, 5))])
def test_lccnet_tiny_shapes(stride, fmap):
    torch.manual_seed(0)
    model = LCCNet(ModelConfig(width_multiplier=0.25), TINY, feature_stride=stride)
    assert model.feature_map_size == fmap
    assert model.decoder.out_channels == 81 + 32 + 32 + 24 + 16 + 8
    assert model.flat_features == model.decoder.out_channels * fmap[0] * fmap[1]
    rgb, depth = _inputs(3)
    out = model(rgb, depth)
    assert set(out) == {"translation", "quaternion_xyzw", "rotation_feature", "translation_feature", "fc1"}
    assert out["translation"].shape == (3, 3)
    assert out["quaternion_xyzw"].shape == (3, 4)
    assert out["rotation_feature"].shape == (3, 64)
    assert out["translation_feature"].shape == (3, 64)
    assert out["fc1"].shape == (3, 128)
    torch.testing.assert_close(out["quaternion_xyzw"].norm(dim=1), torch.ones(3), atol=1e-6, rtol=0)
    assert model.rgb_encoder(torch.zeros(1, 3, *TINY)).shape == (1, {8: 32, 16: 64, 32: 128}[stride], *fmap)


@pytest.mark.parametrize("context, extra", [("none", 0), ("lidar", 64), ("both", 128)])
def test_decoder_context_joins_the_correlation(context, extra):
    """``decoder_context`` concatenates the stride-16 feature maps (64 channels at width 0.25) to the 81 correlation
    channels; the LiDAR features then reach the head directly, so scaling the depth changes the output even where
    every correlation is zero (an all-zero RGB feature map)."""
    torch.manual_seed(0)
    model = LCCNet(ModelConfig(width_multiplier=0.25, decoder_context=context), TINY, feature_stride=16).eval()
    assert model.decoder.convs[0].in_channels == 81 + extra
    assert model.flat_features == (81 + extra + 32 + 32 + 24 + 16 + 8) * 6 * 10
    _, depth = _inputs(1)
    zero_rgb = torch.zeros(1, 64, 6, 10)
    a = model.forward_from_rgb_features(zero_rgb, depth)["translation"]
    b = model.forward_from_rgb_features(zero_rgb, depth * 2.0)["translation"]
    assert torch.equal(a, b) == (context == "none")
    with pytest.raises(ValueError, match="decoder_context"):
        LCCNet(ModelConfig(width_multiplier=0.25, decoder_context="rgb"), TINY, feature_stride=16)


def test_lccnet_lccnet_size_and_parameter_count():
    torch.manual_seed(0)
    model = LCCNet(ModelConfig(), (256, 512))
    assert model.feature_map_size == (8, 16)
    assert model.decoder.out_channels == 529
    assert model.flat_features == 67_712  # LCCNet's fc1 input at 256 x 512
    assert [conv.in_channels for conv in model.decoder.convs] == [81, 209, 337, 433, 497]
    assert [conv.out_channels for conv in model.decoder.convs] == [128, 128, 96, 64, 32]
    assert (model.fc1.in_features, model.fc1.out_features) == (67_712, 512)
    assert (model.fc1_rotation.out_features, model.fc2_rotation.out_features) == (256, 4)
    assert (model.fc1_translation.out_features, model.fc2_translation.out_features) == (256, 3)
    count = sum(p.numel() for p in model.parameters())
    assert count == 58_298_439  # LCCNet ~59 M used (its RGB encoder also carries torchvision's unused fc)
    assert sum(p.numel() for p in model.rgb_encoder.parameters()) == 11_176_512  # resnet18 11,689,512 - fc 513,000
    model.eval()
    with torch.no_grad():
        out = model(*_inputs(1, (256, 512)))
    assert out["translation"].shape == (1, 3) and out["rotation_feature"].shape == (1, 256)
    assert out["fc1"].shape == (1, 512)
    torch.testing.assert_close(out["quaternion_xyzw"].norm(dim=1), torch.ones(1), atol=1e-6, rtol=0)


def test_lccnet_is_deterministic_with_a_seed():
    def build_and_run():
        torch.manual_seed(42)
        model = LCCNet(ModelConfig(width_multiplier=0.25, dropout=0.3), TINY, feature_stride=16)
        torch.manual_seed(7)
        return model, model(*_inputs(2))

    m1, o1 = build_and_run()
    m2, o2 = build_and_run()
    s1, s2 = m1.state_dict(), m2.state_dict()
    assert all(torch.equal(s1[k], s2[k]) for k in s1)
    assert all(torch.equal(o1[k], o2[k]) for k in o1)
    torch.manual_seed(43)
    m3 = LCCNet(ModelConfig(width_multiplier=0.25), TINY, feature_stride=16)
    assert not torch.equal(m3.fc1.weight, m1.fc1.weight)


@pytest.mark.parametrize("train", [False, True])
def test_forward_equals_forward_from_rgb_features(train):
    torch.manual_seed(0)
    model = LCCNet(ModelConfig(width_multiplier=0.25), TINY, feature_stride=16).train(train)
    rgb, depth = _inputs(4)
    state = {k: v.clone() for k, v in model.state_dict().items()}
    a = model(rgb, depth)
    model.load_state_dict(state)  # undo the BN running-statistics update of the first pass
    b = model.forward_from_rgb_features(model.encode_rgb(rgb), depth)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_rgb_features_reused_across_compositions():
    """b images encoded once, paired with b^2 depth images each (rgb_index), equal encoding every copy."""
    torch.manual_seed(0)
    model = LCCNet(ModelConfig(width_multiplier=0.25), TINY, feature_stride=16).eval()
    b = 2
    rgb, _ = _inputs(b, seed=1)
    _, depth = _inputs(b**3, seed=2)
    index = torch.arange(b).repeat_interleave(b * b)  # sample i pairs with image i // b^2
    shared = model.forward_from_rgb_features(model.encode_rgb(rgb), depth, rgb_index=index)
    copies = model(rgb[index], depth)
    for key in shared:
        torch.testing.assert_close(shared[key], copies[key], atol=1e-5, rtol=1e-5)
    shared["translation"].sum().backward()
    assert model.rgb_encoder.conv1.weight.grad is not None
    with pytest.raises(ValueError, match="rgb_index"):
        model.forward_from_rgb_features(model.encode_rgb(rgb), depth)


def test_lccnet_checks_inputs_and_options():
    torch.manual_seed(0)
    model = LCCNet(ModelConfig(width_multiplier=0.25), TINY, feature_stride=16)
    with pytest.raises(ValueError, match=r"rgb must be \(B, 3, 96, 160\)"):
        model(torch.rand(1, 3, 96, 128), torch.rand(1, 1, 96, 128))
    with pytest.raises(ValueError, match="depth must be"):
        model(torch.rand(1, 3, *TINY), torch.rand(1, 2, *TINY))
    with pytest.raises(ValueError, match="feature_stride"):
        LCCNet(ModelConfig(width_multiplier=0.25), TINY, feature_stride=4)
    small_d = LCCNet(ModelConfig(width_multiplier=0.25, max_displacement=2), TINY, feature_stride=16)
    assert small_d.decoder.convs[0].in_channels == 25
    assert small_d(*_inputs(1))["translation"].shape == (1, 3)


def test_rgb_normalised_once_inside_the_model():
    torch.manual_seed(0)
    model = LCCNet(ModelConfig(width_multiplier=0.25), TINY, feature_stride=16)
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1).expand(1, 3, *TINY)
    assert torch.allclose(model.normalize_rgb(mean), torch.zeros(1, 3, *TINY), atol=1e-7)
    assert "rgb_mean" not in model.state_dict()  # constants, not checkpoint content


def test_from_config_uses_precompute_size():
    config = Config(
        model=ModelConfig(width_multiplier=0.25), precompute=PrecomputeConfig(input_height=64, input_width=96)
    )
    model = LCCNet.from_config(config)
    assert model.input_size == (64, 96) and model.feature_stride == 32 and model.feature_map_size == (2, 3)
